-- Custom routines: a patient's uploaded CSV or OpenSim .mot, accepted once validated
-- (sample rate, smoothness, the patient's effective ROM). angle_table is the JSON list of
-- rows (t [s], q1 [rad], q2 [rad]) — clinical angles of the device's two joints, as the
-- core's SessionConfig.routine_table takes them.

CREATE TABLE custom_routines (
    id INTEGER PRIMARY KEY,
    clinic_id INTEGER NOT NULL REFERENCES clinics(id),
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    name TEXT NOT NULL,
    device TEXT NOT NULL,
    routine TEXT NOT NULL CHECK (routine IN ('acl', 'gait')),
    source_format TEXT NOT NULL CHECK (source_format IN ('csv', 'mot')),
    source_columns TEXT NOT NULL,
    rate_hz REAL NOT NULL,
    n_samples INTEGER NOT NULL,
    duration_s REAL NOT NULL,
    angle_table TEXT NOT NULL,
    created_by INTEGER REFERENCES users(id),
    created_at REAL NOT NULL
);
CREATE INDEX custom_routines_by_patient ON custom_routines (patient_id, id);
