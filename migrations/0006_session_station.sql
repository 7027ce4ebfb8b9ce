-- The station (one `exoconsole serve` with its own exoskeleton loop, EXO_STATION_ID) that
-- runs a session, and the URL others reach it at (EXO_STATION_URL; NULL: not known), so
-- that on a database several stations share only that station commands the session and,
-- at its start-up, marks it interrupted. NULL station: recorded before this column, by the
-- embedded console of a SQLite file (its own sessions).
ALTER TABLE sessions ADD COLUMN station TEXT;
ALTER TABLE sessions ADD COLUMN station_url TEXT;
-- A station's start-up looks for its own sessions left without an end.
CREATE INDEX sessions_unfinished_by_station ON sessions (station) WHERE ended_at IS NULL;
