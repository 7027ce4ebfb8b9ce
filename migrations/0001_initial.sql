-- The console's first schema: clinics, users, credentials, patients (every version kept),
-- previews, sessions, their full-rate samples in ~1 s compressed chunks, events, audit log.
-- Times are Unix seconds (REAL, UTC); JSON documents are TEXT.

CREATE TABLE clinics (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL
);

CREATE TABLE users (
    id INTEGER PRIMARY KEY,
    clinic_id INTEGER NOT NULL REFERENCES clinics(id),
    username TEXT NOT NULL UNIQUE,
    password_hash TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('admin', 'therapist')),
    disabled INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL
);

CREATE TABLE api_tokens (
    id INTEGER PRIMARY KEY,
    user_id INTEGER NOT NULL REFERENCES users(id),
    name TEXT NOT NULL,
    token_hash TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL,
    revoked_at REAL
);

CREATE TABLE web_sessions (
    token_hash TEXT PRIMARY KEY,
    user_id INTEGER NOT NULL REFERENCES users(id),
    csrf TEXT NOT NULL,
    created_at REAL NOT NULL,
    expires_at REAL NOT NULL
);

CREATE TABLE patients (
    id INTEGER PRIMARY KEY,
    clinic_id INTEGER NOT NULL REFERENCES clinics(id),
    code TEXT NOT NULL,
    name TEXT,
    version INTEGER NOT NULL,
    profile TEXT NOT NULL,
    archived INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL,
    UNIQUE (clinic_id, code)
);

CREATE TABLE patient_versions (
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    version INTEGER NOT NULL,
    profile TEXT NOT NULL,
    changed_by INTEGER REFERENCES users(id),
    changed_at REAL NOT NULL,
    PRIMARY KEY (patient_id, version)
);

CREATE TABLE previews (
    id INTEGER PRIMARY KEY,
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    config_hash TEXT NOT NULL,
    passed INTEGER NOT NULL,
    result TEXT NOT NULL,
    created_by INTEGER REFERENCES users(id),
    created_at REAL NOT NULL
);
CREATE INDEX previews_by_hash ON previews (patient_id, config_hash);

CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    clinic_id INTEGER NOT NULL REFERENCES clinics(id),
    patient_version INTEGER NOT NULL,
    created_by INTEGER REFERENCES users(id),
    status TEXT NOT NULL,
    routine TEXT NOT NULL,
    device TEXT NOT NULL,
    pace TEXT NOT NULL,
    legs_requested TEXT NOT NULL,
    legs_run TEXT NOT NULL,
    config TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    software_version TEXT NOT NULL,
    preview_id INTEGER REFERENCES previews(id),
    rate_hz REAL,
    internal_names TEXT,
    created_at REAL NOT NULL,
    started_at REAL,
    ended_at REAL,
    fault TEXT,
    fault_message TEXT,
    stop_category TEXT,
    skipped_periods INTEGER,
    outcome TEXT,
    metrics TEXT,
    notes TEXT NOT NULL DEFAULT '',
    pain_score INTEGER,
    comfort_score INTEGER
);
CREATE INDEX sessions_by_patient ON sessions (patient_id, created_at);

CREATE TABLE sample_chunks (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    leg TEXT NOT NULL,
    seq INTEGER NOT NULL,
    t0 REAL NOT NULL,
    t1 REAL NOT NULL,
    n INTEGER NOT NULL,
    codec TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (session_id, leg, seq)
);

CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    at REAL NOT NULL,
    t REAL,
    kind TEXT NOT NULL,
    detail TEXT NOT NULL DEFAULT '{}',
    user_id INTEGER REFERENCES users(id)
);
CREATE INDEX events_by_session ON events (session_id, id);

CREATE TABLE audit (
    id INTEGER PRIMARY KEY,
    at REAL NOT NULL,
    user_id INTEGER REFERENCES users(id),
    action TEXT NOT NULL,
    object_type TEXT NOT NULL,
    object_id INTEGER,
    detail TEXT NOT NULL DEFAULT '{}'
);
