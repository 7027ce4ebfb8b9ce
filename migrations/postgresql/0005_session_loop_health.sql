-- PostgreSQL's twin of migrations/0005_session_loop_health.sql: the loop's health as one
-- JSON document (NULL: not computed yet).
ALTER TABLE sessions ADD COLUMN loop_health TEXT;
