"""A session's reference in one compiled pass (reference generation in NumPy was about a
quarter of a simulated session).

:meth:`SessionTrajectory.evaluate` is NumPy over the whole grid: the phase masks, the gait's
amplitude ramp and its six column products, the affine map, the lead-in and lead-out quintics
each pass over 60 000 samples, and the Fourier series is evaluated sample by sample. Here the
same maths is one numba loop that writes each sample's six values once:

* the routine's Fourier series (:func:`exocore.routines.base._fourier_eval`'s recurrence),
* the gait's amplitude ramp, phase and knee sign (:class:`~exocore.routines.gait.GaitTrajectory`)
  or the ACL's per-joint excursion scale (:class:`~exocore.routines.acl.AclStraightLegExtension`),
* the ROM fit (:class:`~exocore.routines.base.AffineMap`),
* the lead-in and lead-out quintics of :class:`~exocore.routines.base.SessionTrajectory`.

:func:`session_reference` compiles the trajectories the sessions build (those routines, fitted
or not, truncated or not); any other routine — a virtual user's intention, a plug-in — takes
the NumPy path unchanged. The series is ``_fourier_eval``'s recurrence with the samples of a
block as the inner loop (so many samples' recurrences run side by side in SIMD lanes instead
of one serial chain per sample), everything around it is compiled without fused
multiply-adds in NumPy's order. The result differs from the NumPy path by an ulp or two
(≤ 1e-15 rad, tested ≤ 1e-12): the vectorised series contracts its products differently, and
NumPy's vectorised ``x**3`` in the gait's ramp rounds unlike both libm's ``pow`` and x·x·x.
Decision: the paper's conditions keep the NumPy reference
(:func:`exocore.session.simulate_plan`) — paper 001's ANTSMC switches discontinuously outside
its layer, and an ulp in q_d moved its chattering figure by 3 % — so Table III and every paper
figure stay bit for bit; clinical sessions take the compiled one.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.routines.acl import AclStraightLegExtension
from exocore.routines.base import REF_WIDTH, MappedRoutine, SessionTrajectory
from exocore.routines.gait import TWO_PI, GaitTrajectory

# Layout of the packed parameter vector ``p`` of the compiled reference.
_KIND, _LEAD_IN, _T1, _LEAD_OUT = 0, 1, 2, 3
_SCALE, _OFFSET = 4, 6  # affine map (2 + 2)
_START, _END, _REST, _FIRST = 8, 14, 20, 22  # lead-in from _START (6); lead-out to _END (6);
# _REST: start pose (2); _FIRST, _LAST: the routine's first and last samples (6 each)
_LAST = 28
_AMP, _RAMP, _PDOT, _PHASE = 34, 35, 36, 37  # gait
_ROM_SCALE, _ROM_REST = 38, 40  # ACL (2 + 2)
_OMEGA = 42
N_PARAMS = 43
KIND_GAIT, KIND_ACL = 0, 1
#: Everything around the series is compiled without fused multiply-adds, so it rounds as
#: NumPy does (which never fuses); the series keeps KERNEL_OPTIONS, as _fourier_eval has.
_EXACT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


@nb.njit(types.void(types.float64, types.float64, types.float64[::1], types.float64[::1],
                    types.float64[::1]), **_EXACT)
def _quintic_row(t: float, T: float, start: np.ndarray, end: np.ndarray,
                 out: np.ndarray) -> None:
    """One sample of :func:`exocore.routines.base.quintic` (the same coefficients)."""
    s = min(max(t / T, 0.0), 1.0)
    for j in range(2):
        p0, v0, a0 = start[j], start[2 + j] * T, start[4 + j] * T * T
        p1, v1, a1 = end[j], end[2 + j] * T, end[4 + j] * T * T
        c1, c2 = v0, 0.5 * a0
        c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        out[j] = p0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        out[2 + j] = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / T
        out[4 + j] = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (T * T)


_BLOCK = 256  # samples whose series are evaluated together (independent chains)


@nb.njit(types.void(types.float64[::1], types.int64, types.float64, types.float64[::1],
                    types.float64[:, ::1], types.float64[:, ::1], types.float64[:, :, ::1],
                    types.float64[:, ::1]), **KERNEL_OPTIONS)
def _series_block(x: np.ndarray, m: int, omega: float, c0: np.ndarray, a: np.ndarray,
                  b: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """(f, f', f'') of every series at x[0:m] into out[j, 0:3, i]: per sample exactly
    the operations of ``_fourier_eval`` in its order, but with the samples as the inner loop, so the
    harmonic recurrences of many samples run side by side (SIMD) instead of as one serial
    chain. ``work`` (4, ≥ m): cos, sin of the current harmonic and of the first."""
    ns, n = a.shape
    ck, sk, c1, s1 = work[0], work[1], work[2], work[3]
    for i in range(m):
        c1[i] = math.cos(omega * x[i])
        s1[i] = math.sin(omega * x[i])
    for j in range(ns):
        f0 = out[j, 0]
        f1 = out[j, 1]
        f2 = out[j, 2]
        for i in range(m):
            ck[i] = c1[i]
            sk[i] = s1[i]
            f0[i] = c0[j]
            f1[i] = 0.0
            f2[i] = 0.0
        for k in range(1, n + 1):
            kw = k * omega
            ak, bk = a[j, k - 1], b[j, k - 1]
            for i in range(m):
                c, sn = ck[i], sk[i]
                val = ak * c + bk * sn
                f0[i] += val
                f1[i] += kw * (bk * c - ak * sn)
                f2[i] -= kw * kw * val
                ck[i] = c * c1[i] - sn * s1[i]
                sk[i] = sn * c1[i] + c * s1[i]


@nb.njit(types.void(types.float64, types.float64[::1], types.float64[::1],
                    types.float64[:, ::1], types.float64[:, ::1], types.float64[:, ::1],
                    types.float64[::1]), **_EXACT)
def _routine_row(t: float, p: np.ndarray, c0: np.ndarray, a: np.ndarray, b: np.ndarray,
                 fs: np.ndarray, out: np.ndarray) -> None:
    """The fitted routine at routine time t from its series values ``fs`` (the routine's own
    evaluate, then the map)."""
    kind = int(p[_KIND])
    # Gait amplitude A(t) with its derivatives (the quintic smoothstep ramp).
    A, A1, A2 = p[_AMP], 0.0, 0.0
    if kind == KIND_GAIT and p[_RAMP] > 0.0:
        y = min(max(t / p[_RAMP], 0.0), 1.0)
        r = p[_RAMP]
        s0 = y * y * y * (10 - 15 * y + 6 * y * y)
        s1 = 30 * y * y * ((1 - y) * (1 - y))
        s2 = 60 * y * (1 - y) * (1 - 2 * y)
        A = p[_AMP] * s0
        A1 = p[_AMP] * s1 / r
        A2 = p[_AMP] * s2 / (r * r)
    for j in range(2):
        f, f1, f2 = fs[j, 0], fs[j, 1], fs[j, 2]
        if kind == KIND_GAIT:
            sign = 1.0 if j == 0 else -1.0
            pdot = p[_PDOT]
            q = sign * A * f
            qd = sign * (A1 * f + A * f1 * pdot)
            qdd = sign * (A2 * f + 2 * A1 * f1 * pdot + A * f2 * pdot * pdot)
        else:
            scale = p[_ROM_SCALE + j]
            if scale != 1.0:
                f = p[_ROM_REST + j] + scale * (f - p[_ROM_REST + j])
            q, qd, qdd = f, scale * f1, scale * f2
        sc = p[_SCALE + j]
        out[j] = q * sc + p[_OFFSET + j]
        out[2 + j] = qd * sc
        out[4 + j] = qdd * sc


# nogil: a long session's reference is one call (600 000 samples for 600 s), which the
# console's server makes beside the heartbeats it forwards (see exocore.simulator._run_loop).
@nb.njit(types.void(types.float64[::1], types.float64[::1], types.float64[::1],
                    types.float64[:, ::1], types.float64[:, ::1], types.float64[:, ::1]),
         nogil=True, **_EXACT)
def _fill(t: np.ndarray, p: np.ndarray, c0: np.ndarray, a: np.ndarray, b: np.ndarray,
          out: np.ndarray) -> None:
    row = np.empty(REF_WIDTH)
    fs = np.empty((a.shape[0], 3))
    rest = np.zeros(REF_WIDTH)
    start = p[_START:_START + REF_WIDTH].copy()
    first = p[_FIRST:_FIRST + REF_WIDTH].copy()
    last = p[_LAST:_LAST + REF_WIDTH].copy()
    end = p[_END:_END + REF_WIDTH].copy()
    rest[0], rest[1] = p[_REST], p[_REST + 1]
    t0, t1, lead_out = p[_LEAD_IN], p[_T1], p[_LEAD_OUT]
    gait = int(p[_KIND]) == KIND_GAIT
    xs = np.empty(_BLOCK)
    ts = np.empty(_BLOCK)
    block = np.empty((a.shape[0], 3, _BLOCK))
    work = np.empty((4, _BLOCK))
    n = t.shape[0]
    i = 0
    while i < n:
        ti = t[i]
        if t0 <= ti <= t1 + 1e-9:
            # A run of routine samples, up to a block: their series together.
            m = 0
            while m < _BLOCK and i + m < n and t0 <= t[i + m] <= t1 + 1e-9:
                tr = t[i + m] - t0
                ts[m] = tr
                xs[m] = p[_PHASE] + p[_PDOT] * tr if gait else tr
                m += 1
            _series_block(xs, m, p[_OMEGA], c0, a, b, block, work)
            for r in range(m):
                for j in range(a.shape[0]):
                    fs[j, 0], fs[j, 1], fs[j, 2] = block[j, 0, r], block[j, 1, r], block[j, 2, r]
                _routine_row(ts[r], p, c0, a, b, fs, row)
                for j in range(REF_WIDTH):
                    out[i + r, j] = row[j]
            i += m
            continue
        if ti < t0:
            _quintic_row(ti, t0, start, first, row)
        elif lead_out > 0.0:
            _quintic_row(ti - t1, lead_out, last, end, row)
        else:
            for j in range(REF_WIDTH):
                row[j] = last[j]
        for j in range(REF_WIDTH):
            out[i, j] = row[j]
        i += 1


def _unwrap(routine: Any) -> tuple[Any, tuple[float, float], tuple[float, float]]:
    """(base routine, scale, offset) of a routine, fitted or not, truncated or not."""
    scale, offset = (1.0, 1.0), (0.0, 0.0)
    if isinstance(routine, MappedRoutine):
        scale, offset = routine.mapping.scale, routine.mapping.offset
        routine = routine.base
    # The session's time-truncated routine wraps a base and only changes the duration.
    base = getattr(routine, "base", None)
    if base is not None and type(routine).__name__ == "_Truncated":
        routine = base
    return routine, scale, offset


def compile_trajectory(trajectory: SessionTrajectory
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The packed parameters (p, c0, a, b) of ``trajectory``, or None when its routine is not
    one the compiled reference knows (it then takes the NumPy path)."""
    routine, scale, offset = _unwrap(trajectory.routine)
    p = np.zeros(N_PARAMS)
    if isinstance(routine, GaitTrajectory):
        series = routine._series
        p[_KIND] = KIND_GAIT
        p[_AMP], p[_RAMP] = routine.amplitude, routine.ramp_time
        p[_PDOT], p[_PHASE] = TWO_PI / routine.period, routine.phase
    elif isinstance(routine, AclStraightLegExtension):
        series = (routine._knee, routine._ankle)
        p[_KIND] = KIND_ACL
        p[_ROM_SCALE:_ROM_SCALE + 2] = routine.rom_scale
        for j, sr in enumerate(series):
            p[_ROM_REST + j] = sr.derivatives(np.zeros(1))[0][0]
    else:
        return None
    if series[0].omega != series[1].omega:
        return None
    p[_OMEGA] = series[0].omega
    t0, t1 = trajectory.routine_window
    p[_LEAD_IN], p[_T1], p[_LEAD_OUT] = t0, t1, trajectory.lead_out
    p[_SCALE:_SCALE + 2] = scale
    p[_OFFSET:_OFFSET + 2] = offset
    p[_START:_START + 2] = trajectory.start_pose
    p[_REST:_REST + 2] = trajectory.start_pose
    p[_END:_END + 2] = trajectory.rest_pose
    p[_FIRST:_FIRST + REF_WIDTH] = trajectory._start
    p[_LAST:_LAST + REF_WIDTH] = trajectory._end
    k = max(len(s.a) for s in series)
    a = np.zeros((2, k))
    b = np.zeros((2, k))
    for j, sr in enumerate(series):
        a[j, :len(sr.a)] = sr.a
        b[j, :len(sr.b)] = sr.b
    c0 = np.array([s.c0 for s in series], dtype=np.float64)
    return p, c0, a, b


def session_reference(trajectory: SessionTrajectory, t: np.ndarray) -> np.ndarray:
    """``trajectory.evaluate(t)`` (N, 6), in one compiled pass when the routine is known."""
    packed = compile_trajectory(trajectory)
    if packed is None:
        return trajectory.evaluate(t)
    ts = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
    out = np.empty((ts.size, REF_WIDTH))
    _fill(ts, *packed, out)
    return out


__all__ = ["compile_trajectory", "session_reference"]
