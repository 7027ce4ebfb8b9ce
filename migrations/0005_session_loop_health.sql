-- How well a session's control loop kept its time (exocore.service.loop_health.LoopHealth
-- as JSON: verdict, partial, missed deadlines, skipped periods and their gaps, lateness
-- p50 / p99 / max in µs as named, the bound the verdict used). One JSON column, not one
-- column per figure: the document is written once when the session ends and read whole
-- with the session; its skip gaps are a list; and its fields may grow without a migration
-- each. NULL: not computed yet (a session still running, or one from before this column,
-- whose health is computed from its recording when it is read).
ALTER TABLE sessions ADD COLUMN loop_health TEXT;
