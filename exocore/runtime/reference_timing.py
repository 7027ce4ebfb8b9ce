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


class ReferenceTiming:
    """τ, its rate and the pause ramp, the trajectory they run along, and the reference
    ``ref`` = (q_d, q̇_d, q̈_d) of the current period (6 values)."""

    __slots__ = ("block", "block_t0", "pause_ramp", "period", "rate", "rate_from", "rate_t0",
                 "rate_to", "ref", "stopping", "tau", "trajectory")

    def __init__(self, trajectory: Any, period: float, pause_ramp: float) -> None:
        self.period, self.pause_ramp = period, pause_ramp  # [s]
        self.trajectory: Any = trajectory
        self.tau = 0.0  # [s] the reference time
        # The rate now, and the ramp it follows: from rate_from to rate_to since rate_t0 [s].
        self.rate, self.rate_from, self.rate_to, self.rate_t0 = 0.0, 0.0, 0.0, 0.0
        self.stopping = False  # lead-out after a stop command (ends in STOPPED)
        self.ref = np.zeros(6)
        self.block = np.zeros((0, 6))  # the trajectory at block_t0 + i·period
        self.block_t0 = 0.0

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
                self.block_t0 = tau
                self.block = self.trajectory.evaluate(tau + np.arange(BLOCK) * self.period)
                i = 0
            self.ref[:] = self.block[i]
        else:
            f = self.trajectory.evaluate(np.array([tau]))[0]
            r = self.rate
            self.ref[0:2] = f[0:2]
            self.ref[2:4] = f[2:4] * r
            self.ref[4:6] = f[4:6] * r * r + f[2:4] * rate_dot
        self.tau = tau + self.rate * self.period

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


__all__ = ["BLOCK", "ReferenceTiming", "StopRamp", "smoothstep"]
