-- Laps (issue "Optimise any section and the whole lap"): a whole lap
-- optimised section by section, each section an ordinary job of the
-- `section` problem. Keep in step with migrations/sqlite/0006_laps.sql.
--
-- `spec` is the checked submission with what the coordinator measured for
-- it (the car's envelope, the sections); `state` its progress (the sections
-- done with their chosen solutions and end states, the current section's
-- job); `result` the lap's report once every section is done. `version` is
-- the compare-and-swap token of every change of `state`.
CREATE TABLE laps (
    id              UUID    PRIMARY KEY,
    team_id         UUID    NOT NULL REFERENCES teams (id),
    name            TEXT    NOT NULL,
    status          TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'paused', 'completed', 'cancelled', 'failed')),
    spec            TEXT    NOT NULL,
    state           TEXT    NOT NULL,
    result          TEXT,
    version         BIGINT  NOT NULL DEFAULT 0,
    failure_reason  TEXT,
    created_at      BIGINT  NOT NULL,
    updated_at      BIGINT  NOT NULL
);
CREATE INDEX laps_team ON laps (team_id, created_at);
CREATE INDEX laps_status ON laps (status);
