-- The optimiser state (population, pending candidates, RNG: megabytes for a
-- large population) moves out of `jobs` into a table of its own. In the same
-- row it made every small write to a job — the evaluation counter that each
-- report bumps — rewrite the whole state, and every read of a column stored
-- after it walk the state's overflow pages: measured, it capped leased and
-- reported evaluations at about 4 000/s through HTTP.
CREATE TABLE job_states (
    job_id  TEXT PRIMARY KEY NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    state   TEXT NOT NULL
);
INSERT INTO job_states (job_id, state) SELECT id, state FROM jobs;
ALTER TABLE jobs DROP COLUMN state;
