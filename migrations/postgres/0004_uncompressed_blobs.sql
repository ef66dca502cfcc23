-- The optimiser state and the stored fronts are rewritten on every advance
-- and are megabytes of JSON for a large population. PostgreSQL compresses
-- such values with pglz by default, which on this kind of machine took
-- ~0.5 s per advance of a 10 000-member population (measured with
-- log_min_duration_statement): stored out of line but uncompressed, they are
-- written and read at memory speed. Affects values written from now on.
-- (SQLite compresses nothing: it has no twin of this migration.)
ALTER TABLE job_states ALTER COLUMN state SET STORAGE EXTERNAL;
ALTER TABLE generations ALTER COLUMN front SET STORAGE EXTERNAL;
