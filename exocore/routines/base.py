"""Routines: pure functions of time giving q_d, q̇_d, q̈_d analytically.

A routine maps sample times t [s] (any 1-D array) to an (N, 6) array laid out as

    [q_d1, q_d2, q̇_d1, q̇_d2, q̈_d1, q̈_d2]        [rad, rad/s, rad/s²]

in the model's coordinates. This is the layout the controllers read, so a routine's output
goes to the simulator (or the runtime) without copying.

This module holds the building blocks the concrete routines share: Fourier series with
analytic derivatives, quintic (minimum-jerk) transitions, affine scaling into the effective
ROM, and the session trajectory (lead-in → routine → lead-out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.validation import ConfigError, check_range

REF_WIDTH = 6  # columns of a reference array


@runtime_checkable
class Routine(Protocol):
    """Anything that gives the reference of one leg over ``[0, duration]``."""

    @property
    def duration(self) -> float: ...  # [s]

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...  # (N, 6)


def stack_reference(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """(N, 2) × 3 → the (N, 6) reference layout."""
    return np.ascontiguousarray(np.concatenate([q, qd, qdd], axis=1))


@dataclass(frozen=True, slots=True)
class FourierSeries:
    """f(x) = c0 + Σₖ aₖ cos(k ω x) + bₖ sin(k ω x), k = 1..n, with analytic derivatives."""

    c0: float
    a: tuple[float, ...]
    b: tuple[float, ...]
    omega: float  # [rad per unit of x]

    def __post_init__(self) -> None:
        if len(self.a) != len(self.b):
            raise ConfigError("a", "Fourier series needs as many cosine as sine coefficients")

    def derivatives(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, f', f'') at x."""
        out = evaluate_series((self,), x)
        return out[0, 0], out[0, 1], out[0, 2]


def evaluate_series(series: tuple[FourierSeries, ...], x: np.ndarray) -> np.ndarray:
    """(f, f', f'') of several series sharing ω at x, shape (len(series), 3, N).

    Series of one routine share their frequency (the knee and ankle of one ACL cycle, the hip
    and knee of one gait phase), so the trigonometry is done once for all of them.
    """
    omega = series[0].omega
    if any(sr.omega != omega for sr in series):
        raise ConfigError("omega", "series evaluated together must share ω")
    k = max(len(sr.a) for sr in series)
    a = np.zeros((len(series), k))
    b = np.zeros((len(series), k))
    for i, sr in enumerate(series):
        a[i, : len(sr.a)] = sr.a
        b[i, : len(sr.b)] = sr.b
    c0 = np.array([sr.c0 for sr in series], dtype=np.float64)
    xs = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    out = np.empty((len(series), 3, xs.size))
    _fourier_eval(xs, c0, a, b, omega, out)
    return out


@nb.njit(types.void(types.float64[::1], types.float64[::1], types.float64[:, ::1],
                    types.float64[:, ::1], types.float64, types.float64[:, :, ::1]),
         **KERNEL_OPTIONS)
def _fourier_eval(x: np.ndarray, c0: np.ndarray, a: np.ndarray, b: np.ndarray, omega: float,
                  out: np.ndarray) -> None:
    """Series and derivatives by the angle-addition recurrence: two trig calls per sample
    for all series instead of two per harmonic and series (a 60 s session's reference is
    60 000 samples)."""
    m, n = a.shape
    for i in range(x.shape[0]):
        c1 = math.cos(omega * x[i])
        s1 = math.sin(omega * x[i])
        for j in range(m):
            # Local accumulators (registers); the cheap recurrence is redone per series.
            ck, sk = c1, s1
            f, f1, f2 = c0[j], 0.0, 0.0
            for k in range(1, n + 1):
                kw = k * omega
                ak, bk = a[j, k - 1], b[j, k - 1]
                val = ak * ck + bk * sk
                f += val
                f1 += kw * (bk * ck - ak * sk)
                f2 -= kw * kw * val
                ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
            out[j, 0, i] = f
            out[j, 1, i] = f1
            out[j, 2, i] = f2


def smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(x) = 10x³ − 15x⁴ + 6x⁵ on [0, 1] (x clamped to it), with s'(x) and s''(x): the
    minimum-jerk weight, 0 → 1 with zero slope and curvature at both ends (C²)."""
    x = np.clip(x, 0.0, 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    s1 = 30.0 * x * x * (1.0 - x) ** 2
    s2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s, s1, s2


def quintic(t: np.ndarray, duration: float, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Quintic transition matching position, velocity and acceleration at both ends.

    ``start``/``end`` are (6,) states in the reference layout. With zero end velocities and
    accelerations this is the minimum-jerk profile x0 + (x1 − x0)(10s³ − 15s⁴ + 6s⁵); in
    general it is the minimum-jerk trajectory for the given boundary conditions.
    """
    T = duration
    s = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)[:, None]
    p0, v0, a0 = start[0:2], start[2:4] * T, start[4:6] * T * T
    p1, v1, a1 = end[0:2], end[2:4] * T, end[4:6] * T * T
    # Coefficients of p(s) = Σ cᵢ sⁱ in normalised time s = t/T.
    c0, c1, c2 = p0, v0, 0.5 * a0
    c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    q = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    qd = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / T
    qdd = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (T * T)
    return stack_reference(q, qd, qdd)


def transition_duration(start: np.ndarray, end: np.ndarray, max_speed: float,
                        minimum: float) -> float:
    """Shortest quintic duration whose rest-to-rest peak speed (1.875 Δ/T) is ≤ max_speed."""
    delta = float(np.max(np.abs(end[0:2] - start[0:2])))
    return max(minimum, 1.875 * delta / max_speed)


@dataclass(frozen=True, slots=True)
class AffineMap:
    """q' = offset + scale·q per joint (velocities and accelerations scale by ``scale``)."""

    scale: tuple[float, float] = (1.0, 1.0)
    offset: tuple[float, float] = (0.0, 0.0)  # [rad]

    def apply(self, ref: np.ndarray) -> np.ndarray:
        """Map ``ref`` (N, 6) in place and return it."""
        if self.scale != (1.0, 1.0):
            ref *= np.tile(np.asarray(self.scale), 3)
        if self.offset != (0.0, 0.0):
            ref[:, 0:2] += np.asarray(self.offset)
        return ref


@dataclass(frozen=True, slots=True)
class MappedRoutine:
    """A routine passed through an :class:`AffineMap` (exactly as smooth as the original)."""

    base: Routine
    mapping: AffineMap

    @property
    def duration(self) -> float:
        return self.base.duration

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return self.mapping.apply(self.base.evaluate(t))


def routine_range(routine: Routine, step: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of q_d per joint over the routine [rad].

    Sampled every ``step``, then each extremum is refined with one Newton step on q̇ = 0
    from the sample's q̇ and q̈, so an extremum between samples is not missed.
    """
    n = max(2, math.ceil(routine.duration / step) + 1)
    t = np.linspace(0.0, routine.duration, n)
    ref = routine.evaluate(t)
    lo, hi = ref[:, 0:2].min(axis=0), ref[:, 0:2].max(axis=0)
    for j in range(2):
        for k in (int(np.argmin(ref[:, j])), int(np.argmax(ref[:, j]))):
            qdd = ref[k, 4 + j]
            if qdd == 0.0:
                continue
            tk = float(np.clip(t[k] - ref[k, 2 + j] / qdd, 0.0, routine.duration))
            v = float(routine.evaluate(np.array([tk]))[0, j])
            lo[j], hi[j] = min(lo[j], v), max(hi[j], v)
    return lo, hi


#: Below this the routine would no longer be the exercise it is meant to be.
MIN_ROM_SCALE = 0.2


def fit_into_rom(routine: Routine, rom_low: np.ndarray, rom_high: np.ndarray,
                 joint_names: tuple[str, str]) -> MappedRoutine:
    """Scale and shift a routine (affinely, never clipped) so it lies inside [rom_low, rom_high].

    The bounds are the effective ROM in model coordinates, braking margins already removed.
    Where the routine fits it is left alone; where it is wider it is scaled about its own
    centre to fit; then it is shifted by the least amount that brings it inside. A joint
    whose allowed width is below ``MIN_ROM_SCALE`` of the routine's range is refused.
    """
    lo, hi = routine_range(routine)
    scale = [1.0, 1.0]
    offset = [0.0, 0.0]
    for i in range(2):
        width, allowed = hi[i] - lo[i], rom_high[i] - rom_low[i]
        if allowed <= 0.0:
            raise ConfigError(
                f"rom.{joint_names[i]}",
                f"{joint_names[i]}: the effective range of motion is empty once the braking "
                f"margins are removed ({math.degrees(rom_low[i]):.1f}° to "
                f"{math.degrees(rom_high[i]):.1f}° in model coordinates)")
        s = 1.0 if width <= allowed else allowed / width
        if s < MIN_ROM_SCALE:
            raise ConfigError(
                f"rom.{joint_names[i]}",
                f"{joint_names[i]}: the routine spans {math.degrees(width):.1f}° but only "
                f"{math.degrees(allowed):.1f}° of motion is allowed; it would be scaled to "
                f"{100 * s:.0f}% (minimum {100 * MIN_ROM_SCALE:.0f}%)")
        centre = 0.5 * (lo[i] + hi[i])
        new_lo, new_hi = centre + s * (lo[i] - centre), centre + s * (hi[i] - centre)
        shift = max(0.0, rom_low[i] - new_lo) - max(0.0, new_hi - rom_high[i])
        scale[i] = s
        offset[i] = centre * (1.0 - s) + shift
    return MappedRoutine(routine, AffineMap((scale[0], scale[1]), (offset[0], offset[1])))


# Phase codes of a session trajectory, for metrics windows and telemetry.
PHASE_LEAD_IN, PHASE_ROUTINE, PHASE_LEAD_OUT = 0, 1, 2
PHASE_NAMES = ("lead_in", "routine", "lead_out")


@dataclass(frozen=True, slots=True)
class SessionTrajectory:
    """Lead-in (from the measured pose) → routine → lead-out (to rest), C² throughout.

    ``lead_in``/``lead_out`` of 0 s skip that part (the paper's own conditions start the
    routine at t = 0).
    """

    routine: Routine
    start_pose: tuple[float, float]  # [rad] measured pose, model coordinates
    rest_pose: tuple[float, float]  # [rad]
    lead_in: float  # [s]
    lead_out: float  # [s]
    _start: np.ndarray = field(init=False, repr=False, compare=False)
    _end: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("lead_in", self.lead_in, 0.0, 120.0, "s")
        check_range("lead_out", self.lead_out, 0.0, 120.0, "s")
        first = self.routine.evaluate(np.array([0.0]))[0]
        last = self.routine.evaluate(np.array([self.routine.duration]))[0]
        object.__setattr__(self, "_start", first)
        object.__setattr__(self, "_end", last)

    @property
    def duration(self) -> float:
        return self.lead_in + self.routine.duration + self.lead_out

    @property
    def routine_window(self) -> tuple[float, float]:
        return self.lead_in, self.lead_in + self.routine.duration

    def phase(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        t0, t1 = self.routine_window
        # A sample within a nanosecond of the routine's end belongs to the routine, so the
        # grid's floating-point rounding cannot move the last sample into the lead-out.
        return np.where(t < t0, PHASE_LEAD_IN,
                        np.where(t <= t1 + 1e-9, PHASE_ROUTINE, PHASE_LEAD_OUT))

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.empty((t.size, REF_WIDTH))
        t0, t1 = self.routine_window
        ph = self.phase(t)
        for phase in (PHASE_LEAD_IN, PHASE_ROUTINE, PHASE_LEAD_OUT):
            m = ph == phase
            if not m.any():
                continue
            # Sample grids are sorted, so each phase is one slice (no boolean-mask copies).
            idx = np.flatnonzero(m)
            sl: slice | np.ndarray = (slice(idx[0], idx[-1] + 1)
                                      if idx[-1] - idx[0] + 1 == idx.size else idx)
            if phase == PHASE_ROUTINE:
                out[sl] = self.routine.evaluate(t[sl] - t0)
            elif phase == PHASE_LEAD_IN:
                rest = np.zeros(REF_WIDTH)
                rest[0:2] = self.start_pose
                out[sl] = quintic(t[sl], self.lead_in, rest, self._start)
            elif self.lead_out > 0.0:
                end = np.zeros(REF_WIDTH)
                end[0:2] = self.rest_pose
                out[sl] = quintic(t[sl] - t1, self.lead_out, self._end, end)
            else:
                # No lead-out: past the end (rounding of the sample grid) the routine's
                # final state holds.
                out[sl] = self._end
        return out
