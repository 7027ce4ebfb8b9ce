-- PostgreSQL's twin of migrations/0004_session_last_sample.sql: the wall time (Unix
-- seconds) of a session's newest stored sample, written with each sample chunk.
ALTER TABLE sessions ADD COLUMN last_sample_at DOUBLE PRECISION;
