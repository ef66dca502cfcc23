-- The number of points of each stored front, so that a job's history (the
-- dashboard's convergence chart, `GET /jobs/{id}/history`) is read without
-- the fronts themselves: for a long job they are tens of megabytes of JSON.
ALTER TABLE generations ADD COLUMN front_size INTEGER NOT NULL DEFAULT 0;
UPDATE generations SET front_size = json_array_length(front);
