-- PostgreSQL's twin of migrations/0003_system_role_and_audit_scope.sql: the system
-- administrator's flag beside role = 'admin', and every audit row in the clinic of the user
-- it names (a row with no user is the system administrator's alone).
ALTER TABLE users ADD COLUMN system INTEGER NOT NULL DEFAULT 0 CHECK (system IN (0, 1));

UPDATE users SET system = 1 WHERE role = 'admin' AND id IN
    (SELECT user_id FROM audit WHERE action = 'setup' AND user_id IS NOT NULL);

ALTER TABLE audit ADD COLUMN clinic_id BIGINT REFERENCES clinics(id);
UPDATE audit SET clinic_id = (SELECT clinic_id FROM users WHERE users.id = audit.user_id);

-- SQLite's trigger updates the row after its insert; here the row takes its clinic before
-- it is written.
CREATE FUNCTION audit_clinic() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF NEW.clinic_id IS NULL AND NEW.user_id IS NOT NULL THEN
        NEW.clinic_id := (SELECT clinic_id FROM users WHERE id = NEW.user_id);
    END IF;
    RETURN NEW;
END;
$$;
CREATE TRIGGER audit_clinic BEFORE INSERT ON audit
    FOR EACH ROW EXECUTE FUNCTION audit_clinic();
CREATE INDEX audit_by_clinic ON audit (clinic_id, id);
