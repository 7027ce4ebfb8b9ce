"""The REST API through the ASGI test client on a real SQLite file per test: setup, auth,
CSRF, roles, per-clinic access (every route enumerated), patients, bad input refused with
the field named and nothing stored, preview, and the hardware-start rule."""

from __future__ import annotations

import contextlib
import math
import re
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from exocore.limits_preview import preview_limits
from exocore.runtime.states import STATES, Fault, SessionState
from exocore.service import session_fault
from server.app.core.security import Passwords
from server.app.services.session_configs import plan_session
from server.storage import Database, DatabaseTooNewError
from tests.support.server import PASSWORD, PATIENT, bearer, build_app, do_setup, login


@pytest.fixture
def world(tmp_path: Path) -> Iterator[dict[str, Any]]:
    """Two clinics: admin + therapist in A, a therapist in B; a patient in each."""
    app = build_app(tmp_path)
    with TestClient(app) as admin:
        do_setup(admin, app)
        csrf = login(admin, "admin")
        r = admin.post("/api/v1/clinics", json={"name": "Clinic B"}, headers=csrf)
        clinic_b = r.json()["id"]
        for name, clinic in (("alice", 1), ("bob", clinic_b)):
            r = admin.post("/api/v1/users", json={"username": name, "password": PASSWORD,
                                                  "role": "therapist", "clinic_id": clinic},
                           headers=csrf)
            assert r.status_code == 201, r.text
        alice = TestClient(app)
        alice_h = login(alice, "alice")
        bob = TestClient(app)
        bob_h = login(bob, "bob")
        pa = alice.post("/api/v1/patients", json=PATIENT, headers=alice_h).json()["id"]
        pb = bob.post("/api/v1/patients", json={**PATIENT, "code": "B-1"},
                      headers=bob_h).json()["id"]
        yield {"app": app, "admin": admin, "admin_h": csrf, "alice": alice,
               "alice_h": alice_h, "bob": bob, "bob_h": bob_h, "patient_a": pa,
               "patient_b": pb, "db": tmp_path / "exoconsole.sqlite3"}


def extra_client(app: Any) -> contextlib.closing[TestClient]:
    """Another client of the running app (``with TestClient(app)`` would run a second
    lifespan: a second console on the same file, closed on exit)."""
    return contextlib.closing(TestClient(app))


def _counts(db: Path) -> dict[str, int]:
    conn = sqlite3.connect(db)
    try:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                for t in ("patients", "patient_versions", "sessions", "previews",
                          "sample_chunks")}
    finally:
        conn.close()


def test_only_setup_and_health_answer_before_the_first_admin(tmp_path: Path) -> None:
    app = build_app(tmp_path)
    with TestClient(app) as c:
        assert c.get("/api/v1/health").json()["setup_needed"] is True
        assert c.get("/api/v1/patients").status_code == 503
        assert c.post("/api/v1/auth/login", json={"username": "x", "password": "y"}
                      ).status_code == 503
        r = c.post("/api/v1/setup", json={"token": "wrong", "clinic": "A",
                                          "username": "admin", "password": PASSWORD})
        assert r.status_code == 403
        do_setup(c, app)
        assert c.get("/api/v1/health").json()["setup_needed"] is False
        # One-time: the link is spent.
        r = c.post("/api/v1/setup", json={"token": "anything", "clinic": "B",
                                          "username": "admin2", "password": PASSWORD})
        assert r.status_code == 409
        assert "Research use only" in c.get("/api/v1/health").headers["X-Research-Use"]


def test_login_cookie_is_httponly_strict_and_csrf_is_required(world: dict[str, Any]) -> None:
    app = world["app"]
    with extra_client(app) as c:
        r = c.post("/api/v1/auth/login", json={"username": "alice", "password": PASSWORD})
        cookie = r.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
        csrf = r.json()["csrf_token"]
        assert c.get("/api/v1/auth/me").json()["username"] == "alice"
        before = _counts(world["db"])
        assert c.post("/api/v1/patients", json={**PATIENT, "code": "X"}).status_code == 403
        assert c.post("/api/v1/patients", json={**PATIENT, "code": "X"},
                      headers={"X-CSRF-Token": "forged"}).status_code == 403
        assert _counts(world["db"]) == before
        assert c.post("/api/v1/patients", json={**PATIENT, "code": "X"},
                      headers={"X-CSRF-Token": csrf}).status_code == 201
        assert c.post("/api/v1/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
        assert c.get("/api/v1/auth/me").status_code == 401


def test_api_tokens_need_no_csrf_and_can_be_revoked(world: dict[str, Any]) -> None:
    alice, h = world["alice"], world["alice_h"]
    auth = bearer(alice, h)
    with extra_client(world["app"]) as script:
        assert script.get("/api/v1/auth/me", headers=auth).json()["via"] == "token"
        assert script.post("/api/v1/patients", json={**PATIENT, "code": "T-1"},
                           headers=auth).status_code == 201
        tokens = alice.get("/api/v1/auth/tokens").json()
        assert [t["name"] for t in tokens] == ["script"]
        assert tokens[0]["token"] is None  # the secret is shown only at creation
        assert alice.delete(f"/api/v1/auth/tokens/{tokens[0]['id']}",
                            headers=h).status_code == 204
        assert script.get("/api/v1/auth/me", headers=auth).status_code == 401


def test_passwords_are_argon2id(world: dict[str, Any]) -> None:
    conn = sqlite3.connect(world["db"])
    hashes = [r[0] for r in conn.execute("SELECT password_hash FROM users")]
    conn.close()
    assert hashes and all(h.startswith("$argon2id$") for h in hashes)


def test_passwords_are_argon2id_at_the_default_profile() -> None:
    passwords = Passwords()
    h = passwords.hash(PASSWORD)
    assert h.startswith("$argon2id$v=19$m=65536,t=3,")
    assert passwords.verify(h, PASSWORD) and not passwords.verify(h, PASSWORD + "x")
    assert not passwords.verify(None, PASSWORD)


def test_patient_update_keeps_every_version_and_is_audited(world: dict[str, Any]) -> None:
    alice, h, pid = world["alice"], world["alice_h"], world["patient_a"]
    r = alice.put(f"/api/v1/patients/{pid}", json={**PATIENT, "mass_kg": 66.0,
                                                   "torque_caps": {"knee": 12.0}}, headers=h)
    assert r.status_code == 200 and r.json()["version"] == 2
    versions = alice.get(f"/api/v1/patients/{pid}/versions").json()
    assert [v["profile"]["mass_kg"] for v in versions] == [64.0, 66.0]
    page = alice.get("/api/v1/patients", params={"search": "P-0"}).json()
    assert page["total"] == 1 and page["items"][0]["id"] == pid
    assert alice.post(f"/api/v1/patients/{pid}/archive", headers=h).json()["archived"]
    assert alice.get("/api/v1/patients").json()["total"] == 0
    audit = world["admin"].get("/api/v1/audit", params={"object_type": "patient"}).json()
    actions = {(a["action"], a["object_id"]) for a in audit["items"]}
    assert {("create", pid), ("update", pid), ("archive", pid), ("read_versions", pid)} <= \
        actions
    update = next(a for a in audit["items"] if a["action"] == "update")
    assert update["detail"]["limits_changed"] is True


BAD_PATIENTS: list[tuple[str, dict[str, Any], list[Any]]] = [
    ("negative length", {"shank_m": -0.4}, ["body", "shank_m"]),
    ("zero length", {"thigh_m": 0.0}, ["body", "thigh_m"]),
    ("min ROM above max", {"rom": {"knee": {"min_deg": 80.0, "max_deg": 20.0}}},
     ["body", "rom", "knee", "max_deg"]),
    ("implausible height", {"height_m": 3.1}, ["body", "height_m"]),
    ("implausible mass", {"mass_kg": 900.0}, ["body", "mass_kg"]),
    ("unknown field", {"weight": 70}, ["body", "weight"]),
    ("unknown nested field", {"rom": {"knee": {"min_deg": 0, "max_deg": 90, "mid": 4}}},
     ["body", "rom", "knee", "mid"]),
    ("bad side", {"affected_side": "middle"}, ["body", "affected_side"]),
    ("acl grade 4", {"acl_grade": 4}, ["body", "acl_grade"]),
    ("bad code", {"code": "no spaces"}, ["body", "code"]),
    ("negative torque cap", {"torque_caps": {"ankle": -1.0}}, ["body", "torque_caps", "ankle"]),
]


@pytest.mark.parametrize(("case", "change", "loc"), BAD_PATIENTS, ids=[c[0] for c in BAD_PATIENTS])
def test_bad_patient_refused_with_field_named_and_nothing_stored(
        world: dict[str, Any], case: str, change: dict[str, Any], loc: list[Any]) -> None:
    alice, h = world["alice"], world["alice_h"]
    before = _counts(world["db"])
    r = alice.post("/api/v1/patients", json={**PATIENT, "code": "NEW", **change}, headers=h)
    assert r.status_code == 422, r.text
    assert loc in [d["loc"] for d in r.json()["detail"]], r.text
    r = alice.put(f"/api/v1/patients/{world['patient_a']}", json={**PATIENT, **change},
                  headers=h)
    assert r.status_code == 422
    assert _counts(world["db"]) == before


@pytest.mark.parametrize("raw", [b'{"code": "N", "shank_m": NaN}', b'{"code": "N", '
                                 b'"height_m": Infinity}'])
def test_nan_and_inf_refused(world: dict[str, Any], raw: bytes) -> None:
    before = _counts(world["db"])
    r = world["alice"].post("/api/v1/patients", content=raw,
                            headers={**world["alice_h"], "content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][0] == "body"
    assert _counts(world["db"]) == before


def test_bad_sessions_refused_with_field_named_and_nothing_stored(world: dict[str, Any]
                                                                  ) -> None:
    alice, h, pid = world["alice"], world["alice_h"], world["patient_a"]
    tight = alice.post("/api/v1/patients", json={
        **PATIENT, "code": "TIGHT", "rom": {"knee": {"min_deg": 10.0, "max_deg": 11.0},
                                            "ankle": {"min_deg": 10.0, "max_deg": 11.0}}},
        headers=h).json()["id"]
    cases: list[tuple[dict[str, Any], list[Any]]] = [
        ({"patient_id": pid, "bogus": 1}, ["body", "bogus"]),
        ({"patient_id": pid, "gains": {"K": [5000.0, -1.0]}}, ["body", "gains", "K"]),
        ({"patient_id": pid, "controller": "nope"}, ["body", "controller"]),
        ({"patient_id": pid, "options": {"uncertainty": 3.0}},
         ["body", "options", "uncertainty"]),
        ({"patient_id": pid, "options": {"legs": "both"}}, ["body", "options", "legs"]),
        ({"patient_id": pid, "options": {"not_a_field": 1}}, ["body", "options"]),
        ({"patient_id": pid, "pace": "fast", "device": "knee_ankle"}, ["body", "pace"]),
        ({"patient_id": pid, "limits": {"overrun_budget": -1}},
         ["body", "limits", "overrun_budget"]),
        ({"patient_id": pid, "limits": {"stall_time": "long"}}, ["body", "limits", "stall_time"]),
        ({"patient_id": pid, "limits": {"torque_cap": [5.0, 1.0]}},
         ["body", "limits", "torque_cap"]),
        ({"patient_id": pid, "limits": {"nope": 1}}, ["body", "limits", "nope"]),
        ({"patient_id": pid, "device": "knee_ankle"}, ["body", "device"]),
        ({"patient_id": pid, "simulator": {"faults": [{"kind": "nan", "start": -1.0}]}},
         ["body", "simulator", "faults", 0, "start"]),
        ({"patient_id": pid, "hardware": {"ankle": {"speed": 3}}},
         ["body", "hardware", "ankle", "speed"]),
        ({"patient_id": world["patient_b"]}, None),  # another clinic's patient: 404
        ({"patient_id": tight}, ["body", "patient", "rom_min"]),  # routine cannot fit
    ]
    before = _counts(world["db"])
    for body, loc in cases:
        for path in ("/api/v1/sessions", "/api/v1/sessions/preview"):
            if loc == ["body", "device"] and path.endswith("preview"):
                continue  # a hardware preview is allowed: it runs on the simulator
            r = alice.post(path, json=body, headers=h)
            if loc is None:
                assert r.status_code == 404, r.text
                continue
            assert r.status_code == 422, (body, r.text)
            locs = [d["loc"][:len(loc)] for d in r.json()["detail"]]
            assert loc in locs, (body, r.text)
    assert _counts(world["db"]) == before


def test_hardware_start_needs_a_passing_preview_of_the_exact_configuration(
        world: dict[str, Any]) -> None:
    alice, h, pid = world["alice"], world["alice_h"], world["patient_a"]
    body = {"patient_id": pid, "routine": "acl", "device": "knee_ankle", "duration_s": 5.0}
    r = alice.post("/api/v1/sessions/preview", json=body, headers=h)
    assert r.status_code == 200, r.text
    pre = r.json()
    assert pre["passed"] is True, pre["violations"]
    knee = pre["joints"]["knee"]
    assert 0 < knee["peak_torque_nm"] <= knee["patient_cap_nm"] <= knee["actuator_limit_nm"]
    lo, hi = knee["effective_rom_deg"]
    assert lo <= knee["reached_deg"][0] < knee["reached_deg"][1] <= hi
    # A different configuration (one gain changed) has no passing preview: refused.
    before = _counts(world["db"])
    r = alice.post("/api/v1/sessions", json={**body, "options": {"seed": 7}}, headers=h)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "device"]
    assert r.json()["detail"][0]["type"] == "preview_required"
    # So has the same session with other supervisor limits.
    r = alice.post("/api/v1/sessions", json={**body, "limits": {"tracking_time": 1.0}},
                   headers=h)
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "preview_required"
    assert _counts(world["db"]) == before


def test_a_session_takes_supervisor_limits_names_their_range_and_records_them(
        world: dict[str, Any]) -> None:
    alice, h, pid = world["alice"], world["alice_h"], world["patient_a"]
    r = alice.post("/api/v1/sessions/preview",
                   json={"patient_id": pid, "limits": {"overrun_budget": 100001}}, headers=h)
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "overrun_budget" in msg and "100000" in msg, msg
    # JSON has no NaN or inf, but Python's parser takes them. In the free-form sections a
    # JSON-mode dump turned them into null ("got None", or silently the default).
    for section, value, loc in (
            ("limits", '{"stall_time": NaN}', ["limits", "stall_time"]),
            ("limits", '{"max_speed": [Infinity, 8]}', ["limits", "max_speed", 0]),
            ("options", '{"lead_in": NaN}', ["options", "lead_in"])):
        r = alice.post("/api/v1/sessions/preview",
                       headers={**h, "content-type": "application/json"},
                       content=f'{{"patient_id": {pid}, "{section}": {value}}}')
        assert r.status_code == 422, r.text
        detail = r.json()["detail"][0]
        assert detail["loc"] == ["body", *loc], r.text
        assert "finite" in detail["msg"] and "None" not in detail["msg"], r.text
    body = {"patient_id": pid, "routine": "acl", "pace": "fast", "duration_s": 2.0,
            "limits": {"overrun_budget": 50, "tracking_time": 1.5}}
    r = alice.post("/api/v1/sessions", json=body, headers=h)
    assert r.status_code == 201, r.text
    limits = r.json()["config"]["limits"]
    assert limits["overrun_budget"] == 50 and limits["tracking_time"] == 1.5
    assert limits["stall_time"] == 0.05  # the rest keep their defaults
    cap = limits["torque_cap"]  # still the patient's caps, not dropped by the override
    plain = alice.post("/api/v1/sessions", json={**body, "limits": {}}, headers=h).json()
    assert plain["config"]["limits"]["torque_cap"] == cap
    assert plain["config"]["limits"]["overrun_budget"] == 5
    assert plain["config_hash"] != r.json()["config_hash"]


def test_preview_lists_the_limits_it_would_violate(world: dict[str, Any]) -> None:
    alice, h = world["alice"], world["alice_h"]
    pid = alice.post("/api/v1/patients", json={**PATIENT, "code": "CAP",
                                               "torque_caps": {"knee": 2.0}},
                     headers=h).json()["id"]
    r = alice.post("/api/v1/sessions/preview", json={"patient_id": pid, "duration_s": 5.0},
                   headers=h)
    assert r.status_code == 200, r.text
    pre = r.json()
    assert pre["passed"] is False
    torque = [v for v in pre["violations"] if v["limit"] == "torque"]
    assert torque and torque[0]["joint"] == "knee" and torque[0]["allowed"] == 2.0
    assert torque[0]["value"] > 2.0
    # The verdict is the core's preview_limits on the exact planned configuration: the same
    # violations, values and limits (not a second opinion of the server's).
    patient = world["app"].state.console.storage.patients.get(pid, clinic_id=None)
    assert patient is not None
    profile = patient.profile
    planned = plan_session(profile, {"routine": "acl", "duration_s": 5.0})
    core = preview_limits(planned.runtime.session, planned.runtime.limits.torque_cap)
    assert not core.ok
    served = [(v["kind"], v["field"], v["value"], v["allowed"])
              for v in pre["violations"] if v["source"] == "core"]
    expected = [(v.kind, v.field, v.value, v.limit) for v in core.violations
                if v.severity == "violation"
                and not (v.kind == "patient_cap" and v.field.endswith("[1]"))]
    assert served == expected and ("patient_cap", "patient_torque_caps[0]") in [
        s[:2] for s in served]
    assert pre["joints"]["knee"]["predicted_peak_torque_nm"] == pytest.approx(
        core.predicted_peak_torque[0])


def _path_for(route: APIRoute, ids: dict[str, int]) -> str:
    return re.sub(r"\{(\w+)(:\w+)?\}", lambda m: str(ids.get(m.group(1), 1)), route.path)


def api_routes(routes: list[Any]) -> Iterator[APIRoute]:
    """``app.routes`` flattened: this FastAPI keeps an included router as one entry
    (``original_router``) whose routes carry their full paths (the routers' prefixes)."""
    for route in routes:
        if isinstance(route, APIRoute):
            yield route
        elif hasattr(route, "original_router"):
            yield from api_routes(route.original_router.routes)


def _valid_body(method: str, path: str, world: dict[str, Any]) -> dict[str, Any]:
    """A body the route would accept, so the refusal tested is the access check's."""
    if method == "PUT" and path.endswith("{patient_id}"):
        return PATIENT
    if method == "POST" and path in ("/api/v1/sessions", "/api/v1/sessions/preview"):
        return {"patient_id": world["patient_a"]}
    if path.endswith("/markers"):
        return {"label": "m"}
    if path.endswith(("/control", "/control/release")):
        return {"page_id": "page-0123456789abcdef"}
    if path.endswith("/commands"):
        return {"command": "pause", "page_id": "page-0123456789abcdef"}
    if method == "POST" and path == "/api/v1/users":
        return {"username": "eve", "password": PASSWORD, "clinic_id": 1}
    if method == "POST" and path == "/api/v1/clinics":
        return {"name": "Z"}
    return {}


PROTECTED = re.compile(r"^/api/v1/(patients|sessions|users|clinics|audit|auth/tokens|auth/me)")


def test_every_data_route_refuses_anonymous_and_other_clinics(world: dict[str, Any]) -> None:
    """Enumerated from app.routes at test time: a new route is covered without editing."""
    app = world["app"]
    # An object of clinic A for every id in a path.
    alice, h = world["alice"], world["alice_h"]
    conn = sqlite3.connect(world["db"])
    conn.execute(
        "INSERT INTO sessions (patient_id, clinic_id, patient_version, status, routine, "
        "device, pace, legs_requested, legs_run, config, config_hash, software_version, "
        "created_at) VALUES (?, 1, 1, 'finished', 'acl', 'sim', 'fast', 'right', 'right', "
        "'{\"session\": {\"routine\": \"acl\", \"rom_margin\": 0.08}}', 'x', '0', 0)",
        (world["patient_a"],))
    conn.commit()
    sid = conn.execute("SELECT MAX(id) FROM sessions").fetchone()[0]
    conn.close()
    ids = {"patient_id": world["patient_a"], "session_id": sid, "user_id": 2, "token_id": 1,
           "kind": "csv"}
    checked = 0
    with extra_client(app) as anon:
        for route in api_routes(app.routes):
            if not PROTECTED.match(route.path):
                continue
            path = _path_for(route, ids).replace("{kind}", "csv")
            for method in route.methods:
                r = anon.request(method, path, json={})
                assert r.status_code == 401, (method, path, r.status_code)
                if "patient_id" in route.path or "session_id" in route.path or \
                        route.path in ("/api/v1/users", "/api/v1/clinics", "/api/v1/audit") \
                        or route.path.startswith("/api/v1/users/"):
                    body = _valid_body(method, route.path, world)
                    r = world["bob"].request(method, path, json=body, headers=world["bob_h"])
                    assert r.status_code in (403, 404), (method, path, r.status_code, r.text)
                checked += 1
    assert checked >= 30
    # Bob's lists do not show clinic A's objects either.
    assert world["bob"].get("/api/v1/patients").json()["total"] == 1
    assert world["bob"].get("/api/v1/sessions").json()["total"] == 0
    assert alice.get("/api/v1/sessions").json()["total"] == 1
    assert world["alice"].get("/api/v1/audit").status_code == 403  # therapists: no audit
    del h


def test_catalogue_publishes_defaults_units_and_ranges(world: dict[str, Any]) -> None:
    alice = world["alice"]
    ctl = alice.get("/api/v1/controllers").json()["controllers"]
    thosmc = next(c for c in ctl if c["name"] == "thosmc")
    assert all({"default", "name"} <= set(g) for g in thosmc["gains"])
    devices = alice.get("/api/v1/devices").json()["devices"]
    knee_ankle = next(d for d in devices if d["name"] == "knee_ankle")
    assert knee_ankle["joints"][1]["torque_limit_nm"] == pytest.approx(5.6)
    bridges = {b["name"]: b for b in alice.get("/api/v1/devices").json()["bridges"]}
    assert set(bridges) == {"sim", "knee_ankle", "emulated_rig", "gait_hip_knee",
                            "emulated_gait_rig"}
    assert bridges["emulated_rig"]["needs_passing_preview"] is True
    # the gait exoskeleton drives either leg or both; its rig rehearses it
    assert bridges["emulated_gait_rig"]["legs"] == ["right", "left", "both"]
    assert bridges["emulated_gait_rig"]["routines"] == ["gait"]
    routines = alice.get("/api/v1/routines").json()["routines"]
    assert {r["name"] for r in routines} == {"acl", "gait"}
    schema = alice.get("/api/v1/schema").json()
    assert schema["patient"]["properties"]["height_m"]["maximum"] == 2.3
    session = schema["session_config"]["properties"]
    assert session["uncertainty"]["maximum"] == 0.5 and "default" in session["uncertainty"]


def test_migrations_apply_once_and_a_newer_database_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "db.sqlite3"
    db = Database(path)
    assert db.version >= 1 and db.integrity_check() == "ok"
    mode = db.read(lambda c: c.execute("PRAGMA journal_mode").fetchone()[0])
    fk = db.read(lambda c: c.execute("PRAGMA foreign_keys").fetchone()[0])
    assert mode == "wal" and fk == 1
    db.close()
    again = Database(path)  # re-applies nothing
    again.close()
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA user_version = 999")
    conn.close()
    with pytest.raises(DatabaseTooNewError, match="newer"):
        Database(path)


def test_a_bilateral_sessions_fault_is_the_leg_that_stopped_itself() -> None:
    heartbeat, other = int(Fault.HEARTBEAT), int(Fault.OTHER_LEG)
    assert session_fault([heartbeat, other]) is Fault.HEARTBEAT
    assert session_fault([other, heartbeat]) is Fault.HEARTBEAT
    assert session_fault([other, other]) is Fault.OTHER_LEG
    assert session_fault([0, 0]) is Fault.NONE
    assert session_fault([int(Fault.STALL)]) is Fault.STALL


def test_a_restart_ends_every_session_left_unended_as_interrupted(tmp_path: Path) -> None:
    """A session whose loop still ran (faulted and waiting for an acknowledgement included)
    when the server died is ended ``interrupted`` at the next start, its fault kept; an
    ended session and a start that failed are left as they are."""
    app = build_app(tmp_path, demo=True)
    with TestClient(app):
        storage = app.state.console.storage
        ids = [r.id for r in storage.sessions.page(1, None, None, 0, 10)[0]]
        latched, running, failed, done = ids[:4]

        def unend(c: sqlite3.Connection) -> None:
            """As a server killed while they ran left them (the demo's have ended)."""
            c.execute("UPDATE sessions SET status = 'faulted', fault = 'overrun', "
                      "stop_category = '1', ended_at = NULL WHERE id = ?", (latched,))
            c.executemany("UPDATE sessions SET status = ?, ended_at = NULL WHERE id = ?",
                          [("running", running), ("failed", failed)])
        storage.db.write(unend)
        before = storage.sessions.get(done, clinic_id=None)
    again = build_app(tmp_path)
    with TestClient(again):
        storage = again.state.console.storage
        assert sorted(again.state.console.interrupted_at_start) == sorted([latched, running])
        row = storage.sessions.get(latched, clinic_id=None)
        assert row is not None
        assert (row.status, row.fault, row.stop_category) == ("interrupted", "overrun", "1")
        assert row.ended_at is not None
        assert storage.events.for_session(latched, clinic_id=None)[-1].kind == "interrupted"
        assert storage.sessions.get(running, clinic_id=None).status == "interrupted"
        assert storage.sessions.get(failed, clinic_id=None).status == "failed"
        assert storage.sessions.get(done, clinic_id=None) == before


def test_a_failed_migration_leaves_the_previous_version(tmp_path: Path) -> None:
    migrations = tmp_path / "migrations"
    migrations.mkdir()
    (migrations / "0001_a.sql").write_text("CREATE TABLE a (x INTEGER);\n")
    (migrations / "0002_b.sql").write_text("CREATE TABLE b (x INTEGER);\nNOT SQL;\n")
    with pytest.raises(sqlite3.OperationalError):
        Database(tmp_path / "db.sqlite3", migrations)
    conn = sqlite3.connect(tmp_path / "db.sqlite3")
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 1
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    conn.close()
    assert "a" in tables and "b" not in tables


def test_progress_reports_the_rom_reached_per_session_joint_and_leg(
        world: dict[str, Any]) -> None:
    """A bilateral gait session at the fast pace: per leg and joint, the progress's reached
    ROM is the recorded measured angle's min and max over the active part (clinical, rad),
    beside the measured and effective ROM it was planned with; a session whose metrics
    predate the reached ROM reads null, not an error."""
    c, h = world["alice"], world["alice_h"]
    rom = {"hip": {"min_deg": -10.0, "max_deg": 60.0}, "knee": {"min_deg": 0.0,
                                                                "max_deg": 100.0}}
    r = c.post("/api/v1/patients", json={**PATIENT, "code": "ROM-1", "affected_side": "both",
                                         "rom": rom}, headers=h)
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    r = c.post("/api/v1/sessions", json={"patient_id": pid, "routine": "gait", "legs": "both",
                                         "pace": "fast", "duration_s": 4.0}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    deadline = time.monotonic() + 120
    while (s := c.get(f"/api/v1/sessions/{sid}").json())["ended_at"] is None:
        assert time.monotonic() < deadline, s["status"]
        time.sleep(0.2)
    assert s["status"] == "finished", s
    legs = c.get(f"/api/v1/sessions/{sid}/samples",
                 params={"channels": "t,state,q_deg", "every": 1}).json()["legs"]
    assert set(legs) == {"left", "right"}
    idle = STATES.index(SessionState.IDLE)
    progress = c.get(f"/api/v1/patients/{pid}/progress").json()
    (entry,) = progress["sessions"]
    assert entry["legs_run"] == "both"
    assert set(entry["joints"]) == {f"{leg}_{j}" for leg in ("left", "right")
                                    for j in ("hip", "knee")}
    for leg, got in legs.items():
        active = np.asarray(got["state"]) != idle
        q = np.asarray(got["q_deg"])[active]
        assert q.shape[0] > 1000
        for k, joint in enumerate(("hip", "knee")):
            j = entry["joints"][f"{leg}_{joint}"]
            assert (j["leg"], j["joint"]) == (leg, joint)
            lo, hi = j["rom_reached_rad"]  # the JSON is radians …
            np.testing.assert_allclose(np.degrees(j["rom_reached_rad"]),
                                       [q[:, k].min(), q[:, k].max()], atol=1e-9)
            assert hi - lo > 0.0  # … of a joint that moved
            assert j["rom_measured_rad"] == pytest.approx(
                [math.radians(rom[joint]["min_deg"]), math.radians(rom[joint]["max_deg"])])
    # effective = the device's ROM ∩ the measured one (the gait device: hip −14…90°,
    # knee 0…110°)
    assert entry["joints"]["left_hip"]["rom_effective_rad"] == pytest.approx(
        [math.radians(-10.0), math.radians(60.0)])
    assert entry["joints"]["right_knee"]["rom_effective_rad"] == pytest.approx(
        [0.0, math.radians(100.0)])
    # A session recorded before the reached ROM was stored: null, the rest as before.
    conn = sqlite3.connect(world["db"])
    try:
        with conn:
            conn.execute("UPDATE sessions SET metrics = json_remove(metrics, '$.rom_reached') "
                         "WHERE id = ?", (sid,))
    finally:
        conn.close()
    r = c.get(f"/api/v1/patients/{pid}/progress")
    assert r.status_code == 200, r.text
    old = r.json()["sessions"][0]["joints"]["left_knee"]
    assert old["rom_reached_rad"] is None
    assert old["tracking_rmse_deg"] == entry["joints"]["left_knee"]["tracking_rmse_deg"]


def test_a_refused_option_is_named_where_the_request_sent_it(world: dict[str, Any]) -> None:
    # The runtime names these from its own root (session.plant, session.sea.stiffness[0]);
    # the request sent them in options, and the 422 says so. Nothing is created.
    alice, h, pid = world["alice"], world["alice_h"], world["patient_a"]
    before = _counts(world["db"])
    for routine, options, loc in (
            ("acl", {"plant": "sea"}, ["options", "plant"]),
            ("gait", {"plant": "sea", "sea": {"stiffness": [20.0, 1719.0]}},
             ["options", "sea", "stiffness", 0])):
        for path in ("/api/v1/sessions/preview", "/api/v1/sessions"):
            r = alice.post(path, json={"patient_id": pid, "routine": routine, "pace": "fast",
                                       "duration_s": 2.0, "options": options}, headers=h)
            assert r.status_code == 422, r.text
            assert r.json()["detail"][0]["loc"] == ["body", *loc], r.text
    assert _counts(world["db"]) == before
