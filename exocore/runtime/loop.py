"""The session control loop: one leg, one bridge, one period at a time.

Each period (:meth:`ControlLoop.step`):

1. take every pending command (non-blocking) and apply it (:func:`states.apply_command`);
2. read the bridge (the transport is part of the loop and of its budget);
3. estimate q̇, q̈ from the angles with the extended-state observer of the simulator
   (:func:`exocore.simulator.observer_update`) — the same code as in simulation;
4. reference: the session trajectory at the reference time τ, which runs at rate r ∈ [0, 1]
   (r eases to 0 over ``pause_ramp`` on pause and back on resume, so a pause decelerates the
   reference smoothly: q_d = f(τ), q̇_d = f′(τ) r, q̈_d = f″(τ) r² + f′(τ) ṙ);
5. command: the controller kernel while the session is active; the hold law during a
   category-1 stop; nothing (torque off) otherwise;
6. the safety supervisor (:func:`exocore.supervisor.supervise`) shapes the command and may
   latch a fault, which starts a stop of the fault's category (:mod:`exocore.runtime.states`);
7. write the bridge, then the sample (lossless ring, latest-sample slot, flight recorder).

:func:`run_loop` paces it: real time on a monotonic clock with deadlines k·T (sleep until
``spin`` before the deadline, then spin), counting lateness and missed deadlines; or ``fast``
(simulator only), where a manual clock advances one period per step.

The loop never waits on a reader: the ring and the latest slot are shared memory, commands
come over a pipe polled with a zero timeout.
"""

from __future__ import annotations

import gc
import logging
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol

import numpy as np

from exocore.bridges.base import Bridge, exception_text
from exocore.clock import Clock, ManualClock
from exocore.config import check_fields, param
from exocore.controllers.base import N_AUX, CompiledController
from exocore.lifecycle import (
    ACTIVE,
    CATEGORY_0,
    FAULT_MESSAGES,
    LATCHED,
    TERMINAL,
    Command,
    Fault,
    SessionState,
)
from exocore.models.two_link import acceleration, gravity_entries
from exocore.routines.base import SessionTrajectory, quintic, transition_duration
from exocore.runtime.channels import (
    ALIVE,
    ESTOP_HELD,
    ESTOP_OFF,
    ESTOP_SEEN,
    EXITED,
    FAULT,
    FAULT_JOINT,
    HOST_RELEASED,
    PERIOD,
    RATE_MHZ,
    READY,
    STATE,
    TORQUE_ON,
    FlightRecorder,
    LatestSample,
    MessageSlot,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.samples import N_INTERNALS, SAMPLE_DTYPE
from exocore.runtime.states import apply_command
from exocore.simulator import observer_gains, observer_update
from exocore.supervisor import (
    SafetyLimits,
    SupervisorInput,
    SupervisorState,
    acknowledge,
    shape_torque,
    supervise,
)
from exocore.validation import ConfigError, check_range

logger = logging.getLogger(__name__)

Pace = Literal["realtime", "fast"]
PACES = ("realtime", "fast")

#: Reference samples evaluated at once (≈40 µs: amortised, yet short enough not to make one
#: period late).
_BLOCK = 100

#: [rad/s] a start is refused while a joint moves faster than this (a falling or swinging
#: leg; the encoder's flicker at rest stays well below it).
START_MAX_SPEED = 0.5

#: [rad] how far outside its ROM a joint may rest and still start (see _start_refusal).
START_TOLERANCE = math.radians(5.0)

#: The most of each period a real-time loop keeps its CPU busy (its step plus the spin before
#: the next deadline); see :func:`spin_time`.
MAX_BUSY_FRACTION = 0.8


def spin_time(spin: float, period: float, busy: float) -> float:
    """[s] how long to busy-wait before the next deadline, given ``busy`` [s] already spent
    in this period's step: the configured ``spin``, cut so that step plus spin stay within
    ``MAX_BUSY_FRACTION`` of the period (never below zero).

    Why: a loop at SCHED_FIFO that keeps its CPU busy for more than the kernel's real-time
    share (``sched_rt_runtime_us`` / ``sched_rt_period_us``, 95 % by default) is throttled —
    taken off its CPU for the rest of each second. A bilateral step of 600–800 µs plus a
    300 µs spin crosses it: the loop loses 49 periods at every second's end until it
    faults ``overrun``. The spin only buys a punctual wake-up; when
    the step is long, the loop sleeps to its deadline and wakes a little late (tens of µs,
    shown as lateness) instead.
    """
    return min(spin, max(0.0, MAX_BUSY_FRACTION * period - busy))


#: Gaps of skipped periods listed in a :class:`LoopOutcome` (all are counted).
MAX_SKIPS_LISTED = 100
#: [s] the window over which a category-1 stop's braking is judged (mean speed from positions).
BRAKE_WINDOW = 0.1

#: ``stop_phase`` values recorded per sample.
STOP_NONE, STOP_HOLD, STOP_RELEASE, STOP_OFF, STOP_CUT = 0, 1, 2, 3, 4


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


@dataclass(frozen=True, slots=True)
class LoopConfig:
    # The pace is the runtime configuration's (RuntimeConfig.pace, stored once there).
    pace: Pace = param("realtime", doc="realtime (the wall clock) or fast (simulator only)",
                       derived=True)
    spin: float = param(3e-4, 0.0, 0.01, "s", "busy-wait up to this long before each "
                                              "deadline, after sleeping (less when the step "
                                              "is long: step and spin stay within 80 % of "
                                              "the period)")
    pause_ramp: float = param(0.5, 0.01, 10.0, "s", "the reference eases to a stop (and back) "
                                                   "over this")
    flight_seconds: float = param(5.0, 0.0, 60.0, "s", "of samples frozen with a fault")
    stop: StopConfig = param(factory=StopConfig, doc="the category-1 stop")
    observer_bandwidth: float = param(50.0, 1.0, 2000.0, "rad/s", "velocity observer poles")
    max_lead_speed: float = param(math.radians(30.0), 0.01, 10.0, "rad/s",
                                  "peak speed of the lead-in and stop ramps")
    exit_when_done: bool = param(True, doc="leave the loop once finished/stopped and torque "
                                           "is off")
    # Also leave once faulted/e-stopped and torque is off (a scripted run that nobody will
    # acknowledge); otherwise the loop waits, reading the sensors, for an acknowledgement.
    exit_when_latched: bool = param(False, doc="also leave once faulted/e-stopped and torque "
                                               "is off (nobody will acknowledge)")

    def __post_init__(self) -> None:
        check_fields(self)


class CommandSource(Protocol):
    def poll(self) -> list[tuple[Command, float]]:
        """Pending (command, time sent on the shared monotonic clock); raises EOFError when
        the sender is gone."""
        ...


class StopSource(Protocol):
    def poll(self) -> tuple[Fault, str] | None:
        """A request to stop the session and leave the loop (a termination signal, the
        watchdog gone), or None; polled every period."""
        ...


class QueueCommands:
    """In-process command source (tests, and a loop run in its caller's process)."""

    def __init__(self) -> None:
        self._q: deque[tuple[Command, float]] = deque()
        self.closed = False

    def send(self, command: Command | str, t: float = math.nan) -> None:
        self._q.append((Command(command), t))

    def poll(self) -> list[tuple[Command, float]]:
        if self.closed and not self._q:
            raise EOFError("command sender closed")
        out = list(self._q)
        self._q.clear()
        return out


class _Ramp:
    """A quintic from one reference state to rest (the lead-out of a stop)."""

    def __init__(self, start: np.ndarray, end: np.ndarray, duration: float) -> None:
        self.start, self.end, self.duration = start, end, duration

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return quintic(t, self.duration, self.start, self.end)


def _smoothstep(x: float) -> tuple[float, float]:
    """(s, ds/dx) of 3x² − 2x³ on [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


@dataclass(frozen=True, slots=True)
class LoopParts:
    """What one leg's loop runs (built by :mod:`exocore.runtime.session_runtime`)."""

    controller: CompiledController
    trajectory: SessionTrajectory  # its rest_pose is where a stop ramps to
    limits: SafetyLimits


class ControlLoop:
    """The per-period logic; :func:`run_loop` calls :meth:`step` on a schedule."""

    def __init__(self, parts: LoopParts, bridge: Bridge, clock: Clock, config: LoopConfig,
                 ring: SampleRing, latest: LatestSample, status: StatusBlock,
                 flight: FlightRecorder, commands: CommandSource,
                 stops: StopSource | None = None, leg: int = 0,
                 note: MessageSlot | None = None) -> None:
        caps = bridge.capabilities
        if config.pace == "fast" and not caps.simulated:
            raise ConfigError("pace", "the 'fast' pace runs only on the simulator; hardware "
                                      "runs in real time")
        # Never drive harder than the bridge says its actuators take, whatever
        # limits the caller built from the device's specification.
        parts = replace(parts, limits=parts.limits.within_actuators(caps.torque_limits))
        self.parts, self.bridge, self.clock, self.cfg = parts, bridge, clock, config
        self.ring, self.latest, self.status, self.flight = ring, latest, status, flight
        self.commands = commands
        self.stops = stops
        # Set by a stop request from outside: leave the loop once torque is off, whether or
        # not anyone could acknowledge.
        self.must_exit = False
        self.stop_phases_seen = 0  # bit i: stop_phase i occurred in some period
        self.period = caps.period  # [s]
        self.state = SessionState.IDLE
        self.resume_to = SessionState.RUNNING
        self.sup = SupervisorState()
        self.k = 0  # period index
        self.torque_on = False
        self.refusals: list[tuple[Command, str]] = []
        self.fault_message = ""
        self.done = False
        # The reference: trajectory + reference time τ and its rate.
        self.trajectory: Any = parts.trajectory
        self.tau_ref = 0.0  # [s]
        self.rate, self.rate_from, self.rate_to, self.rate_t0 = 0.0, 0.0, 0.0, 0.0
        self.stopping = False  # lead-out after a stop command (ends in STOPPED)
        self.ref = np.zeros(6)
        self._block = np.zeros((0, 6))
        self._block_t0 = 0.0
        # Controller.
        self.c_gains = parts.controller.gains_array()
        self.c_nominal = parts.controller.nominal_array()
        self.c_state = parts.controller.initial_state()
        self.n_int = min(len(parts.controller.internals), N_INTERNALS)
        self.internals = np.zeros(len(parts.controller.internals))
        self.aux = np.zeros(N_AUX)
        self.tau_cmd = np.zeros(2)
        self.tau_sent = np.zeros(2)
        # Observer.
        self.obs = np.zeros(6)
        self.obs_gain = observer_gains(config.observer_bandwidth, self.period)
        self.obs_first = True
        self.q = np.zeros(2)
        self.qd = np.zeros(2)
        self.qdd = np.zeros(2)
        self.y = np.zeros(2)
        # Stop.
        self.stop_phase = STOP_NONE
        self.stop_t0 = 0.0
        self.still_since = math.nan
        self.still_pose = np.zeros(2)
        self.release_t0 = 0.0
        self.hold_pose = np.zeros(2)
        self.brake_t, self.brake_pose, self.brake_mean_speed = 0.0, np.zeros(2), 0.0
        self.last_heartbeat = clock.now()
        self._freeze_cause = 0  # a fault to freeze the flight recorder with after this period
        # Flight recorder history.
        n_hist = max(1, round(config.flight_seconds / self.period))
        self.history = np.zeros(n_hist, dtype=SAMPLE_DTYPE)
        self.hist_head = 0
        self.hist_count = 0
        self._cols = {name: self.history[name] for name in SAMPLE_DTYPE.names or ()}
        self.leg = leg  # recorded in every sample (LEG_CODES); set once, never rewritten
        self.history["leg"] = leg
        self._t, self._bridge_ok = 0.0, True
        self._tau: tuple[float, ...] = (0.0, 0.0)
        self._tau_before: tuple[float, ...] = (0.0, 0.0)
        self.tau_meas = np.full(2, math.nan)
        self._bridge_error = ""
        self.host_lost = False
        # The host ended a session that never moved (see _host_gone): it leaves ``stopped``.
        self.released = False
        # Where the host's end was seen and torque last went off: period index and clock
        # reading (-1 / NaN: never), reported with the outcome, so a crash's cost can be
        # measured from the loop's side (``exoconsole bench crash``).
        self.host_lost_at, self.host_lost_clock = -1, math.nan
        self.torque_off_at, self.torque_off_clock = -1, math.nan
        # The fault message as last published to the parent (``note``).
        self.note = note
        self._noted = self.fault_message
        self.calibrated = not caps.needs_homing or bridge.is_homed()
        self.torque_on_at = math.nan  # [s] session time torque was last switched on

    # ----------------------------------------------------------------- commands
    def _handle(self, command: Command, sent: float) -> None:
        self.last_heartbeat = self.clock.now()
        if command is Command.HEARTBEAT:
            return
        cleared = True
        stopping = ""
        if command is Command.ACKNOWLEDGE:
            cleared = self._cause_cleared()
            stopping = self._stop_in_progress()
        tr = apply_command(self.state, command, resume_to=self.resume_to,
                           cause_cleared=cleared, stopping=stopping)
        if not tr.accepted:
            self.refusals.append((command, tr.reason))
            logger.info("refused %s while %s: %s", command.value, self.state.value, tr.reason)
            return
        if command is Command.START and tr.state is SessionState.LEAD_IN:
            reason = self._start_refusal()
            if reason:
                self.refusals.append((command, reason))
                logger.info("refused start: %s", reason)
                return
            self._begin()
        elif command is Command.PAUSE:
            self.resume_to = self.state
            self._ramp_rate(0.0)
        elif command is Command.RESUME:
            self._ramp_rate(1.0)
        elif command is Command.STOP and self.state is not SessionState.LEAD_OUT:
            self._begin_stop_ramp()
        elif command is Command.ESTOP and tr.state is SessionState.ESTOPPED \
                and self.state is not SessionState.ESTOPPED:
            self.status[ESTOP_SEEN] = self.k
            self._note_estop(Fault.ESTOP_COMMAND)
            self._enter_stop(SessionState.ESTOPPED, Fault.ESTOP_COMMAND)
            return
        elif command is Command.ACKNOWLEDGE:
            self.sup = acknowledge(self.sup)
            self.stop_phase = STOP_NONE
            self.fault_message = ""
        self.state = tr.state

    def _host_gone(self) -> None:
        """The command pipe's end-of-file. A host that let go on purpose (it set
        ``HOST_RELEASED`` first: the console's Stop of a session that was never started)
        ends a loop that has not moved as ``stopped``: nothing needs making safe, and it is
        not a fault. Any other end — the host died, or it let go of a leg in motion or
        mid-stop — is ``host_lost``, a category-1 stop."""
        self.commands = QueueCommands()  # nothing more will come
        if self.status[HOST_RELEASED] and self.state is SessionState.IDLE \
                and not self.torque_on:
            self.state = SessionState.STOPPED
            self.released = True
            return
        self.host_lost = True
        self.host_lost_at, self.host_lost_clock = self.k, self.clock.now()
        self._fault(Fault.HOST_LOST, FAULT_MESSAGES[Fault.HOST_LOST])

    def _note_estop(self, cause: Fault) -> None:
        """The session's message for an e-stop. An e-stop during a fault's stop keeps the
        fault's message first: the fault is what stopped the leg, and what the therapist
        must read (the e-stop is added after it)."""
        text = FAULT_MESSAGES[cause]
        # Decision: the status block's e-stop stamps describe the latest e-stop, so a second
        # e-stop (after an acknowledgement) is timed from its own command, never from the
        # first one's hold or torque-off (SEEN was rewritten, HELD and OFF were not).
        self.status[ESTOP_HELD] = -1
        self.status[ESTOP_OFF] = -1
        if self.state in LATCHED and self.fault_message:
            self.fault_message = f"{self.fault_message}; then {text}"
        else:
            self.fault_message = text

    def _stop_in_progress(self) -> str:
        """The phase of a stop that still drives the leg ("" once torque is off)."""
        if self.stop_phase == STOP_HOLD:
            return "braking and holding the leg"
        if self.stop_phase == STOP_RELEASE:
            return "releasing the leg (hold torque ramping down)"
        return ""

    def _cause_cleared(self) -> bool:
        try:
            reading = self.bridge.read()
        except Exception:  # any failure to read: the cause may persist
            return False
        return not reading.estop_pressed

    def _start_refusal(self) -> str:
        caps = self.bridge.capabilities
        if caps.needs_homing and not self.bridge.is_homed():
            return "the device is not homed: zero its joints before starting"
        q = self.q
        lim = self.parts.limits
        speed = float(np.max(np.abs(self.qd)))
        if speed > START_MAX_SPEED:
            return (f"the leg is moving ({speed:.2f} rad/s): wait until it is still, then "
                    "start")
        # An unpowered leg may rest against a hard stop just past the ROM end: the lead-in
        # brings it inward (the supervisor allows only inward torque there). Further out,
        # the reading or the set-up is wrong.
        tol = START_TOLERANCE
        for j in range(2):
            if not (lim.rom_low[j] - tol <= q[j] <= lim.rom_high[j] + tol) \
                    or not math.isfinite(q[j]):
                return (f"{caps.joints[j]} reads {math.degrees(q[j]):.1f}° (model "
                        f"coordinates), more than {math.degrees(tol):.0f}° outside its range "
                        f"of motion; check the set-up and move the leg into range first")
        return ""

    def _begin(self) -> None:
        """Start (or restart after an acknowledgement): a fresh lead-in from the leg's pose."""
        base = self.parts.trajectory
        start = (float(self.q[0]), float(self.q[1]))
        first = base.routine.evaluate(np.array([0.0]))[0]
        s6 = np.zeros(6)
        s6[0:2] = start
        lead_in = base.lead_in if base.lead_in > 0 else 0.0
        lead_in = max(lead_in, transition_duration(s6, first, self.cfg.max_lead_speed, 0.0))
        self.trajectory = SessionTrajectory(base.routine, start, base.rest_pose, lead_in,
                                            base.lead_out)
        self.tau_ref = 0.0
        self.rate = self.rate_from = self.rate_to = 1.0
        self._block = np.zeros((0, 6))
        self.stopping = False
        self.c_state = self.parts.controller.initial_state()
        self.stop_phase = STOP_NONE
        try:
            self.bridge.enable()
            self.torque_on = True
            self.torque_on_at = self.k * self.period
        except Exception as exc:  # whatever a transport raises is the bridge's fault
            self._fault(Fault.BRIDGE, exception_text(exc))

    def _ramp_rate(self, target: float) -> None:
        self.rate_from, self.rate_to, self.rate_t0 = self.rate, target, self.k * self.period

    def _begin_stop_ramp(self) -> None:
        """Stop: a quintic from the current reference to rest, then STOPPED."""
        end = np.zeros(6)
        end[0:2] = self.parts.trajectory.rest_pose
        start = self.ref.copy()
        dur = transition_duration(start, end, self.cfg.max_lead_speed, 1.0)
        self.trajectory = _Ramp(start, end, dur)
        self.tau_ref = 0.0
        self.rate = self.rate_from = self.rate_to = 1.0
        self._block = np.zeros((0, 6))
        self.stopping = True

    # ------------------------------------------------------------------ faults
    def _fault(self, fault: Fault, message: str = "") -> None:
        if self.state in LATCHED:
            return
        self.fault_message = message
        logger.warning("session fault %s: %s", fault.slug, message)
        self._enter_stop(SessionState.FAULTED, fault)

    def _describe(self, fault: Fault, joint: int) -> str:
        """The fault's message, with the joint and the bridge's own words where known."""
        text = FAULT_MESSAGES[fault]
        if 0 <= joint < len(self.bridge.capabilities.joints):
            text += f" ({self.bridge.capabilities.joints[joint]})"
        if fault is Fault.BRIDGE and self._bridge_error:
            text += f": {self._bridge_error}"
        return text

    def _enter_stop(self, state: SessionState, cause: Fault) -> None:
        if self.state in LATCHED:
            # A second stop while one is under way (an e-stop during a fault's stop): the
            # session shows the new state, the sequence already running goes on unchanged
            # (same hold pose, same timers), the first fault stays latched and the flight
            # recorder keeps what it froze for it.
            self.state = state
            if not self.torque_on and self.status[ESTOP_OFF] < 0 \
                    and state is SessionState.ESTOPPED:
                self.status[ESTOP_OFF] = self.k
            return
        was_driving = self.torque_on
        self.state = state
        if self.sup.fault is Fault.NONE:
            self.sup = replace(self.sup, fault=cause, fault_joint=-1)
        self.stop_t0 = self.k * self.period
        self.still_since = math.nan
        self.hold_pose = self.q.copy()
        self.brake_t, self.brake_pose, self.brake_mean_speed = self.stop_t0, self.q.copy(), 0.0
        self._freeze_cause = int(cause)
        if not was_driving:
            self.stop_phase = STOP_OFF
            self._torque_off()
        elif cause in CATEGORY_0:
            self.stop_phase = STOP_CUT
            self._torque_off()
        else:
            self.stop_phase = STOP_HOLD

    def _torque_off(self) -> None:
        self.bridge.disable()
        self.torque_on = False
        self.torque_off_at, self.torque_off_clock = self.k, self.clock.now()
        self.tau_sent[:] = 0.0
        if self.status[ESTOP_OFF] < 0 and self.state is SessionState.ESTOPPED:
            self.status[ESTOP_OFF] = self.k

    # --------------------------------------------------------------- reference
    def _reference(self, t: float) -> None:
        """Advance τ by one period at the current rate and evaluate the reference."""
        if self.rate_from != self.rate_to:
            s, ds = _smoothstep((t - self.rate_t0) / self.cfg.pause_ramp)
            self.rate = self.rate_from + (self.rate_to - self.rate_from) * s
            rate_dot = (self.rate_to - self.rate_from) * ds / self.cfg.pause_ramp
            if s >= 1.0:
                self.rate_from = self.rate_to
        else:
            rate_dot = 0.0
        tau = self.tau_ref
        if self.rate == 1.0 and rate_dot == 0.0:
            i = round((tau - self._block_t0) / self.period)
            if not (0 <= i < self._block.shape[0]
                    and abs(self._block_t0 + i * self.period - tau) < 1e-9):
                self._block_t0 = tau
                self._block = self.trajectory.evaluate(tau + np.arange(_BLOCK) * self.period)
                i = 0
            self.ref[:] = self._block[i]
        else:
            f = self.trajectory.evaluate(np.array([tau]))[0]
            r = self.rate
            self.ref[0:2] = f[0:2]
            self.ref[2:4] = f[2:4] * r
            self.ref[4:6] = f[4:6] * r * r + f[2:4] * rate_dot
        self.tau_ref = tau + self.rate * self.period

    def _phase_events(self) -> None:
        """Lead-in → running → lead-out → finished/stopped, from the reference time."""
        traj = self.trajectory
        tau = self.tau_ref
        if self.stopping or self.state is SessionState.PAUSED:
            if self.stopping and tau >= traj.duration:
                self._finish(SessionState.STOPPED)
            return
        t0, t1 = traj.routine_window
        if self.state is SessionState.LEAD_IN and tau >= t0:
            self.state = SessionState.RUNNING
        if self.state is SessionState.RUNNING and tau > t1 + 1e-9:
            self.state = SessionState.LEAD_OUT
        if self.state is SessionState.LEAD_OUT and tau >= traj.duration:
            self._finish(SessionState.FINISHED)

    def _finish(self, state: SessionState) -> None:
        self.state = state
        self._torque_off()

    # -------------------------------------------------------------------- step
    def step(self, wall: float, lateness: float, missed: bool) -> None:
        self._decide(wall, lateness, missed)
        self._act(wall, lateness)

    def _decide(self, wall: float, lateness: float, missed: bool) -> None:
        """Commands, read, estimate, command, supervise (a bilateral loop runs this for
        both legs, then couples their stops, then :meth:`_act` for both)."""
        t = self.k * self.period
        try:
            for command, sent in self.commands.poll():
                self._handle(command, sent)
        except EOFError:
            self._host_gone()
        if self.stops is not None:
            request = self.stops.poll()
            if request is not None:
                self.must_exit = True
                self._fault(*request)
        bridge_ok = True
        reading = None
        if self.calibrated:
            try:
                reading = self.bridge.read()
            except Exception as exc:  # whatever a transport raises latches a bridge fault
                bridge_ok = False
                self._bridge_error = exception_text(exc)
        else:
            # An unhomed device has no angles in model coordinates: nothing is read or
            # driven, and a start is refused until it is homed.
            self.q[:] = math.nan
        if reading is not None:
            if reading.estop_pressed and self.state is not SessionState.ESTOPPED \
                    and self.state not in TERMINAL:
                self.status[ESTOP_SEEN] = self.k
                self._note_estop(Fault.ESTOP_INPUT)
                self._enter_stop(SessionState.ESTOPPED, Fault.ESTOP_INPUT)
            self.y[:] = reading.q
            self.tau_meas[:] = reading.tau
            y = self.y
            if math.isfinite(y[0]) and math.isfinite(y[1]):  # (np.all(np.isfinite) costs 5 µs)
                observer_update(2, self.obs_first, self.y, self.obs, self.obs_gain,
                                self.period, self.tau_sent, self.c_nominal, self.q, self.qd,
                                self.qdd)
                self.obs_first = False
                self.q[:] = self.y  # the controller sees the reading; speeds are estimated
            else:
                self.q[:] = self.y
        active = self.state in ACTIVE and self.stop_phase == STOP_NONE
        if active:
            self._reference(t)
        else:
            self.ref[2:6] = 0.0
            if self.state is SessionState.IDLE or not math.isfinite(self.ref[0]):
                self.ref[0:2] = self.q
        # Command.
        if active and bridge_ok:
            self.parts.controller.kernel(t, self.period, self.q, self.qd, self.qdd, self.ref,
                                         self.aux, self.c_gains, self.c_nominal, self.c_state,
                                         self.tau_cmd, self.internals)
        elif self.stop_phase in (STOP_HOLD, STOP_RELEASE) and bridge_ok:
            self._hold_law(t)
        else:
            self.tau_cmd[:] = 0.0
        hb_age = self.clock.now() - self.last_heartbeat
        u = SupervisorInput(
            t=t, dt=self.period, q=(float(self.q[0]), float(self.q[1])),
            qd=(float(self.qd[0]), float(self.qd[1])),
            q_ref=(float(self.ref[0]), float(self.ref[1])),
            qd_ref=(float(self.ref[2]), float(self.ref[3])),
            tau_cmd=(float(self.tau_cmd[0]), float(self.tau_cmd[1])),
            tracking=active, bridge_ok=bridge_ok, missed_deadline=missed,
            lateness=lateness,
            heartbeat_age=hb_age,
            heartbeat_required=active and self.cfg.pace == "realtime",
            recorder_overflow=self.ring.overflowed, calibrated=self.calibrated,
            qdd_model=self._model_acceleration() if self._frozen_judged(t, bridge_ok) else None,
            qdd_bias=(float(self.obs[4]), float(self.obs[5])))
        tau = self._supervise(t, u, bridge_ok)
        self._t, self._tau, self._bridge_ok = t, tau, bridge_ok

    def _act(self, wall: float, lateness: float) -> None:
        """Stop progression, write, phase events, record."""
        t, tau, bridge_ok = self._t, self._tau, self._bridge_ok
        # Stop progression.
        if self.stop_phase in (STOP_HOLD, STOP_RELEASE):
            self._stop_progress(t)
        # Write.
        if self.torque_on and bridge_ok:
            self.tau_sent[0], self.tau_sent[1] = tau
            try:
                self.bridge.write(self.tau_sent)
                if self.state is SessionState.ESTOPPED and self.status[ESTOP_HELD] < 0 \
                        and self.stop_phase in (STOP_HOLD, STOP_RELEASE):
                    self.status[ESTOP_HELD] = self.k
            except Exception as exc:  # whatever a transport raises counts as a bridge error
                self._bridge_error = exception_text(exc)
                self.sup = replace(self.sup, bridge_errors=self.sup.bridge_errors + 1)
        elif not self.torque_on:
            self.tau_sent[:] = 0.0
        if self.state in ACTIVE and self.stop_phase == STOP_NONE:
            self._phase_events()
        if self.note is not None and self.fault_message is not self._noted:
            # Before the period's sample: a parent that sees the fault finds its words.
            self._noted = self.fault_message
            self.note.publish(self._noted)
        self._record(t, wall, lateness, self.clock.now() - wall)
        if self._freeze_cause:
            # Frozen after recording, so the flight recorder holds the sample of the period
            # that tripped the fault.
            self.flight.freeze(self.history, self.hist_head, self.hist_count,
                               self._freeze_cause)
            self._freeze_cause = 0
        self.k += 1
        # Over, or latched with nobody to acknowledge (a fast run, a lost host).
        over = self.state in TERMINAL or (self.state in LATCHED and (
            self.cfg.exit_when_latched or self.host_lost or self.must_exit))
        if over and not self.torque_on and (self.cfg.exit_when_done or self.released):
            self.done = True

    def open(self) -> None:
        """Open the bridge and take a first reading (run_loop, before the first period). A
        bridge that cannot be opened is a latched ``bridge`` fault, like any other failure
        of it: the session says why, and nothing is driven."""
        try:
            self.bridge.open()
        except Exception as exc:  # whatever a transport raises is the bridge's fault
            self.calibrated = False
            self._fault(Fault.BRIDGE, f"cannot open the bridge: {exception_text(exc)}")
            return
        self.calibrated = not self.bridge.capabilities.needs_homing or self.bridge.is_homed()
        if self.calibrated:
            try:
                first = self.bridge.read()
                self.q[:] = first.q
            except Exception as exc:  # whatever a transport raises is the bridge's fault
                self._fault(Fault.BRIDGE, f"no first reading: {exception_text(exc)}")

    def close(self) -> None:
        self.bridge.close()

    def join_stop(self, message: str) -> None:
        """Stop with the other leg of a bilateral session, in this very period (between
        :meth:`_decide` and :meth:`_act`): latch ``other_leg`` — a category-1 stop, since
        this leg's sensors are not in doubt — and let the hold law replace the command
        already decided for this period, shaped through the same limits from the torque sent
        last period (as :meth:`_supervise` does for a fault of this leg's own)."""
        self._fault(Fault.OTHER_LEG, message)
        if self.stop_phase == STOP_HOLD and self._bridge_ok:
            self._hold_law(self._t)
            self._tau = shape_torque(self.parts.limits, tuple(self.q.tolist()),
                                     tuple(self.qd.tolist()), tuple(self.tau_cmd.tolist()),
                                     self._tau_before, self.period)
            self.sup = replace(self.sup, tau_prev=self._tau)

    def _supervise(self, t: float, u: SupervisorInput, bridge_ok: bool) -> tuple[float, ...]:
        """The supervisor's torque for this period, and the stop a new fault starts."""
        prev = self.sup
        self._tau_before = prev.tau_prev  # what join_stop shapes a hold from, this period
        tau, self.sup = supervise(self.parts.limits, prev, u)
        if prev.fault is Fault.NONE and self.sup.fault is not Fault.NONE \
                and self.state not in LATCHED:
            fault = self.sup.fault
            self._fault(fault, self._describe(fault, self.sup.fault_joint))
            if self.stop_phase == STOP_HOLD and bridge_ok:
                # The hold law takes over in this very period, through the same limits
                # (shaped from the torque sent last period, as the controller's was).
                self._hold_law(t)
                tau = shape_torque(self.parts.limits, u.q, u.qd, tuple(self.tau_cmd.tolist()),
                                   prev.tau_prev, self.period)
                self.sup = replace(self.sup, tau_prev=tau)
        elif self.stop_phase in (STOP_HOLD, STOP_RELEASE) and self.sup.detected in CATEGORY_0:
            # A second fault during a category-1 stop that makes the hold untrustworthy (a
            # sensor gone bad, the bridge lost): torque off now. The first fault stays latched.
            self._cut(self.sup.detected)
        return tau

    def _frozen_judged(self, t: float, bridge_ok: bool) -> bool:
        """Whether the supervisor judges a frozen reading this period (it does given the
        model's acceleration). Not before one ``frozen_window`` has passed since torque came
        on: until then the observer's model-error estimate, which the check holds, is the
        one learnt with the leg unpowered, often resting on a hard stop whose reaction no
        model predicts, and a leg still held there by it would read as frozen (a real-time
        session would latch a false category-0 ``sensor_stuck`` within a second of its
        start). The 0.3 s identical-readings check still watches that window, where
        the lead-in's torque is smallest."""
        return self.torque_on and bridge_ok and \
            t - self.torque_on_at >= self.parts.limits.frozen_window

    def _model_acceleration(self) -> tuple[float, ...]:
        """[rad/s²] the nominal model's q̈ under the torque sent last period, at the reading
        and the speed estimate: what the frozen-reading check integrates."""
        a1, a2 = acceleration(self.q[0], self.q[1], self.qd[0], self.qd[1], self.tau_sent[0],
                              self.tau_sent[1], self.c_nominal)
        return (a1, a2)

    def _cut(self, fault: Fault) -> None:
        """Category 0 during a category-1 stop: the hold can no longer be trusted."""
        logger.warning("%s during a controlled stop: torque cut", fault.slug)
        self.stop_phase = STOP_CUT
        self.fault_message = (self.fault_message + "; " if self.fault_message else "") + \
            f"then {FAULT_MESSAGES[fault]}: torque cut"
        self._torque_off()

    def _hold_law(self, t: float) -> None:
        """τ = s(t)·(g0(q) + K (q_hold − q)) − D q̇ — brake, hold, then release (s: 1 → 0)."""
        sc = self.cfg.stop
        scale = 1.0
        if self.stop_phase == STOP_RELEASE:
            frac = (t - self.release_t0) / sc.release_time if sc.release_time > 0 else 1.0
            scale = max(0.0, 1.0 - frac)
        g1, g2 = gravity_entries(self.q[0], self.q[1], self.c_nominal)
        for j, g in enumerate((g1, g2)):
            self.tau_cmd[j] = (scale * (g + sc.hold_stiffness[j] * (self.hold_pose[j] - self.q[j]))
                               - sc.hold_damping[j] * self.qd[j])

    def _stop_progress(self, t: float) -> None:
        sc = self.cfg.stop
        if self.stop_phase == STOP_HOLD:
            held = t - self.stop_t0
            # Braking is judged on the mean speed over BRAKE_WINDOW from the positions, not
            # on the estimated speed: a held foot's estimate flickers past 1 rad/s while the
            # foot moves ±0.6° (an ACL e-stop at 10 s was cut for it, the leg extended).
            if t - self.brake_t >= BRAKE_WINDOW:
                self.brake_mean_speed = float(np.max(np.abs(self.q - self.brake_pose))) / (
                    t - self.brake_t)
                self.brake_t, self.brake_pose = t, self.q.copy()
            speed = self.brake_mean_speed
            # Still = every joint within still_band of where it was still_time ago. Judged
            # on position: at rest an encoder's last count flickers, and the estimated
            # speed with it (±0.2 rad/s on a foot), so a speed threshold never settles.
            if math.isnan(self.still_since) or \
                    float(np.max(np.abs(self.q - self.still_pose))) > sc.still_band:
                self.still_since, self.still_pose = t, self.q.copy()
            elif t - self.still_since >= sc.still_time:
                self.stop_phase = STOP_RELEASE
                self.release_t0 = t
                return
            if held > sc.brake_time and speed > sc.brake_speed:
                # Still moving fast after the brake time: the hold is losing (a spasm
                # stronger than the actuator, a wrong model): category 0.
                logger.warning("controlled stop failed to brake in %.2f s (%.2f rad/s): "
                               "torque cut", sc.brake_time, speed)
                self.stop_phase = STOP_CUT
                self.fault_message = (self.fault_message + "; " if self.fault_message
                                      else "") + "controlled stop failed: torque cut"
                self._torque_off()
            elif held > sc.hold_timeout:
                # Braked but never quite still (sensor noise, a tremor): release slowly.
                self.stop_phase = STOP_RELEASE
                self.release_t0 = t
        elif self.stop_phase == STOP_RELEASE and t - self.release_t0 >= sc.release_time:
            self.stop_phase = STOP_OFF
            self._torque_off()

    def _record(self, t: float, wall: float, lateness: float, compute: float) -> None:
        # Column views of the history (made once): a scalar store into a column costs a
        # tenth of a field store into a structured scalar.
        c = self._cols
        i = self.hist_head
        c["t"][i] = t
        c["wall"][i] = wall
        c["period"][i] = self.k
        c["state"][i] = self.state.code
        c["fault"][i] = int(self.sup.fault)
        c["stop_phase"][i] = self.stop_phase
        self.stop_phases_seen |= 1 << self.stop_phase
        c["torque_on"][i] = 1 if self.torque_on else 0
        c["q"][i] = self.q
        c["qd"][i] = self.qd
        c["q_ref"][i] = self.ref[0:2]
        c["qd_ref"][i] = self.ref[2:4]
        c["tau_cmd"][i] = self.tau_cmd
        c["tau"][i] = self.tau_sent
        c["tau_meas"][i] = self.tau_meas
        c["internals"][i, :self.n_int] = self.internals[:self.n_int]
        c["lateness"][i] = lateness
        c["compute"][i] = compute
        rec = self.history[i]
        self.hist_head = (i + 1) % self.history.shape[0]
        self.hist_count = min(self.hist_count + 1, self.history.shape[0])
        # When the ring is full the next period's supervisor sees its overflow flag and
        # latches the fault; the flight recorder keeps this sample.
        self.ring.push(rec)
        self.latest.publish(rec)
        st = self.status
        st[ALIVE] = st[ALIVE] + 1
        st[STATE] = self.state.code
        st[FAULT] = int(self.sup.fault)
        st[FAULT_JOINT] = self.sup.fault_joint
        st[PERIOD] = self.k
        st[TORQUE_ON] = 1 if self.torque_on else 0


@dataclass(frozen=True, slots=True)
class LoopOutcome:
    state: SessionState
    fault: Fault
    message: str
    periods: int
    missed_deadlines: int
    refusals: tuple[tuple[str, str], ...]
    # Real time only: periods whose deadline passed entirely while an earlier one ran late
    # are skipped, not run in a burst (no sample has their index): how many, and where —
    # (first skipped period index, periods skipped) per gap, the first MAX_SKIPS_LISTED.
    skipped_periods: int = 0
    skips: tuple[tuple[int, int], ...] = ()


def run_loop(loop: ControlLoop | Any, max_periods: int | None = None) -> LoopOutcome:
    """Pace ``loop`` until it is done (or ``max_periods``): deadlines k·T on its clock."""
    clock, period, spin = loop.clock, loop.period, loop.cfg.spin
    fast = loop.cfg.pace == "fast"
    manual = clock if isinstance(clock, ManualClock) else None
    if fast and manual is None:
        raise ConfigError("pace", "the 'fast' pace needs a manual clock")
    gc_was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    missed_total = 0
    skipped_total = 0
    skips: list[tuple[int, int]] = []
    try:
        loop.open()
        loop.status[RATE_MHZ] = round(1000.0 / period)
        loop.status[READY] = 1
        deadline = clock.now()
        due = deadline  # when the next period should have started, before any skipping
        missed = False
        n = 0
        idle_wait = getattr(loop.commands, "wait", None)
        while not loop.done and (max_periods is None or n < max_periods):
            if fast and idle_wait is not None and not loop.torque_on \
                    and (loop.state is SessionState.IDLE or loop.state in LATCHED):
                # Fast pace with nothing to simulate: simulated time stands still until a
                # command comes (otherwise a script's "start" would arrive simulated
                # minutes late).
                idle_wait(0.05)
            now = clock.now()
            # Lateness is measured against the period that was due, so a stall shows as one
            # period that much late (and trips the supervisor) rather than vanishing into
            # the skipped periods.
            loop.step(now, max(0.0, now - due), missed)
            n += 1
            deadline += period
            due = deadline
            end = clock.now()
            missed = end > deadline
            if missed:
                missed_total += 1
                # Periods whose deadline passed entirely are skipped, not run late in a burst.
                behind = int((end - deadline) // period)
                if behind > 0:
                    deadline += behind * period
                    if len(skips) < MAX_SKIPS_LISTED:
                        skips.append((loop.k, behind))
                    skipped_total += behind
                    loop.k += behind
            if manual is not None:
                # Fast pace: no waiting, time jumps to the deadline. Anything that took
                # clock time inside the step (a slow reply) still shows as lateness.
                if manual.now() < deadline:
                    manual.advance(deadline - manual.now())
                continue
            spin_now = spin_time(spin, period, end - now)
            remaining = deadline - clock.now()
            if remaining > spin_now:
                clock.sleep(remaining - spin_now)
            while clock.now() < deadline:
                pass
    finally:
        try:
            loop.close()  # torque off first (every bridge's close disables)
        finally:
            loop.torque_on = False
            loop.status[EXITED] = 1
            if gc_was:
                gc.enable()
            gc.unfreeze()
    return LoopOutcome(loop.state, loop.sup.fault, loop.fault_message, loop.k, missed_total,
                       tuple((c.value, r) for c, r in loop.refusals), skipped_total,
                       tuple(skips))
