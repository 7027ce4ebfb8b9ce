-- The wall time (Unix seconds) of a session's newest stored sample, written in the same
-- transaction as each sample chunk: a session that a dead server left running is ended at
-- its last recorded moment when the next server starts, not at that restart.
ALTER TABLE sessions ADD COLUMN last_sample_at REAL;
