"""A custom routine: joint angles sampled at a uniform rate (an uploaded CSV or OpenSim
``.mot``, parsed outside the core), played through a C² cubic spline.

The table is ``rows = ((t, q1, q2), …)``: time [s] and the two joints' clinical angles
[rad] of the session's device — **one leg's** table, played on whichever leg the session
drives — or ``rows = ((t, q1_left, q2_left, q1_right, q2_right), …)``: a **two-leg** table
(:data:`TWO_LEGS`), each leg's own angles on one time base, as a gait lab records both
sides. Every row has the width of the first. :func:`check_table` refuses, naming the row
(``routine_table[i]``, or ``routine_table[i][j]`` for a value) and the allowed range:

* fewer than :data:`MIN_SAMPLES` or more than :data:`MAX_SAMPLES` rows, a non-finite value,
  times that do not increase;
* a **sample rate** outside [:data:`MIN_RATE`, :data:`MAX_RATE`] Hz, or steps that are not
  uniform (each within :data:`RATE_JITTER` of the mean: a recording with dropped frames);
* a duration below :data:`MIN_DURATION`;
* a recording that is **not smooth**: the spline's speed above :data:`MAX_SPEED` or its
  acceleration above :data:`MAX_ACCELERATION` anywhere (noise, a step, a jump between two
  frames all show up as an acceleration the actuators cannot and should not deliver);
* repeated (``repetitions > 1``) but not closed: its last angles more than
  :data:`CLOSE_TOLERANCE` from its first.

Decisions:

* **A custom routine is played as recorded, never scaled or shifted** (unlike the built-in
  routines, which :func:`~exocore.routines.base.fit_into_rom` fits into the effective ROM):
  a prescribed motion that is silently shrunk is not the prescription. It must fit the
  effective ROM (patient ∩ device, minus the braking margin) or the session is refused
  (:func:`exocore.session.build_session`, naming the first row outside).
* The spline is scipy's cubic spline, "not-a-knot" at the ends for one play — the lead-in
  and lead-out quintics match whatever position, speed and acceleration the table starts
  and ends with — and periodic when it repeats (a closed table's last sample is set to its
  first, within :data:`CLOSE_TOLERANCE`), so the repeats join C².
* **A two-leg table's columns are each their leg's own trajectory**: the left leg plays
  columns 1–2, the right leg columns 3–4 (:func:`leg_columns`), each checked against that
  leg's effective ROM; a session of one leg plays that leg's columns. Every bound above
  applies to each of the four columns (its error names the column, ``[i][3]`` is the right
  leg's first joint).
* **A one-leg table does not drive both legs**: ``legs = "both"`` with a one-leg table is
  refused at ``legs`` (:meth:`exocore.session.SessionConfig._check_table`), not mirrored
  with a half-cycle shift. Why: a custom routine is played as recorded; the half-cycle
  relation is the built-in gait's assumption about a symmetric healthy gait, and a
  clinician uploads a custom routine precisely when the prescribed motion is not the
  template (an asymmetric gait, a one-sided exercise). Inventing the other leg's motion —
  and, for a table played once, which half of it to start with — is not the prescription;
  a gait lab's file has both sides, and a two-leg table is one column pair away.
* The speed and acceleration bounds are checked on the spline at every sample and seven
  points between samples (q̈ is linear between samples, so its extremes are at the samples;
  q̇'s are between them, within a fraction of a percent on that grid). :data:`MAX_SPEED`
  stays below the supervisor's default joint-speed limit (π rad/s) so a tracked routine does
  not trip it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from exocore.routines.base import stack_reference
from exocore.validation import ConfigError

MIN_SAMPLES = 10
MAX_SAMPLES = 20_000
MIN_RATE, MAX_RATE = 20.0, 500.0  # [Hz]
RATE_JITTER = 0.01  # each step within 1 % of the mean step
MIN_DURATION = 1.0  # [s]
MAX_SPEED = 3.0  # [rad/s] ≈ 172 °/s
MAX_ACCELERATION = 30.0  # [rad/s²] ≈ 1719 °/s²
CLOSE_TOLERANCE = math.radians(0.5)  # [rad]
_BETWEEN = 8  # grid points per sample interval for the smoothness bounds
#: The legs of a two-leg table, in its column order (after the time column: each leg's two
#: joints), and the row widths of a one-leg and a two-leg table.
TWO_LEGS = ("left", "right")
ONE_LEG_WIDTH, TWO_LEG_WIDTH = 3, 5


def _row_near(times: np.ndarray, t: float) -> int:
    return int(np.clip(np.searchsorted(times, t), 0, times.size - 1))


def table_legs(rows: Sequence[Sequence[float]]) -> int:
    """1 for a one-leg table (rows of 3), 2 for a two-leg one (rows of 5), from its first
    row (:func:`check_table` checks the others); a table of another width is refused."""
    width = len(rows[0]) if len(rows) else ONE_LEG_WIDTH
    if width not in (ONE_LEG_WIDTH, TWO_LEG_WIDTH):
        raise ConfigError("routine_table[0]", f"routine_table[0] must be (t [s], q1, q2 "
                                              "[rad]) for one leg or (t [s], q1_left, "
                                              "q2_left, q1_right, q2_right [rad]) for both "
                                              f"legs, got {width} values")
    return 1 if width == ONE_LEG_WIDTH else 2


def leg_columns(n_legs: int, leg: str) -> slice:
    """The columns of ``leg``'s two angles in a table of ``n_legs`` legs (a one-leg table's
    are any leg's)."""
    if n_legs == 1:
        return slice(1, 3)
    first = 1 + 2 * TWO_LEGS.index(leg)
    return slice(first, first + 2)


def column_names(joint_names: tuple[str, str], n_legs: int) -> tuple[str, ...]:
    """The angle columns' names in messages: ``knee``, or ``left knee`` in a two-leg table."""
    if n_legs == 1:
        return joint_names
    return tuple(f"{leg} {j}" for leg in TWO_LEGS for j in joint_names)


def check_table(rows: Sequence[Sequence[float]], joint_names: tuple[str, str] = ("q1", "q2"),
                repetitions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,) from 0 [s], clinical angles (N, 2) — (N, 4) for a two-leg table, left
    then right — [rad]) of a valid table; raises :class:`ConfigError` naming
    ``routine_table[i]`` otherwise (module docstring)."""
    n = len(rows)
    if not MIN_SAMPLES <= n <= MAX_SAMPLES:
        raise ConfigError("routine_table", f"routine_table has {n} rows; a custom routine "
                                           f"needs {MIN_SAMPLES} to {MAX_SAMPLES}")
    n_legs = table_legs(rows)
    names = column_names(joint_names, n_legs)
    width = 1 + len(names)
    for i, row in enumerate(rows):
        if len(row) != width:
            raise ConfigError(f"routine_table[{i}]", f"routine_table[{i}] must be (t [s], "
                                                     f"{', '.join(names)} [rad]) like row "
                                                     f"0, got {len(row)} values")
    arr = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise ConfigError(f"routine_table[{i}][{j}]",
                          f"routine_table[{i}][{j}] must be a finite number, got {arr[i, j]}")
    times = arr[:, 0] - arr[0, 0]
    steps = np.diff(times)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise ConfigError(f"routine_table[{i}][0]",
                          f"routine_table[{i}][0]: time {arr[i, 0]:g} s does not follow "
                          f"{arr[i - 1, 0]:g} s (times must increase)")
    duration = float(times[-1])
    mean = duration / (n - 1)
    rate = 1.0 / mean
    if not MIN_RATE <= rate <= MAX_RATE:
        raise ConfigError("routine_table", f"routine_table: sample rate {rate:.4g} Hz is "
                                           f"outside {MIN_RATE:g} to {MAX_RATE:g} Hz")
    off = np.abs(steps - mean) > RATE_JITTER * mean
    if off.any():
        i = int(np.argmax(off)) + 1
        raise ConfigError(f"routine_table[{i}][0]",
                          f"routine_table[{i}][0]: step {1e3 * steps[i - 1]:.4g} ms from the "
                          f"previous row is not the table's {1e3 * mean:.4g} ms (uniform "
                          f"sampling: each step within {100 * RATE_JITTER:g} % of the mean)")
    if duration < MIN_DURATION:
        raise ConfigError("routine_table", f"routine_table lasts {duration:g} s; at least "
                                           f"{MIN_DURATION:g} s")
    q = arr[:, 1:].copy()
    if repetitions > 1:
        gap = np.abs(q[-1] - q[0])
        if (gap > CLOSE_TOLERANCE).any():
            j = int(np.argmax(gap))
            raise ConfigError(f"routine_table[{n - 1}][{j + 1}]",
                              f"routine_table[{n - 1}][{j + 1}]: repeated {repetitions} times, "
                              f"the table must end where it starts; {names[j]} ends "
                              f"{math.degrees(gap[j]):.2f}° away (at most "
                              f"{math.degrees(CLOSE_TOLERANCE):g}°)")
        q[-1] = q[0]
    spline = _spline(times, q, repetitions)
    grid = np.linspace(0.0, duration, (n - 1) * _BETWEEN + 1)
    for order, bound, what, unit in ((1, MAX_SPEED, "speed", "°/s"),
                                     (2, MAX_ACCELERATION, "acceleration", "°/s²")):
        values = np.abs(spline(grid, order))
        worst = np.unravel_index(int(np.argmax(values)), values.shape)
        k, j = int(worst[0]), int(worst[1])
        if values[k, j] > bound:
            i = _row_near(times, float(grid[k]))
            raise ConfigError(
                f"routine_table[{i}][{j + 1}]",
                f"routine_table[{i}][{j + 1}] (t = {grid[k]:.3f} s): the recording is not "
                f"smooth enough — {names[j]} {what} reaches "
                f"{math.degrees(values[k, j]):.0f} {unit}, at most "
                f"{math.degrees(bound):.0f} {unit} (low-pass filter or slow the recording)")
    return times, arr[:, 1:]


def _spline(times: np.ndarray, q: np.ndarray, repetitions: int) -> CubicSpline:
    return CubicSpline(times, q, axis=0,
                       bc_type="periodic" if repetitions > 1 else "not-a-knot")


@dataclass(frozen=True, slots=True, eq=False)
class TabulatedRoutine:
    """The table's angles (model coordinates, ``q_model`` (N, 2) at ``times`` (N,) from 0),
    through a cubic spline, ``repetitions`` times back to back (module docstring)."""

    times: np.ndarray  # [s]
    q_model: np.ndarray  # [rad]
    repetitions: int = 1
    _spline: CubicSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        q = np.array(self.q_model, dtype=float)
        if self.repetitions > 1:
            q[-1] = q[0]  # closed within CLOSE_TOLERANCE (check_table)
        object.__setattr__(self, "_spline", _spline(np.asarray(self.times, float), q,
                                                    self.repetitions))

    @property
    def period(self) -> float:
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        return self.repetitions * self.period

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """(N, 6) reference; before 0 and after the end the first and last states hold."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        k = np.clip(np.floor(t / self.period), 0, self.repetitions - 1)
        local = np.clip(t - k * self.period, 0.0, self.period)
        return stack_reference(self._spline(local), self._spline(local, 1),
                               self._spline(local, 2))

    def first_outside(self, low: np.ndarray, high: np.ndarray
                      ) -> tuple[int, int, float, float] | None:
        """(row, joint, time [s], angle [rad, model]) of the first sample (or point between
        samples, on the smoothness grid) outside ``[low, high]`` (model coordinates), or
        None when the routine lies inside."""
        n = self.times.size
        grid = np.linspace(0.0, self.period, (n - 1) * _BETWEEN + 1)
        q = self._spline(grid)
        out = (q < low) | (q > high)
        if not out.any():
            return None
        k = int(np.argmax(out.any(axis=1)))
        j = int(np.argmax(out[k]))
        return _row_near(self.times, float(grid[k])), j, float(grid[k]), float(q[k, j])


__all__ = ["MAX_ACCELERATION", "MAX_RATE", "MAX_SAMPLES", "MAX_SPEED", "MIN_DURATION",
           "MIN_RATE", "MIN_SAMPLES", "TWO_LEGS", "TabulatedRoutine", "check_table",
           "column_names", "leg_columns", "table_legs"]
