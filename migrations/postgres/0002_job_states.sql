-- The optimiser state (megabytes for a large population) moves out of `jobs`
-- into a table of its own, as on SQLite (see its 0002): a job's small, hot
-- columns (the evaluation counter each report bumps) then never share a row
-- version with it, and both engines keep one schema shape.
CREATE TABLE job_states (
    job_id  UUID PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    state   TEXT NOT NULL
);
INSERT INTO job_states (job_id, state) SELECT id, state FROM jobs;
ALTER TABLE jobs DROP COLUMN state;
