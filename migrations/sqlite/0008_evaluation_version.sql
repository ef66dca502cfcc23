-- The version of what a worker's evaluations return
-- (`apex_problems::EVALUATION_VERSION` of its release): a coordinator leases
-- only to workers of its own version, so a job never mixes results of two
-- versions of the physics. The workers registered before are version 1's.
-- Keep in step with migrations/postgres/0009_evaluation_version.sql.
ALTER TABLE workers ADD COLUMN evaluation_version INTEGER NOT NULL DEFAULT 1
    CHECK (evaluation_version >= 1);
