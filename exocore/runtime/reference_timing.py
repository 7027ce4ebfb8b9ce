"""The session's reference in time: the reference time τ, its rate and the pause ramp.

The reference is the trajectory at τ, which runs at rate r ∈ [0, 1]: r eases to 0 over
``pause_ramp`` on pause and back on resume (a smoothstep), so a pause decelerates the
reference smoothly — q_d = f(τ), q̇_d = f′(τ) r, q̈_d = f″(τ) r² + f′(τ) ṙ. At full rate the
trajectory is evaluated in blocks of ``BLOCK`` periods (amortised). The phase of the session
(lead-in → running → lead-out → finished/stopped) follows from τ (:meth:`ReferenceTiming.phase`).

:class:`ReferenceTiming` holds this state as plain numbers and arrays (ready to be compiled);
the loop (:class:`~exocore.runtime.loop.ControlLoop`) advances it once per active period.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from exocore.lifecycle import SessionState
from exocore.routines.base import quintic

#: Reference samples evaluated at once (≈40 µs: amortised, yet short enough not to make one
#: period late).
BLOCK = 100


class StopRamp:
    """A quintic from one reference state to rest (the lead-out of a stop)."""

    def __init__(self, start: np.ndarray, end: np.ndarray, duration: float) -> None:
        self.start, self.end, self.duration = start, end, duration

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return quintic(t, self.duration, self.start, self.end)


def smoothstep(x: float) -> tuple[float, float]:
    """(s, ds/dx) of 3x² − 2x³ on [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


#: The slots of :attr:`ReferenceTiming.s` (the compiled steady period reads and writes them):
#: τ [s], the rate now, the ramp's rate_from, rate_to and start rate_t0 [s], the block's
#: start block_t0 [s], stopping (1.0: a stop's ramp), and the trajectory's routine window
#: (t0, t1) [s] and duration [s] (NaN window for a stop's ramp, which has none).
T_TAU, T_RATE, T_RATE_FROM, T_RATE_TO, T_RATE_T0, T_BLOCK_T0, T_STOPPING, T_WINDOW_T0, \
    T_WINDOW_T1, T_DURATION = range(10)
N_TIMING = 10


def _slot(i: int, doc: str) -> Any:
    """An attribute stored in slot ``i`` of the timing array, read back as a Python float."""
    def get(self: Any) -> float:
        return float(self.s[i])

    def put(self: Any, value: float) -> None:
        self.s[i] = value

    return property(get, put, doc=doc)


class ReferenceTiming:
    """τ, its rate and the pause ramp, the trajectory they run along, and the reference
    ``ref`` = (q_d, q̇_d, q̈_d) of the current period (6 values).

    The numbers live in one float64 array :attr:`s` (slots ``T_*``), so the compiled steady
    period (:mod:`exocore.runtime.period_kernel`) advances the very same state this class
    does; the attributes below read and write it."""

    __slots__ = ("_trajectory", "block", "pause_ramp", "period", "ref", "s")

    tau = _slot(T_TAU, "[s] the reference time")
    rate = _slot(T_RATE, "the rate now")
    rate_from = _slot(T_RATE_FROM, "the ramp's starting rate")
    rate_to = _slot(T_RATE_TO, "the ramp's target rate")
    rate_t0 = _slot(T_RATE_T0, "[s] the ramp's start")
    block_t0 = _slot(T_BLOCK_T0, "[s] the session time of the block's first row")

    def __init__(self, trajectory: Any, period: float, pause_ramp: float,
                 ref: np.ndarray | None = None) -> None:
        self.period, self.pause_ramp = period, pause_ramp  # [s]
        self.s = np.zeros(N_TIMING)
        self.trajectory = trajectory
        # The rate now, and the ramp it follows: from rate_from to rate_to since rate_t0 [s]
        # (all 0.0 until a start); τ = 0; not stopping (a stop command's lead-out ends in
        # STOPPED).
        self.ref = np.zeros(6) if ref is None else ref
        self.block = np.zeros((0, 6))  # the trajectory at block_t0 + i·period

    @property
    def trajectory(self) -> Any:
        return self._trajectory

    @trajectory.setter
    def trajectory(self, trajectory: Any) -> None:
        self._trajectory = trajectory
        window = getattr(trajectory, "routine_window", (np.nan, np.nan))
        self.s[T_WINDOW_T0], self.s[T_WINDOW_T1] = window
        self.s[T_DURATION] = trajectory.duration

    @property
    def stopping(self) -> bool:
        """A stop command's lead-out (ends in STOPPED)."""
        return bool(self.s[T_STOPPING])

    @stopping.setter
    def stopping(self, value: bool) -> None:
        self.s[T_STOPPING] = 1.0 if value else 0.0

    def restart(self, trajectory: Any, stopping: bool) -> None:
        """Run ``trajectory`` from τ = 0 at full rate (a start, or a stop's ramp to rest)."""
        self.trajectory = trajectory
        self.tau = 0.0
        self.rate = self.rate_from = self.rate_to = 1.0
        self.block = np.zeros((0, 6))
        self.stopping = stopping

    def ramp_rate(self, target: float, t: float) -> None:
        """Ease the rate to ``target`` from session time ``t`` on (pause: 0, resume: 1)."""
        self.rate_from, self.rate_to, self.rate_t0 = self.rate, target, t

    def advance(self, t: float) -> None:
        """The reference at session time ``t`` into ``ref``; then τ moves on one period at
        the current rate."""
        if self.rate_from != self.rate_to:
            s, ds = smoothstep((t - self.rate_t0) / self.pause_ramp)
            self.rate = self.rate_from + (self.rate_to - self.rate_from) * s
            rate_dot = (self.rate_to - self.rate_from) * ds / self.pause_ramp
            if s >= 1.0:
                self.rate_from = self.rate_to
        else:
            rate_dot = 0.0
        tau = self.tau
        if self.rate == 1.0 and rate_dot == 0.0:
            i = round((tau - self.block_t0) / self.period)
            if not (0 <= i < self.block.shape[0]
                    and abs(self.block_t0 + i * self.period - tau) < 1e-9):
                self.refill(tau)
                i = 0
            self.ref[:] = self.block[i]
        else:
            f = self.trajectory.evaluate(np.array([tau]))[0]
            r = self.rate
            self.ref[0:2] = f[0:2]
            self.ref[2:4] = f[2:4] * r
            self.ref[4:6] = f[4:6] * r * r + f[2:4] * rate_dot
        self.tau = tau + self.rate * self.period

    def refill(self, tau: float) -> None:
        """The next ``BLOCK`` periods of the trajectory from ``tau`` on."""
        self.block_t0 = tau
        self.block = np.ascontiguousarray(
            self.trajectory.evaluate(tau + np.arange(BLOCK) * self.period), dtype=np.float64)

    def phase(self, state: SessionState) -> SessionState:
        """The session's state after this period, from τ: lead-in → running → lead-out →
        finished, or a stop's ramp → stopped (the caller turns torque off on the last two)."""
        traj = self.trajectory
        tau = self.tau
        if self.stopping or state is SessionState.PAUSED:
            if self.stopping and tau >= traj.duration:
                return SessionState.STOPPED
            return state
        t0, t1 = traj.routine_window
        if state is SessionState.LEAD_IN and tau >= t0:
            state = SessionState.RUNNING
        if state is SessionState.RUNNING and tau > t1 + 1e-9:
            state = SessionState.LEAD_OUT
        if state is SessionState.LEAD_OUT and tau >= traj.duration:
            return SessionState.FINISHED
        return state


__all__ = ["BLOCK", "N_TIMING", "T_BLOCK_T0", "T_DURATION", "T_RATE", "T_RATE_FROM",
           "T_RATE_T0", "T_RATE_TO", "T_STOPPING", "T_TAU", "T_WINDOW_T0", "T_WINDOW_T1",
           "ReferenceTiming", "StopRamp", "smoothstep"]
