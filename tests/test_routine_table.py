"""A custom routine from a table (exocore.routines.table): played as recorded through a C²
spline, refused naming the row and the allowed range (rate, uniform steps, smoothness,
closure when repeated, the effective ROM)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from exocore.preview import preview_limits
from exocore.routines import table
from exocore.routines.table import TabulatedRoutine, check_table
from exocore.session import Patient, SessionConfig, build_session
from exocore.validation import ConfigError

RATE = 100.0


def acl_rows(seconds: float = 10.0, rate: float = RATE, knee_mid: float = 40.0
             ) -> list[tuple[float, float, float]]:
    """A smooth knee–ankle table: a 5 s sine on each joint (clinical radians)."""
    t = np.arange(round(seconds * rate) + 1) / rate
    knee = np.radians(knee_mid + 30.0 * np.sin(2 * np.pi * t / 5.0))
    ankle = np.radians(30.0 + 10.0 * np.sin(2 * np.pi * t / 5.0))
    return [(float(a), float(b), float(c)) for a, b, c in zip(t, knee, ankle, strict=True)]


def test_the_spline_passes_through_the_samples_with_the_right_derivatives() -> None:
    rows = acl_rows()
    times, q = check_table(rows, ("knee", "ankle"))
    routine = TabulatedRoutine(times, q)
    ref = routine.evaluate(times)
    np.testing.assert_allclose(ref[:, 0:2], q, atol=1e-12)
    mid = times[100:900] + 0.005  # between samples
    w = 2 * np.pi / 5.0
    got = routine.evaluate(mid)
    np.testing.assert_allclose(got[:, 2], np.radians(30.0) * w * np.cos(w * mid), atol=1e-4)
    np.testing.assert_allclose(got[:, 4], -np.radians(30.0) * w * w * np.sin(w * mid),
                               atol=2e-3)
    assert routine.duration == pytest.approx(10.0)


def test_a_repeated_closed_table_joins_smoothly() -> None:
    rows = acl_rows(5.0)  # one period: closed
    times, q = check_table(rows, ("knee", "ankle"), repetitions=3)
    routine = TabulatedRoutine(times, q, repetitions=3)
    assert routine.duration == pytest.approx(15.0)
    join = routine.evaluate(np.array([5.0 - 1e-9, 5.0 + 1e-9]))
    np.testing.assert_allclose(join[0], join[1], atol=1e-6)


@pytest.mark.parametrize(("mutate", "field", "text"), [
    (lambda r: r[:5], "routine_table", "needs 10 to 20000"),
    (lambda r: [r[0], r[2], r[1], *r[3:]], "routine_table[2][0]", "times must increase"),
    (lambda r: [*r[:50], (r[50][0] + 0.004, *r[50][1:]), *r[51:]], "routine_table[50][0]",
     "within 1 %"),
    (lambda r: [(10 * t, a, b) for t, a, b in r], "routine_table", "outside 20 to 500 Hz"),
    (lambda r: [*r[:300], *((t, a + math.radians(15.0), b) for t, a, b in r[300:])],
     "routine_table[300][1]", "not smooth"),
    (lambda r: [(t, a, float("nan") if i == 7 else b) for i, (t, a, b) in enumerate(r)],
     "routine_table[7][2]", "finite"),
])
def test_bad_tables_are_refused_naming_the_row(mutate, field: str, text: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match=text) as err:
        check_table(mutate(acl_rows()), ("knee", "ankle"))
    assert err.value.field == field


def test_the_smoothness_bounds_are_the_declared_ones() -> None:
    # A sine whose peak speed is just under / over MAX_SPEED.
    def rows(peak_speed: float) -> list[tuple[float, float, float]]:
        w = 2 * np.pi / 2.0
        amp = peak_speed / w
        t = np.arange(201) / RATE
        return [(float(x), float(1.0 + amp * np.sin(w * x)), 0.5) for x in t]
    check_table(rows(0.98 * table.MAX_SPEED), ("knee", "ankle"))
    with pytest.raises(ConfigError, match="speed reaches"):
        check_table(rows(1.02 * table.MAX_SPEED), ("knee", "ankle"))


def test_a_repeated_table_must_end_where_it_starts() -> None:
    with pytest.raises(ConfigError, match="end where it starts") as err:
        check_table(acl_rows(4.0), ("knee", "ankle"), repetitions=2)
    assert err.value.field.startswith("routine_table[400]")


def test_a_session_plays_the_table_unscaled_inside_the_effective_rom() -> None:
    rows = acl_rows()
    cfg = SessionConfig(routine="acl", controller="hybrid", routine_table=tuple(rows),
                        repetitions=1)
    plan = build_session(cfg)
    lp = plan.legs[0]
    t0, t1 = lp.trajectory.routine_window
    assert t1 - t0 == pytest.approx(10.0)
    ref = lp.trajectory.evaluate(t0 + np.array([r[0] for r in rows]))
    clinical = plan.device.to_clinical(ref[:, 0:2])
    np.testing.assert_allclose(clinical, [r[1:] for r in rows], atol=1e-9)  # never scaled
    assert preview_limits(cfg).safe  # fits the ROM; clinical targets are judged apart


def test_a_table_outside_the_patients_rom_is_refused_not_scaled() -> None:
    rows = acl_rows()  # knee 10°…70°
    patient = Patient(rom_min=(math.radians(0.0), 0.0),
                      rom_max=(math.radians(60.0), math.radians(65.0)))
    cfg = SessionConfig(routine="acl", controller="hybrid", routine_table=tuple(rows),
                        repetitions=1, patient=patient)
    with pytest.raises(ConfigError, match=re.escape("outside the effective ROM 5.0° to 55.0°")
                       ) as err:
        build_session(cfg)
    row = int(err.value.field.split("[")[1].rstrip("]"))
    assert err.value.field.endswith("[1]")  # the knee
    assert math.degrees(rows[row][1]) == pytest.approx(55.0, abs=0.5)  # the first row out


@pytest.mark.parametrize(("extra", "field"), [({"legs": "both"}, "legs"),
                                              ({"duration": 5.0}, "duration")])
def test_options_a_table_leaves_no_meaning_to_are_refused(extra: dict[str, object],
                                                          field: str) -> None:
    with pytest.raises(ConfigError) as err:
        SessionConfig.from_dict({"routine": "gait", "routine_table": [
            [t, a, b] for t, a, b in acl_rows()], **extra})
    assert err.value.field == field
