"""Clinics, users, their credentials and the audit trail: one repository, typed rows.

Credentials end with what they were granted on: a password change or reset, a disabled
account and a changed role delete the user's browser sessions and revoke their API tokens in
the same transaction as the change, so the next request with an old cookie or token is
refused (a changed role must not keep the old role's reach through an open session).

The audit trail's writes are here beside its reads: one table, whose rows take their clinic
from the user they name (the ``audit_clinic`` trigger), kept by one repository.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from server.storage import json_text
from server.storage.db import Database
from server.storage.dialect import Connection

#: The roles as the API names them; ``system`` is stored as ``admin`` with ``system = 1``
#: (migrations/0003_system_role_and_audit_scope.sql).
ROLES = ("therapist", "admin", "system")


@dataclass(frozen=True, slots=True)
class User:
    id: int
    clinic_id: int
    username: str
    role: str  # one of ROLES
    disabled: bool
    created_at: float
    password_hash: str


@dataclass(frozen=True, slots=True)
class Clinic:
    id: int
    name: str
    created_at: float


@dataclass(frozen=True, slots=True)
class WebLogin:
    """A browser session (cookie) and the user behind it."""
    user: User
    csrf: str
    expires_at: float


@dataclass(frozen=True, slots=True)
class ApiToken:
    id: int
    user_id: int
    name: str
    created_at: float
    revoked_at: float | None


@dataclass(frozen=True, slots=True)
class AuditEntry:
    id: int
    at: float
    user_id: int | None
    clinic_id: int | None
    action: str
    object_type: str
    object_id: int | None
    detail: dict[str, Any]


# The users' columns in the order _user reads them (role and system make the API's role).
_USER_BY_ID = ("SELECT u.id, u.clinic_id, u.username, u.role, u.system, u.disabled, "
               "u.created_at, u.password_hash FROM users u WHERE u.id = ?")
_USER_BY_NAME = ("SELECT u.id, u.clinic_id, u.username, u.role, u.system, u.disabled, "
                 "u.created_at, u.password_hash FROM users u WHERE u.username = ?")
_USERS = ("SELECT u.id, u.clinic_id, u.username, u.role, u.system, u.disabled, u.created_at, "
          "u.password_hash FROM users u WHERE CAST(? AS BIGINT) IS NULL OR u.clinic_id = ? "
          "ORDER BY u.id")
_WEB_LOGIN = ("SELECT s.csrf, s.expires_at, u.id, u.clinic_id, u.username, u.role, u.system, "
              "u.disabled, u.created_at, u.password_hash FROM web_sessions s JOIN users u "
              "ON u.id = s.user_id WHERE s.token_hash = ?")
_USER_BY_API_TOKEN = ("SELECT u.id, u.clinic_id, u.username, u.role, u.system, u.disabled, "
                      "u.created_at, u.password_hash FROM api_tokens t JOIN users u "
                      "ON u.id = t.user_id WHERE t.token_hash = ? AND t.revoked_at IS NULL")
# A filter of NULL matches every row (cast: PostgreSQL cannot type a bare NULL parameter).
_COUNT_AUDIT = ("SELECT COUNT(*) FROM audit WHERE (CAST(? AS BIGINT) IS NULL OR clinic_id = ?) "
                "AND (CAST(? AS TEXT) IS NULL OR object_type = ?)")
_AUDIT = ("SELECT id, at, user_id, clinic_id, action, object_type, object_id, detail FROM audit "
          "WHERE (CAST(? AS BIGINT) IS NULL OR clinic_id = ?) "
          "AND (CAST(? AS TEXT) IS NULL OR object_type = ?) "
          "ORDER BY id DESC LIMIT ? OFFSET ?")


def _user(row: Any) -> User | None:
    if row is None:
        return None
    role = "system" if row["system"] else str(row["role"])
    return User(int(row["id"]), int(row["clinic_id"]), str(row["username"]), role,
                bool(row["disabled"]), float(row["created_at"]), str(row["password_hash"]))


def _stored_role(role: str) -> tuple[str, int]:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return ("admin", 1) if role == "system" else (role, 0)


def _end_credentials(c: Connection, user_id: int, keep_session: str | None) -> None:
    c.execute("DELETE FROM web_sessions WHERE user_id = ? AND "
              "(CAST(? AS TEXT) IS NULL OR token_hash <> ?)",
              (user_id, keep_session, keep_session))
    c.execute("UPDATE api_tokens SET revoked_at = ? WHERE user_id = ? AND revoked_at IS NULL",
              (time.time(), user_id))


class Accounts:
    def __init__(self, db: Database) -> None:
        self.db = db

    # -- clinics ----------------------------------------------------------------------------
    def create_clinic(self, name: str) -> Clinic:
        def fn(c: Connection) -> int:
            return int(c.execute("INSERT INTO clinics (name, created_at) VALUES (?, ?) "
                                 "RETURNING id", (name, time.time())).fetchone()[0])
        clinic = self.clinic(self.db.write(fn))
        assert clinic is not None
        return clinic

    def clinic(self, clinic_id: int) -> Clinic | None:
        row = self.db.read(lambda c: c.execute(
            "SELECT id, name, created_at FROM clinics WHERE id = ?", (clinic_id,)).fetchone())
        return None if row is None else Clinic(int(row[0]), str(row[1]), float(row[2]))

    def clinics(self, only: int | None = None) -> list[Clinic]:
        """Every clinic, or only the one with id ``only``."""
        rows = self.db.read(lambda c: c.execute(
            "SELECT id, name, created_at FROM clinics WHERE CAST(? AS BIGINT) IS NULL OR id = ? "
            "ORDER BY id",
            (only, only)).fetchall())
        return [Clinic(int(r[0]), str(r[1]), float(r[2])) for r in rows]

    # -- users ------------------------------------------------------------------------------
    def count_users(self) -> int:
        return int(self.db.read(lambda c: c.execute("SELECT COUNT(*) FROM users").fetchone()[0]))

    def create_system_admin(self, clinic: str, username: str, password_hash: str) -> int:
        """The setup account and its clinic, in one transaction; refused once any user
        exists (the setup link is one-time)."""
        def fn(c: Connection) -> int:
            if c.execute("SELECT COUNT(*) FROM users").fetchone()[0]:
                raise PermissionError("setup has already been done")
            now = time.time()
            cid = c.execute("INSERT INTO clinics (name, created_at) VALUES (?, ?) "
                            "RETURNING id", (clinic, now)).fetchone()[0]
            uid = c.execute("INSERT INTO users (clinic_id, username, password_hash, role, "
                            "system, created_at) VALUES (?, ?, ?, 'admin', 1, ?) RETURNING id",
                            (cid, username, password_hash, now)).fetchone()[0]
            return int(uid)
        return self.db.write(fn)

    def create_user(self, clinic_id: int, username: str, password_hash: str,
                    role: str) -> int:
        stored, system = _stored_role(role)
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO users (clinic_id, username, password_hash, role, system, created_at) "
            "VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
            (clinic_id, username, password_hash, stored, system, time.time())).fetchone()[0]))

    def user(self, user_id: int) -> User | None:
        return _user(self.db.read(lambda c: c.execute(_USER_BY_ID, (user_id,)).fetchone()))

    def user_by_name(self, username: str) -> User | None:
        return _user(self.db.read(lambda c: c.execute(_USER_BY_NAME, (username,)).fetchone()))

    def users(self, clinic_id: int | None) -> list[User]:
        """The users of one clinic, or of every clinic (``None``)."""
        rows = self.db.read(lambda c: c.execute(_USERS, (clinic_id, clinic_id)).fetchall())
        return [u for u in map(_user, rows) if u is not None]

    def change_user(self, user_id: int, *, password_hash: str | None = None,
                    disabled: bool | None = None, role: str | None = None,
                    keep_session: str | None = None) -> User:
        """Apply the changes given and end the user's credentials (but ``keep_session``,
        the cookie of a user changing their own password) when any of them ends a grant:
        a new password, disabling, a different role."""
        stored = None if role is None else _stored_role(role)

        def fn(c: Connection) -> None:
            current = _user(c.execute(_USER_BY_ID, (user_id,)).fetchone())
            if current is None:
                raise KeyError(user_id)
            ends = password_hash is not None or bool(disabled) or (
                role is not None and role != current.role)
            if password_hash is not None:
                c.execute("UPDATE users SET password_hash = ? WHERE id = ?",
                          (password_hash, user_id))
            if disabled is not None:
                c.execute("UPDATE users SET disabled = ? WHERE id = ?",
                          (int(disabled), user_id))
            if stored is not None:
                c.execute("UPDATE users SET role = ?, system = ? WHERE id = ?",
                          (*stored, user_id))
            if ends:
                _end_credentials(c, user_id, keep_session)
        self.db.write(fn)
        user = self.user(user_id)
        assert user is not None
        return user

    def count_system_admins(self) -> int:
        return int(self.db.read(lambda c: c.execute(
            "SELECT COUNT(*) FROM users WHERE system = 1 AND disabled = 0").fetchone()[0]))

    # -- credentials ------------------------------------------------------------------------
    def create_web_login(self, token_hash: str, user_id: int, csrf: str,
                         expires_at: float) -> None:
        self.db.write(lambda c: c.execute(
            "INSERT INTO web_sessions (token_hash, user_id, csrf, created_at, expires_at) "
            "VALUES (?, ?, ?, ?, ?)", (token_hash, user_id, csrf, time.time(), expires_at)))

    def web_login(self, token_hash: str) -> WebLogin | None:
        row = self.db.read(lambda c: c.execute(_WEB_LOGIN, (token_hash,)).fetchone())
        user = _user(row)
        if user is None:
            return None
        return WebLogin(user, str(row["csrf"]), float(row["expires_at"]))

    def end_web_login(self, token_hash: str) -> None:
        self.db.write(lambda c: c.execute("DELETE FROM web_sessions WHERE token_hash = ?",
                                          (token_hash,)))

    def user_by_api_token(self, token_hash: str) -> User | None:
        return _user(self.db.read(lambda c: c.execute(_USER_BY_API_TOKEN,
                                                      (token_hash,)).fetchone()))

    def create_api_token(self, user_id: int, name: str, token_hash: str) -> ApiToken:
        now = time.time()
        tid = int(self.db.write(lambda c: c.execute(
            "INSERT INTO api_tokens (user_id, name, token_hash, created_at) VALUES (?, ?, ?, ?) "
            "RETURNING id", (user_id, name, token_hash, now)).fetchone()[0]))
        return ApiToken(tid, user_id, name, now, None)

    def api_tokens(self, user_id: int) -> list[ApiToken]:
        rows = self.db.read(lambda c: c.execute(
            "SELECT id, user_id, name, created_at, revoked_at FROM api_tokens "
            "WHERE user_id = ? ORDER BY id", (user_id,)).fetchall())
        return [ApiToken(int(r[0]), int(r[1]), str(r[2]), float(r[3]),
                         None if r[4] is None else float(r[4])) for r in rows]

    def revoke_api_token(self, user_id: int, token_id: int) -> bool:
        return bool(self.db.write(lambda c: c.execute(
            "UPDATE api_tokens SET revoked_at = ? WHERE id = ? AND user_id = ? "
            "AND revoked_at IS NULL", (time.time(), token_id, user_id)).rowcount))

    # -- audit ----------------------------------------------------------------------------
    def audit(self, user_id: int | None, action: str, object_type: str,
              object_id: int | None, detail: dict[str, Any] | None = None) -> None:
        """Written before the request answers: an audit trail must hold every read whose
        data went out (so the reader waits for the commit, a few ms). The row's clinic is
        the user's (the ``audit_clinic`` trigger)."""
        self.db.write(lambda c: c.execute(
            "INSERT INTO audit (at, user_id, action, object_type, object_id, detail) VALUES "
            "(?, ?, ?, ?, ?, ?)",
            (time.time(), user_id, action, object_type, object_id,
             json_text.dump(detail or {}))))

    def audit_entries(self, clinic_id: int | None, offset: int, limit: int,
                      object_type: str | None = None) -> tuple[list[AuditEntry], int]:
        """Newest first: one clinic's trail, or every clinic's (``None``)."""
        args = (clinic_id, clinic_id, object_type, object_type)

        def fn(c: Connection) -> tuple[list[AuditEntry], int]:
            total = int(c.execute(_COUNT_AUDIT, args).fetchone()[0])
            rows = c.execute(_AUDIT, (*args, limit, offset)).fetchall()
            return [AuditEntry(int(r[0]), float(r[1]), r[2], r[3], str(r[4]), str(r[5]),
                               r[6], json_text.load(r[7])) for r in rows], total
        return self.db.read(fn)
