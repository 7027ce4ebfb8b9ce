-- The system administrator (the account made at setup) is a role of its own: it creates
-- clinics and manages users and audit across clinics; a clinic admin manages only their own
-- clinic. A flag beside role = 'admin' rather than a new role value: SQLite cannot change a
-- CHECK constraint in place, and rebuilding `users` would break the foreign keys into it.
ALTER TABLE users ADD COLUMN system INTEGER NOT NULL DEFAULT 0 CHECK (system IN (0, 1));

-- The setup account of a database made before this migration.
UPDATE users SET system = 1 WHERE role = 'admin' AND id IN
    (SELECT user_id FROM audit WHERE action = 'setup' AND user_id IS NOT NULL);

-- Every audit row belongs to the clinic of the user it names (the actor, or the account a
-- failed sign-in tried), so a clinic admin reads their own clinic's trail only; a row with no
-- user (a sign-in with an unknown name) is the system administrator's alone.
ALTER TABLE audit ADD COLUMN clinic_id INTEGER REFERENCES clinics(id);
UPDATE audit SET clinic_id = (SELECT clinic_id FROM users WHERE users.id = audit.user_id);
CREATE TRIGGER audit_clinic AFTER INSERT ON audit
    WHEN NEW.clinic_id IS NULL AND NEW.user_id IS NOT NULL
BEGIN
    UPDATE audit SET clinic_id = (SELECT clinic_id FROM users WHERE id = NEW.user_id)
        WHERE id = NEW.id;
END;
CREATE INDEX audit_by_clinic ON audit (clinic_id, id);
