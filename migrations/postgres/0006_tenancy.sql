-- Teams that cannot hurt each other (issue 13). Keep in step with
-- migrations/sqlite/0005_tenancy.sql, which explains each change.
ALTER TABLE teams ADD COLUMN weight BIGINT NOT NULL DEFAULT 1 CHECK (weight BETWEEN 1 AND 1000);
ALTER TABLE teams ADD COLUMN max_active_jobs BIGINT;
ALTER TABLE teams ADD COLUMN max_queued_evaluations BIGINT;
ALTER TABLE teams ADD COLUMN max_stored_evaluations BIGINT;
ALTER TABLE teams ADD COLUMN max_job_cost BIGINT;
ALTER TABLE teams ADD COLUMN fleet BOOLEAN NOT NULL DEFAULT FALSE;

ALTER TABLE tokens ADD COLUMN expires_at BIGINT;
ALTER TABLE tokens ADD COLUMN last_used_at BIGINT;

ALTER TABLE workers ADD COLUMN team_id UUID REFERENCES teams (id);
ALTER TABLE workers ADD COLUMN credential TEXT;

ALTER TABLE jobs ADD COLUMN budget_evaluations BIGINT NOT NULL DEFAULT 0;
UPDATE jobs SET budget_evaluations = coalesce((budget::jsonb ->> 'budget_evaluations')::bigint, 0)
    WHERE jsonb_typeof(budget::jsonb) = 'object'
      AND jsonb_typeof(budget::jsonb -> 'budget_evaluations') = 'number';
CREATE INDEX jobs_team_status ON jobs (team_id, status);

DROP TABLE eval_cache;
CREATE TABLE eval_cache (
    cache_key   BYTEA   NOT NULL,
    team_id     UUID    NOT NULL,
    result      TEXT    NOT NULL,
    created_at  BIGINT  NOT NULL,
    PRIMARY KEY (cache_key, team_id)
);
