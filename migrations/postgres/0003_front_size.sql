-- The number of points of each stored front (see the SQLite twin): the
-- history is then read without the fronts themselves.
ALTER TABLE generations ADD COLUMN front_size BIGINT NOT NULL DEFAULT 0;
UPDATE generations SET front_size = json_array_length(front::json);
