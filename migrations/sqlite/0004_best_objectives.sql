-- The lowest value of each objective over the feasible population, written
-- by every advance (a JSON array of numbers). Job views show it; before it
-- had a column it was read off the optimiser state, megabytes of JSON for a
-- large population, on every job view of a new generation. NULL: not known
-- yet (no advance since this migration); the coordinator then falls back to
-- the state.
ALTER TABLE jobs ADD COLUMN best_objectives TEXT;
