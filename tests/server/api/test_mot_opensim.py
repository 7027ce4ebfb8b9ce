"""The ``.mot`` export is in gait2392's coordinates: an ACL session (the knee–ankle device,
one full cycle of its routine) and a default bilateral gait session, recorded through the
API, export gait2392's column names with every value inside gait2392's coordinate ranges,
each the recorded joint angle mapped by :mod:`exocore.models.opensim_coordinates`, with
gait2392's signs (knee flexion negative, dorsiflexion and hip flexion positive)."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.opensim_coordinates import (
    ANATOMICAL_RANGES_DEG,
    GAIT2392_RANGES_DEG,
    gait2392_degrees,
)
from server.app.services.custom_routines import Side, parse_mot
from server.app.services.exports import fetch_records
from server.cli.main import main
from tests.support.server import PATIENT, Console, console_with_patient

#: One ACL cycle is 17.95 s (exocore.routines.acl): 20 s visits every pose of the routine.
ACL_SECONDS = 20.0


def _recorded(console: Console, **body: Any) -> int:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"pace": "fast", **body}, headers=h)
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    deadline = time.monotonic() + 300.0
    while (s := c.get(f"/api/v1/sessions/{sid}", headers=h).json())["ended_at"] is None:
        assert time.monotonic() < deadline, s["status"]
        time.sleep(0.2)
    assert s["status"] == "finished", s
    return sid


def _mot(console: Console, sid: int) -> tuple[dict[str, str], list[str], np.ndarray, str]:
    r = console.client.get(f"/api/v1/sessions/{sid}/export/mot", headers=console.headers)
    assert r.status_code == 200, r.text
    head, sep, body = r.text.partition("endheader\n")
    assert sep, "no endheader"
    header = dict(line.partition("=")[::2] for line in head.splitlines() if "=" in line)
    lines = body.splitlines()
    names = lines[0].split("\t")
    return header, names, np.loadtxt(lines[1:], delimiter="\t", ndmin=2), r.text


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A recorded ACL session (the default patient, right leg) and a default gait session of
    both legs, each with its .mot and recorded samples."""
    with console_with_patient(tmp_path_factory.mktemp("mot")) as console:
        r = console.client.post("/api/v1/patients", json={**PATIENT, "code": "GAIT-1",
                                                          "affected_side": "both"},
                                headers=console.headers)
        assert r.status_code == 201, r.text
        acl = _recorded(console, patient_id=console.patient_id, duration_s=ACL_SECONDS)
        gait = _recorded(console, patient_id=r.json()["id"], routine="gait", legs="both")
        yield {label: {"mot": _mot(console, sid), "legs": fetch_records(console.client, sid),
                       "device": device}
               for label, sid, device in (("acl", acl, knee_ankle.DEVICE),
                                          ("gait", gait, gait_hip_knee.DEVICE))}


def test_the_mot_header_says_degrees_and_counts_its_table(sessions: dict[str, Any]) -> None:
    for got in sessions.values():
        header, names, data, _ = got["mot"]
        assert header["inDegrees"] == "yes"
        assert int(header["nRows"]) == data.shape[0] > 1000
        assert int(header["nColumns"]) == len(names) == data.shape[1]


def test_the_columns_are_gait2392s_coordinates_each_leg_on_its_side(
        sessions: dict[str, Any]) -> None:
    assert sessions["acl"]["mot"][1] == ["time", "knee_angle_r", "ankle_angle_r"]
    assert sessions["gait"]["mot"][1] == ["time", "hip_flexion_l", "knee_angle_l",
                                          "hip_flexion_r", "knee_angle_r"]


def test_every_coordinate_of_both_sessions_is_inside_gait2392s_range(
        sessions: dict[str, Any]) -> None:
    for label, got in sessions.items():
        _, names, data, _ = got["mot"]
        for k, name in enumerate(names[1:], start=1):
            lo, hi = GAIT2392_RANGES_DEG[name[:-2]]
            assert lo <= data[:, k].min() and data[:, k].max() <= hi, (
                label, name, data[:, k].min(), data[:, k].max(), (lo, hi))


def test_each_column_is_the_recorded_angle_in_gait2392s_coordinates(
        sessions: dict[str, Any]) -> None:
    for got in sessions.values():
        _, _, data, _ = got["mot"]
        legs = got["legs"]
        n = min(a.size for a in legs.values())
        np.testing.assert_allclose(data[:, 0], next(iter(legs.values()))["t"][:n], atol=1e-6)
        for k, arr in enumerate(legs.values()):
            expected = gait2392_degrees(got["device"], arr["q"][:n])
            np.testing.assert_allclose(data[:, 1 + 2 * k:3 + 2 * k], expected, atol=1e-5)


def test_the_acl_session_reads_as_gait2392_poses(sessions: dict[str, Any]) -> None:
    """Seated rest: knee ~90° flexed (knee_angle ≈ −90°), foot near perpendicular
    (ankle_angle ≈ −5°); the extension holds the knee nearly straight (≈ −5°) while the ankle
    plantarflexes (≈ −27°, negative) and dorsiflexes (≈ +17°, positive)."""
    _, _, data, _ = sessions["acl"]["mot"]
    t, knee, ankle = data[:, 0], data[:, 1], data[:, 2]
    assert knee.min() < -85.0 and -10.0 < knee.max() < 0.0
    rest = (t > 3.0) & (t < 5.0)
    assert np.all(knee[rest] < -85.0)
    np.testing.assert_allclose(ankle[rest], -5.0, atol=1.0)
    hold = knee > -10.0
    assert ankle[hold].min() < -20.0 and ankle[hold].max() > 12.0
    # Not the scale read as an angle from the shank's axis (its ankle ran −92…−32°).
    assert ankle.min() > -45.0


def test_the_gait_session_reads_as_gait2392_poses(sessions: dict[str, Any]) -> None:
    """Hip flexion positive (swing) and extension negative (push-off); the knee flexes to
    negative knee_angle, and straightens to about 0."""
    _, names, data, _ = sessions["gait"]["mot"]
    for side in ("l", "r"):
        hip, knee = data[:, names.index(f"hip_flexion_{side}")], \
            data[:, names.index(f"knee_angle_{side}")]
        assert hip.max() > 10.0 and hip.min() < -3.0
        assert knee.min() < -30.0 and abs(knee.max()) < 5.0


def test_an_exported_mot_reads_back_as_the_recorded_clinical_angles(
        sessions: dict[str, Any]) -> None:
    """The upload reader (a custom routine's .mot) inverts the export: the same mapping."""
    cases: tuple[tuple[str, Side], ...] = (("acl", "r"), ("gait", "both"))
    for label, side in cases:
        got = sessions[label]
        device, legs = got["device"], got["legs"]
        parsed = parse_mot(got["mot"][3].encode(), device.joint_names, side)
        rows = np.asarray(parsed.rows)
        n = rows.shape[0]
        clinical = np.concatenate([device.to_clinical(a["q"][:n]) for a in legs.values()],
                                  axis=1)
        np.testing.assert_allclose(rows[:, 1:], clinical, atol=1e-7)


def test_mot_check_reads_the_exports_ranges_and_refuses_a_coordinate_outside_gait2392(
        sessions: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = []
    for label, got in sessions.items():
        path = tmp_path / f"{label}.mot"
        path.write_text(got["mot"][3], encoding="utf-8")
        files.append(path)
    assert main(["mot-check", *map(str, files), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["inside"] is True
    for label, path in zip(sessions, files, strict=True):
        _, names, data, _ = sessions[label]["mot"]
        got = {c["coordinate"]: c for c in report["files"][str(path)]}
        assert list(got) == names[1:]
        for j, name in enumerate(names[1:], start=1):
            assert (got[name]["min_deg"], got[name]["max_deg"]) == (
                data[:, j].min(), data[:, j].max())
            assert tuple(got[name]["range_deg"]) == GAIT2392_RANGES_DEG[name[:-2]]
            body = ANATOMICAL_RANGES_DEG.get(name[:-2])
            assert got[name]["inside_anatomical"] == (None if body is None else bool(
                body[0] <= data[:, j].min() and data[:, j].max() <= body[1]))
    # Model angles written as they are (the export before gait2392's conventions): the
    # ankle's −87…−46° is inside gait2392's ±90° but past any ankle's (−40…+30°), and said.
    bad = tmp_path / "bad.mot"
    bad.write_text("inDegrees=yes\nendheader\ntime\tknee_angle_r\tankle_angle_r\n"
                   "0\t-90.7\t-87.0\n0.1\t-2.0\t-46.0\n", encoding="utf-8")
    assert main(["mot-check", str(bad)]) == 0
    out = capsys.readouterr().out
    assert ("ankle_angle_r      -87.0° …  -46.0°   gait2392 -90° … 90°   inside, past the "
            "anatomical -40° … 30°") in out
    assert "knee_angle_r       -90.7° …   -2.0°   gait2392 -120° … 10°   inside" in out
    radians = tmp_path / "radians.mot"
    radians.write_text("inDegrees=no\nendheader\ntime knee_angle_r\n0 0.5\n", encoding="utf-8")
    assert main(["mot-check", str(radians)]) == 1
    assert "28.6°   gait2392 -120° … 10°   OUTSIDE" in capsys.readouterr().out
    assert main(["mot-check", str(tmp_path / "acl.csv")]) == 2
    assert "acl.csv" in capsys.readouterr().err
