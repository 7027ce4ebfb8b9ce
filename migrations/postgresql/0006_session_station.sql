-- PostgreSQL's twin of migrations/0006_session_station.sql: the station that runs a session
-- and the URL others reach it at (NULL: recorded before the column; not known).
ALTER TABLE sessions ADD COLUMN station TEXT;
ALTER TABLE sessions ADD COLUMN station_url TEXT;
CREATE INDEX sessions_unfinished_by_station ON sessions (station) WHERE ended_at IS NULL;
