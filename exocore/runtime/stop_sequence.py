"""The category-1 stop's sequence: brake and hold, then release slowly, then torque off.

The state of one leg's stop (:class:`StopSequence`: its phase, where and when it began, the
brake and stillness judgements, the release's start) and the rules that move it on, apart
from the loop that runs them: what the session's state becomes, the bridge, the status block
and the messages stay the loop's (:class:`~exocore.runtime.loop.ControlLoop`), so this state
is plain numbers and arrays (ready to be compiled) and the rules are pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exocore.config import check_fields, param
from exocore.models.two_link import gravity_entries
from exocore.validation import check_range

#: [s] the window over which a category-1 stop's braking is judged (mean speed from positions).
BRAKE_WINDOW = 0.1

#: ``stop_phase`` values recorded per sample.
STOP_NONE, STOP_HOLD, STOP_RELEASE, STOP_OFF, STOP_CUT = 0, 1, 2, 3, 4

#: What :meth:`StopSequence.progress` decided this period (beyond the phase itself).
HOLDING, RELEASING, BRAKE_FAILED, RELEASED = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class StopConfig:
    """The category-1 stop: brake and hold, then release slowly, then torque off."""

    hold_stiffness: tuple[float, float] = param((20.0, 5.0), 0.0, 1000.0, "N·m/rad",
                                                "hold stiffness toward the pose at the stop")
    hold_damping: tuple[float, float] = param((4.0, 0.5), 0.0, 100.0, "N·m·s/rad",
                                              "hold damping")
    still_band: float = param(0.01, 1e-4, 0.5, "rad",
                              "every joint within this of where it was…")
    still_time: float = param(0.2, 0.0, 10.0, "s",
                              "…this long ago counts as still: the release starts")
    brake_time: float = param(1.5, 0.05, 30.0, "s", "still faster than brake_speed by then: "
                                                   "category 0 (torque cut)")
    brake_speed: float = param(0.5, 0.01, 20.0, "rad/s", "speed that counts as still braking")
    hold_timeout: float = param(5.0, 0.05, 120.0, "s", "braked but never still: release after "
                                                      "this anyway (≥ brake_time)")
    release_time: float = param(1.5, 0.0, 30.0, "s", "hold torque ramps to zero (damping "
                                                    "stays) over this")

    def __post_init__(self) -> None:
        check_fields(self)
        check_range("hold_timeout", self.hold_timeout, self.brake_time, 120.0, "s")


def appended(message: str, text: str) -> str:
    """``text`` after ``message`` (the fault that stopped the leg stays first)."""
    return (message + "; " if message else "") + text


class StopSequence:
    """One leg's stop: its phase (``STOP_*``) and the timers and poses that judge it."""

    __slots__ = ("brake_mean_speed", "brake_pose", "brake_t", "cfg", "hold_pose", "phase",
                 "release_t0", "still_pose", "still_since", "t0")

    def __init__(self, cfg: StopConfig) -> None:
        self.cfg = cfg
        self.phase = STOP_NONE
        self.t0 = 0.0  # [s] session time the stop began
        self.still_since = math.nan  # [s] since when every joint stayed within still_band
        self.still_pose = np.zeros(2)  # [rad] where they were then
        self.release_t0 = 0.0  # [s] session time the release began
        self.hold_pose = np.zeros(2)  # [rad] the pose held
        # [s], [rad], [rad/s]: the current brake window's start and pose, the last mean speed.
        self.brake_t, self.brake_pose, self.brake_mean_speed = 0.0, np.zeros(2), 0.0

    def enter(self, t: float, q: np.ndarray, driving: bool, category_0: bool) -> None:
        """A new stop at session time ``t`` from pose ``q``: hold it, or (not driving, or a
        category-0 cause) torque off at once (``STOP_OFF`` / ``STOP_CUT``)."""
        self.t0 = t
        self.still_since = math.nan
        self.hold_pose = q.copy()
        self.brake_t, self.brake_pose, self.brake_mean_speed = self.t0, q.copy(), 0.0
        if not driving:
            self.phase = STOP_OFF
        elif category_0:
            self.phase = STOP_CUT
        else:
            self.phase = STOP_HOLD

    def driving(self) -> str:
        """The phase of a stop that still drives the leg ("" once torque is off)."""
        if self.phase == STOP_HOLD:
            return "braking and holding the leg"
        if self.phase == STOP_RELEASE:
            return "releasing the leg (hold torque ramping down)"
        return ""

    def hold_law(self, t: float, q: np.ndarray, qd: np.ndarray, nominal: np.ndarray,
                 tau_cmd: np.ndarray) -> None:
        """τ = s(t)·(g0(q) + K (q_hold − q)) − D q̇ into ``tau_cmd`` — brake, hold, then
        release (s: 1 → 0 over ``release_time``)."""
        sc = self.cfg
        scale = 1.0
        if self.phase == STOP_RELEASE:
            frac = (t - self.release_t0) / sc.release_time if sc.release_time > 0 else 1.0
            scale = max(0.0, 1.0 - frac)
        g1, g2 = gravity_entries(q[0], q[1], nominal)
        for j, g in enumerate((g1, g2)):
            tau_cmd[j] = (scale * (g + sc.hold_stiffness[j] * (self.hold_pose[j] - q[j]))
                          - sc.hold_damping[j] * qd[j])

    def progress(self, t: float, q: np.ndarray) -> int:
        """Move the stop on at session time ``t`` from the reading ``q``: ``BRAKE_FAILED``
        (now ``STOP_CUT``: torque must go off) or ``RELEASED`` (now ``STOP_OFF``: likewise),
        else ``RELEASING`` / ``HOLDING``."""
        sc = self.cfg
        if self.phase == STOP_HOLD:
            held = t - self.t0
            # Braking is judged on the mean speed over BRAKE_WINDOW from the positions, not
            # on the estimated speed: a held foot's estimate flickers past 1 rad/s while the
            # foot moves ±0.6° (an ACL e-stop at 10 s was cut for it, the leg extended).
            if t - self.brake_t >= BRAKE_WINDOW:
                self.brake_mean_speed = float(np.max(np.abs(q - self.brake_pose))) / (
                    t - self.brake_t)
                self.brake_t, self.brake_pose = t, q.copy()
            speed = self.brake_mean_speed
            # Still = every joint within still_band of where it was still_time ago. Judged
            # on position: at rest an encoder's last count flickers, and the estimated
            # speed with it (±0.2 rad/s on a foot), so a speed threshold never settles.
            if math.isnan(self.still_since) or \
                    float(np.max(np.abs(q - self.still_pose))) > sc.still_band:
                self.still_since, self.still_pose = t, q.copy()
            elif t - self.still_since >= sc.still_time:
                self.phase = STOP_RELEASE
                self.release_t0 = t
                return RELEASING
            if held > sc.brake_time and speed > sc.brake_speed:
                # Still moving fast after the brake time: the hold is losing (a spasm
                # stronger than the actuator, a wrong model): category 0.
                self.phase = STOP_CUT
                return BRAKE_FAILED
            if held > sc.hold_timeout:
                # Braked but never quite still (sensor noise, a tremor): release slowly.
                self.phase = STOP_RELEASE
                self.release_t0 = t
                return RELEASING
        elif self.phase == STOP_RELEASE and t - self.release_t0 >= sc.release_time:
            self.phase = STOP_OFF
            return RELEASED
        return HOLDING if self.phase == STOP_HOLD else RELEASING


__all__ = ["BRAKE_FAILED", "BRAKE_WINDOW", "HOLDING", "RELEASED", "RELEASING", "STOP_CUT",
           "STOP_HOLD", "STOP_NONE", "STOP_OFF", "STOP_RELEASE", "StopConfig", "StopSequence",
           "appended"]
