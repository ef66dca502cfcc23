-- Teams that cannot hurt each other (issue 13). Keep in step with
-- migrations/postgres/0006_tenancy.sql.
--
-- Per team: its fair-share weight (leases are shared between teams in
-- proportion to it) and its limits; a NULL limit means the built-in default
-- (`apex_store::TeamLimits::DEFAULT`), so a release can change a default
-- for every team that never had it set. `fleet` marks the admin team: the
-- results its workers report may serve every team's jobs from the cache.
ALTER TABLE teams ADD COLUMN weight INTEGER NOT NULL DEFAULT 1 CHECK (weight BETWEEN 1 AND 1000);
ALTER TABLE teams ADD COLUMN max_active_jobs INTEGER;
ALTER TABLE teams ADD COLUMN max_queued_evaluations INTEGER;
ALTER TABLE teams ADD COLUMN max_stored_evaluations INTEGER;
ALTER TABLE teams ADD COLUMN max_job_cost INTEGER;
ALTER TABLE teams ADD COLUMN fleet INTEGER NOT NULL DEFAULT 0 CHECK (fleet IN (0, 1));

-- Tokens may expire; the last use is kept (to a minute) so that unused
-- tokens can be found and revoked.
ALTER TABLE tokens ADD COLUMN expires_at INTEGER;
ALTER TABLE tokens ADD COLUMN last_used_at INTEGER;

-- A worker belongs to the credential that registered it: only that
-- credential may lease, heartbeat, report or release as it. `credential`
-- is `token:<token id>`, or `env:admin` / `env:worker` for the tokens of
-- the coordinator's environment. Workers registered before this migration
-- have neither and are refused until they register again.
ALTER TABLE workers ADD COLUMN team_id TEXT REFERENCES teams (id);
ALTER TABLE workers ADD COLUMN credential TEXT;

-- The evaluations a job will have when done, for the team's quotas (read
-- off the opaque budget the coordinator wrote; 0 where it has none).
ALTER TABLE jobs ADD COLUMN budget_evaluations INTEGER NOT NULL DEFAULT 0;
UPDATE jobs SET budget_evaluations = coalesce(json_extract(budget, '$.budget_evaluations'), 0)
    WHERE json_valid(budget);
CREATE INDEX jobs_team_status ON jobs (team_id, status);

-- The evaluation cache gets the team whose worker produced each result: a
-- result serves a job only when produced by a worker of the job's own team
-- or by the fleet-wide workers of the admin team (docs/security.md). Rows
-- written before this migration have no known producer and are dropped
-- (the cache only saves simulations).
DROP TABLE eval_cache;
CREATE TABLE eval_cache (
    cache_key   BLOB    NOT NULL,
    team_id     TEXT    NOT NULL,
    result      TEXT    NOT NULL,
    created_at  INTEGER NOT NULL,
    PRIMARY KEY (cache_key, team_id)
) WITHOUT ROWID;
