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
come over a pipe polled with a zero timeout. A command may be scheduled (it carries the
session time ``at`` since the start it applies at): the loop keeps it until the first period
that reaches that time, so it lands in that very period whatever the sender's timing.

:class:`ControlLoop` is the orchestrator (the bridge, commands, supervisor, status, ring); its
parts keep their own state, plain numbers and arrays: the reference timing
(:mod:`exocore.runtime.reference_timing`: τ, its rate, the pause ramp, the phase events), the
stop sequence (:mod:`exocore.runtime.stop_sequence`) and the flight history
(:mod:`exocore.runtime.flight_history`). The observer's state stays here: its update is the
simulator's compiled kernel (:func:`exocore.simulator.observer_update`), and its outputs q, q̇,
q̈ are what the controller, the supervisor and the stop sequence all read.
"""

from __future__ import annotations

import copy
import gc
import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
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
from exocore.routines.base import Routine, SessionTrajectory, transition_duration
from exocore.routines.spliced import splice_at_cycle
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
    RefusalLog,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.flight_history import FlightHistory
from exocore.runtime.period_kernel import (
    N_VEC,
    NEED_BLOCK,
    NEW_FAULT,
    OBSERVED,
    PHASE_MOVED,
    V_AUX,
    V_DT,
    V_HEARTBEAT_REQUIRED,
    V_N_INT,
    V_OBS,
    V_Q,
    V_Q_REDUNDANT,
    V_QD,
    V_QDD,
    V_REF,
    V_SUP_IN,
    V_SUP_TAU,
    V_TAU_BEFORE,
    V_TAU_CMD,
    V_TAU_MEAS,
    V_TAU_SENT,
    V_TORQUE_ON_AT,
    V_Y,
    publish_sample,
    steady_decide_for,
)
from exocore.runtime.reference_timing import ReferenceTiming, StopRamp
from exocore.runtime.samples import N_INTERNALS
from exocore.runtime.states import apply_command
from exocore.runtime.stop_sequence import (
    BRAKE_FAILED,
    BRAKE_WINDOW,
    RELEASED,
    STOP_CUT,
    STOP_HOLD,
    STOP_NONE,
    STOP_OFF,
    STOP_RELEASE,
    StopConfig,
    StopSequence,
    appended,
)
from exocore.runtime.supervisor_inputs import LEG_INPUT_SIZE, leg_input, write_leg_input
from exocore.simulator import observer_gains, observer_update
from exocore.supervisor import (
    SafetyLimits,
    SupervisorState,
    acknowledge,
    shape_torque,
    supervise,
)
from exocore.supervisor_kernel import (
    S_BRIDGE_ERRORS,
    S_DETECTED,
    S_FAULT,
    S_FAULT_JOINT,
    S_TAU_PREV,
    acknowledge_kernel,
    pack_limits,
    pack_state,
    state_at,
    supervise_kernel,
    unpack_state,
)
from exocore.validation import ConfigError, check_range

logger = logging.getLogger(__name__)

Pace = Literal["realtime", "fast"]
PACES = ("realtime", "fast")

#: [rad/s] a start is refused while a joint moves faster than this (a falling or swinging
#: leg; the encoder's flicker at rest stays well below it).
START_MAX_SPEED = 0.5
#: [s] how long every joint must have stayed below START_MAX_SPEED, torque off, before a
#: start is taken: a swinging leg passes through zero speed at each turning point, where
#: one reading alone calls it still (a start there met the swing's full speed a few
#: milliseconds later: an overspeed stop).
START_STILL_TIME = 0.3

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
    # The steady period (active, no stop, no command) compiled into one call
    # (exocore.runtime.period_kernel); False: the Python path, the specification — every
    # period in Python with the oracle supervisor (exocore.supervisor). Both record the same
    # samples bit for bit; the benchmark measures one against the other.
    compiled: bool = param(True, doc="run the steady period compiled (false: the Python "
                                     "path with the oracle supervisor, for comparison)")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, slots=True)
class RoutineChange:
    """What ``adjust`` carries: each leg's routine with the therapist's new settings, whole
    and fitted to its ROM as a session would plan it (built by the host: fitting samples the
    whole routine, milliseconds no period has), and the cycle it applies from (0-based: the
    cycles run as before). The loop splices it in at that cycle's start
    (:func:`exocore.routines.spliced.splice_at_cycle`), or refuses it when that start has
    passed, or no cycle of the routine remains."""

    legs: tuple[int, ...]  # LEG_CODES of the legs the routines are for
    routines: tuple[Routine, ...]
    from_cycle: int

    def __post_init__(self) -> None:
        if len(self.legs) != len(self.routines) or not self.routines:
            raise ConfigError("routines", "one routine per leg changed")
        check_range("from_cycle", self.from_cycle, 0, 10**6)

    def for_leg(self, leg: int) -> Routine | None:
        for code, routine in zip(self.legs, self.routines, strict=True):
            if code == leg:
                return routine
        return None


#: A command as it comes: (command, time sent on the shared monotonic clock), or
#: (command, time sent, ``at``) — a scheduled command, applied in the first period whose
#: session time since the latest start reaches ``at`` [s] (see :func:`check_scheduled`) —,
#: or (``adjust``, time sent, its :class:`RoutineChange`).
CommandItem = (tuple[Command, float] | tuple[Command, float, float]
               | tuple[Command, float, RoutineChange])

#: [periods] how far below a whole number of periods ``at / period`` may fall and still
#: count as it: the decimal ``at`` is rarely a binary multiple of the period.
_AT_TOLERANCE = 1e-6


def check_scheduled(command: Command, at: float) -> float:
    """``at`` [s] of a scheduled ``command``, checked: finite and ≥ 0 (session time since the
    session's start), and a command that may wait (not ``start``, whose own period is the
    session's zero, nor a heartbeat, which says the host is alive now). Raises ConfigError
    naming ``at``."""
    if not isinstance(at, int | float) or isinstance(at, bool):
        raise ConfigError("at", f"at = {at!r}: a session time in seconds")
    if not math.isfinite(at) or at < 0.0:
        raise ConfigError("at", f"at = {at!r}: the session time a command applies at must be "
                                "finite and ≥ 0 s")
    if command in (Command.START, Command.HEARTBEAT):
        raise ConfigError("at", f"{command.value} cannot be scheduled (at = {at!r}): send it "
                                "when it applies")
    return float(at)


class CommandSource(Protocol):
    def poll(self) -> Sequence[CommandItem]:
        """Pending commands (:data:`CommandItem`); raises EOFError when the sender is
        gone."""
        ...


class StopSource(Protocol):
    def poll(self) -> tuple[Fault, str] | None:
        """A request to stop the session and leave the loop (a termination signal, the
        watchdog gone), or None; polled every period."""
        ...


class QueueCommands:
    """In-process command source (tests, and a loop run in its caller's process)."""

    def __init__(self) -> None:
        self._q: deque[CommandItem] = deque()
        self.closed = False

    def send(self, command: Command | str, t: float = math.nan, at: float | None = None
             ) -> None:
        """Queue ``command`` (sent at ``t``); with ``at``, scheduled (:data:`CommandItem`)."""
        cmd = Command(command)
        self._q.append((cmd, t) if at is None else (cmd, t, check_scheduled(cmd, at)))

    def send_change(self, change: RoutineChange, t: float = math.nan) -> None:
        """Queue an ``adjust`` carrying ``change``."""
        self._q.append((Command.ADJUST, t, change))

    def poll(self) -> list[CommandItem]:
        if self.closed and not self._q:
            raise EOFError("command sender closed")
        out = list(self._q)
        self._q.clear()
        return out


@dataclass(frozen=True, slots=True)
class LoopParts:
    """What one leg's loop runs (built by :mod:`exocore.runtime.session_runtime`)."""

    controller: CompiledController
    trajectory: SessionTrajectory  # its rest_pose is where a stop ramps to
    limits: SafetyLimits


def _part_field(part: str, name: str) -> Any:
    """A loop attribute that reads and writes ``name`` of the loop's ``part``."""
    def get(self: Any) -> Any:
        return getattr(getattr(self, part), name)

    def put(self: Any, value: Any) -> None:
        setattr(getattr(self, part), name, value)

    return property(get, put, doc=f"{part}.{name}")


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
        # limits the caller built from the device's specification; and judge the second
        # position sensors it declares (sensor_disagree).
        parts = replace(parts, limits=parts.limits.within_actuators(caps.torque_limits)
                        .with_redundancy(caps.redundancy_tolerance))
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
        # The supervisor's state, limits and input as the compiled supervisor's arrays
        # (exocore.supervisor_kernel: bit for bit exocore.supervisor, which stays the
        # specification); ``sup`` reads them back as a SupervisorState.
        # The per-period vectors are views of one array (exocore.runtime.period_kernel's
        # V_* slots), which the compiled steady period takes whole.
        self._vec = np.zeros(N_VEC)
        self._vec[V_DT] = self.period
        self._vec[V_HEARTBEAT_REQUIRED] = 1.0 if config.pace == "realtime" else 0.0
        self._sup_limits = pack_limits(parts.limits)
        self._sup_state = pack_state(SupervisorState(), 2)
        self._tau_prev_at = state_at(S_TAU_PREV, 2, 0)
        self.k = 0  # period index
        self.torque_on = False
        # [s], [rad/s] loop time and speed of the last period, torque off, that a joint
        # moved faster than START_MAX_SPEED (see _start_refusal)
        self._moved_at, self._moved_speed = -math.inf, 0.0
        self.refusals: list[tuple[Command, str]] = []
        # Each refusal as it happens: to the parent (``refusal_log``, set by the loop's
        # process), or to a bilateral loop that speaks for both legs (``on_refusal``).
        self.refusal_log: RefusalLog | None = None
        self.on_refusal: Callable[[Command, str], None] | None = None
        self.fault_message = ""
        self.done = False
        # The reference: trajectory + reference time τ and its rate.
        self.timing = ReferenceTiming(parts.trajectory, self.period, config.pause_ramp)
        # Controller.
        self.c_gains = parts.controller.gains_array()
        self.c_nominal = parts.controller.nominal_array()
        self.c_state = parts.controller.initial_state()
        self.n_int = min(len(parts.controller.internals), N_INTERNALS)
        self._vec[V_N_INT] = self.n_int
        self.internals = np.zeros(len(parts.controller.internals))
        # Observer.
        self.obs_gain = observer_gains(config.observer_bandwidth, self.period)
        self.obs_first = True
        self._bind_views()
        # Stop.
        self.stop_seq = StopSequence(config.stop)
        self.last_heartbeat = clock.now()
        self._freeze_cause = 0  # a fault to freeze the flight recorder with after this period
        # Flight recorder history.
        self.history = FlightHistory(round(config.flight_seconds / self.period), leg)
        self.leg = leg  # recorded in every sample (LEG_CODES); set once, never rewritten
        self._t, self._bridge_ok = 0.0, True
        # This period's torque as decided (None after a compiled period: the supervisor's).
        self._tau: tuple[float, ...] | None = (0.0, 0.0)
        self.tau_meas[:] = math.nan
        # The compiled steady period (None: every period runs the Python path), and whether
        # this period's decision was it (then _act publishes its sample compiled too).
        self._steady: Any = steady_decide_for(parts.controller.kernel) \
            if config.compiled and not self._period_hooks_overridden() else None
        self._steady_state: SessionState | None = None
        self.steady_periods = 0  # periods run compiled (decision and sample)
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
        self._steady_arrays = self._steady_inputs()
        # Scheduled commands waiting for their period: (command, sent, periods after the
        # start), and the period of the latest start (-1: none yet). They outlast the host's
        # end: an e-stop it scheduled still lands in its period.
        self.scheduled: list[tuple[Command, float, int]] = []
        self.started_k = -1

    def _bind_views(self) -> None:
        """The per-period vectors as views of :attr:`_vec` (``V_*`` slots): the
        controller's aux input and command, the torque sent, the observer's state and its
        q, q̇, q̈, the reading, the measured torque, the reference (the timing's ``ref``),
        the supervisor's input and torque."""
        v = self._vec
        self.aux = v[V_AUX:V_AUX + N_AUX]
        self.tau_cmd = v[V_TAU_CMD:V_TAU_CMD + 2]
        self.tau_sent = v[V_TAU_SENT:V_TAU_SENT + 2]
        self.obs = v[V_OBS:V_OBS + 6]
        self.q = v[V_Q:V_Q + 2]
        self.qd = v[V_QD:V_QD + 2]
        self.qdd = v[V_QDD:V_QDD + 2]
        self.y = v[V_Y:V_Y + 2]
        self.tau_meas = v[V_TAU_MEAS:V_TAU_MEAS + 2]
        self.timing.ref = v[V_REF:V_REF + 6]
        self.ref = self.timing.ref  # the reference of this period
        self._sup_in = v[V_SUP_IN:V_SUP_IN + LEG_INPUT_SIZE]
        self._sup_tau = v[V_SUP_TAU:V_SUP_TAU + 2]

    def _period_hooks_overridden(self) -> bool:
        """Whether a subclass changes a step of the period the compiled one does in one call
        (the campaign's NaN-speed loop corrupts the estimate after the reference): such a
        loop runs its Python path, which calls the override."""
        cls = type(self)
        return any(getattr(cls, name) is not getattr(ControlLoop, name)
                   for name in ("_reference", "_supervise", "_record", "_phase_events"))

    def _steady_inputs(self) -> tuple[np.ndarray, ...]:
        """What the compiled steady period takes besides this period's numbers: every period
        the same arrays (the controller's state and the reference block are rebound, so
        they are passed on their own)."""
        return (self._vec, self.obs_gain, self.c_gains, self.c_nominal, self.internals,
                self._sup_limits, self._sup_state, self.timing.s, self.ring.header,
                self.history.rows, self.history.pos)

    @property
    def torque_on_at(self) -> float:
        """[s] session time torque was last switched on (NaN: never)."""
        return float(self._vec[V_TORQUE_ON_AT])

    @torque_on_at.setter
    def torque_on_at(self, value: float) -> None:
        self._vec[V_TORQUE_ON_AT] = value

    def __deepcopy__(self, memo: dict[int, Any]) -> ControlLoop:
        """A copy whose per-period vectors are views of its own :attr:`_vec`
        (``copy.deepcopy`` copies each view apart from the array the compiled period
        writes): a loop forked mid-run, as the freeze sweep does, goes on exactly as the
        original would."""
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        if self._steady is not None:
            memo[id(self._steady)] = self._steady  # a compiled function: shared, not copied
        for name, value in vars(self).items():
            setattr(twin, name, copy.deepcopy(value, memo))
        twin._bind_views()
        twin._steady_arrays = twin._steady_inputs()
        return twin

    # The parts' state under the loop's own names (the bilateral loop sets a leg's trajectory;
    # tests put a loop mid-stop by hand).
    trajectory = _part_field("timing", "trajectory")
    stop_phase = _part_field("stop_seq", "phase")
    stop_t0 = _part_field("stop_seq", "t0")
    still_since = _part_field("stop_seq", "still_since")
    still_pose = _part_field("stop_seq", "still_pose")
    release_t0 = _part_field("stop_seq", "release_t0")
    hold_pose = _part_field("stop_seq", "hold_pose")
    brake_t = _part_field("stop_seq", "brake_t")
    brake_pose = _part_field("stop_seq", "brake_pose")
    brake_mean_speed = _part_field("stop_seq", "brake_mean_speed")

    # ----------------------------------------------------------------- commands
    def _take(self, item: CommandItem) -> None:
        """A command as polled: applied now, or (scheduled) kept for its period."""
        if len(item) == 2:
            self._handle(item[0], item[1])
            return
        if isinstance(item[2], RoutineChange):
            self.last_heartbeat = self.clock.now()
            self._adjust(item[2])
            return
        command, sent, at = item
        # Its arrival is the host's sign of life; its application later is not.
        self.last_heartbeat = self.clock.now()
        due = math.ceil(at / self.period - _AT_TOLERANCE)
        self.scheduled.append((command, sent, due))
        self.scheduled.sort(key=lambda s: s[2])  # stable: same period, order of arrival

    def _apply_due(self) -> None:
        """Apply the scheduled commands whose period has come: the first period run at or
        after ``due`` periods past the latest start (a skipped period's command applies in
        the next one run; one that came late, at once)."""
        if self.started_k < 0:
            return
        elapsed = self.k - self.started_k
        while self.scheduled and self.scheduled[0][2] <= elapsed:
            command, sent, _ = self.scheduled.pop(0)
            beat = self.last_heartbeat
            self._handle(command, sent)
            self.last_heartbeat = beat

    def _handle(self, command: Command, sent: float) -> None:
        self.last_heartbeat = self.clock.now()
        if command is Command.HEARTBEAT:
            return
        if command is Command.ADJUST:  # without its RoutineChange: nothing to change to
            self._refuse(command, "adjust carries the routine's new settings",
                         by_state=False)
            return
        cleared = True
        stopping = ""
        if command is Command.ACKNOWLEDGE:
            cleared = self._cause_cleared()
            stopping = self._stop_in_progress()
        tr = apply_command(self.state, command, resume_to=self.resume_to,
                           cause_cleared=cleared, stopping=stopping)
        if not tr.accepted:
            self._refuse(command, tr.reason)
            return
        if command is Command.START and tr.state is SessionState.LEAD_IN:
            reason = self._start_refusal()
            if reason:
                self._refuse(command, reason, by_state=False)
                return
            self._begin()
        elif command is Command.PAUSE:
            self.resume_to = self.state
            self.timing.ramp_rate(0.0, self.k * self.period)
        elif command is Command.RESUME:
            self.timing.ramp_rate(1.0, self.k * self.period)
        elif command is Command.STOP and self.state is not SessionState.LEAD_OUT:
            self._begin_stop_ramp()
        elif command is Command.ESTOP and tr.state is SessionState.ESTOPPED \
                and self.state is not SessionState.ESTOPPED:
            self.status[ESTOP_SEEN] = self.k
            self._note_estop(Fault.ESTOP_COMMAND)
            self._enter_stop(SessionState.ESTOPPED, Fault.ESTOP_COMMAND)
            return
        elif command is Command.ACKNOWLEDGE:
            if self.cfg.compiled:
                acknowledge_kernel(self._sup_state)
            else:
                self.sup = acknowledge(self.sup)
            self.stop_seq.phase = STOP_NONE
            self.fault_message = ""
        self.state = tr.state

    def _adjust(self, change: RoutineChange) -> None:
        """The routine from cycle ``change.from_cycle`` on, with the new settings: the
        trajectory is the same up to that cycle's start, so it is swapped now and the
        reference block re-evaluated from τ. A restart after an acknowledgement runs the new
        settings from the first cycle."""
        tr = apply_command(self.state, Command.ADJUST)
        if not tr.accepted:
            self._refuse(Command.ADJUST, tr.reason)
            return
        traj = self.timing.trajectory
        routine = change.for_leg(self.leg)
        if routine is None or not isinstance(traj, SessionTrajectory):
            self._refuse(Command.ADJUST, "no change for this leg", by_state=False)
            return
        try:
            spliced = splice_at_cycle(traj.routine, routine, change.from_cycle)
        except ConfigError as err:
            self._refuse(Command.ADJUST, str(err), by_state=False)
            return
        now = self.timing.tau - traj.lead_in  # [s] routine time
        if spliced.at < now:
            self._refuse(Command.ADJUST, f"cycle {change.from_cycle + 1} had begun when the "
                                         "change arrived: send it for the next cycle",
                         by_state=False)
            return
        end = np.zeros(6)
        end[0:2] = traj.rest_pose
        last = spliced.evaluate(np.array([spliced.duration]))[0]
        lead_out = max(traj.lead_out, transition_duration(last, end, self.cfg.max_lead_speed,
                                                          0.0))
        self.timing.trajectory = SessionTrajectory(spliced, traj.start_pose, traj.rest_pose,
                                                   traj.lead_in, lead_out)
        self.timing.block = np.zeros((0, 6))  # refilled from τ: the same values up to `at`
        base = self.parts.trajectory
        self.parts = replace(self.parts, trajectory=SessionTrajectory(
            routine, base.start_pose, base.rest_pose, base.lead_in, lead_out))
        logger.info("routine changed from cycle %d (routine time %.3f s)",
                    change.from_cycle + 1, spliced.at)

    def _refuse(self, command: Command, reason: str, by_state: bool = True) -> None:
        """A refused command: kept for the outcome, logged, and told as it happens."""
        self.refusals.append((command, reason))
        if by_state:
            logger.info("refused %s while %s: %s", command.value, self.state.value, reason)
        else:
            logger.info("refused %s: %s", command.value, reason)
        if self.on_refusal is not None:
            self.on_refusal(command, reason)
        elif self.refusal_log is not None:
            self.refusal_log.add(command.value, reason, self.k)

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
        return self.stop_seq.driving()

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
        ago = self.k * self.period - self._moved_at
        if ago < START_STILL_TIME:
            return (f"the leg is moving (it swung at {self._moved_speed:.2f} rad/s "
                    f"{ago:.2f} s ago): wait until it is still, then start")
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
        self.started_k = self.k  # session time 0 of the commands scheduled from now on
        base = self.parts.trajectory
        start = (float(self.q[0]), float(self.q[1]))
        first = base.routine.evaluate(np.array([0.0]))[0]
        s6 = np.zeros(6)
        s6[0:2] = start
        lead_in = base.lead_in if base.lead_in > 0 else 0.0
        lead_in = max(lead_in, transition_duration(s6, first, self.cfg.max_lead_speed, 0.0))
        self.timing.restart(SessionTrajectory(base.routine, start, base.rest_pose, lead_in,
                                              base.lead_out), stopping=False)
        self.c_state = self.parts.controller.initial_state()
        self.stop_seq.phase = STOP_NONE
        try:
            self.bridge.enable()
            self.torque_on = True
            self.torque_on_at = self.k * self.period
        except Exception as exc:  # whatever a transport raises is the bridge's fault
            self._fault(Fault.BRIDGE, exception_text(exc))

    def _begin_stop_ramp(self) -> None:
        """Stop: a quintic from the current reference to rest, then STOPPED."""
        end = np.zeros(6)
        end[0:2] = self.parts.trajectory.rest_pose
        start = self.ref.copy()
        dur = transition_duration(start, end, self.cfg.max_lead_speed, 1.0)
        self.timing.restart(StopRamp(start, end, dur), stopping=True)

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
        if self._sup_state[S_FAULT] == 0.0:
            self._sup_state[S_FAULT], self._sup_state[S_FAULT_JOINT] = float(int(cause)), -1.0
        self.stop_seq.enter(self.k * self.period, self.q, was_driving, cause in CATEGORY_0)
        self._freeze_cause = int(cause)
        if self.stop_seq.phase != STOP_HOLD:
            self._torque_off()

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
        self.timing.advance(t)

    def _phase_events(self) -> None:
        """Lead-in → running → lead-out → finished/stopped, from the reference time."""
        state = self.timing.phase(self.state)
        if state is SessionState.STOPPED or state is SessionState.FINISHED:
            self._finish(state)
        else:
            self.state = state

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
            for item in self.commands.poll():
                self._take(item)
        except EOFError:
            self._host_gone()
        if self.scheduled:
            self._apply_due()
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
            elif self._steady is not None and self.stop_seq.phase == STOP_NONE \
                    and self.torque_on and self.state in ACTIVE \
                    and self._decide_steady(t, wall, lateness, missed, reading):
                return
            self.y[:] = reading.q
            self.tau_meas[:] = reading.tau
            self._vec[V_Q_REDUNDANT:V_Q_REDUNDANT + 2] = reading.q_redundant
            y = self.y
            if math.isfinite(y[0]) and math.isfinite(y[1]):  # (np.all(np.isfinite) costs 5 µs)
                observer_update(2, self.obs_first, self.y, self.obs, self.obs_gain,
                                self.period, self.tau_sent, self.c_nominal, self.q, self.qd,
                                self.qdd)
                self.obs_first = False
                self.q[:] = self.y  # the controller sees the reading; speeds are estimated
            else:
                self.q[:] = self.y
            if not self.torque_on:
                fastest = max(abs(self.qd[0]), abs(self.qd[1]))
                if fastest > START_MAX_SPEED:
                    self._moved_at, self._moved_speed = t, float(fastest)
        active = self.state in ACTIVE and self.stop_seq.phase == STOP_NONE
        if active:
            self._reference(t)
        else:
            self.ref[2:6] = 0.0
            phase = self.stop_seq.phase
            if phase in (STOP_HOLD, STOP_RELEASE):
                # What the stop holds is the reference now (the 3D view's ghost, the
                # replay): the pose it began at, not the routine's last target.
                self.ref[0:2] = self.stop_seq.hold_pose
            elif phase in (STOP_OFF, STOP_CUT) or self.state is SessionState.IDLE \
                    or not math.isfinite(self.ref[0]):
                # Torque off after a stop, or idle: nothing is held, the reference is the leg.
                self.ref[0:2] = self.q
        # Command.
        if active and bridge_ok:
            self.parts.controller.kernel(t, self.period, self.q, self.qd, self.qdd, self.ref,
                                         self.aux, self.c_gains, self.c_nominal, self.c_state,
                                         self.tau_cmd, self.internals)
        elif self.stop_seq.phase in (STOP_HOLD, STOP_RELEASE) and bridge_ok:
            self._hold_law(t)
        else:
            self.tau_cmd[:] = 0.0
        hb_age = self.clock.now() - self.last_heartbeat
        write_leg_input(self._sup_in, t, self.period, active, bridge_ok, missed,
                        active and self.cfg.pace == "realtime", self.ring.overflowed,
                        self.calibrated, lateness, hb_age, self._frozen_judged(t, bridge_ok),
                        self.q, self.qd, self.qdd, self.ref, self.tau_cmd, self.tau_sent,
                        self.obs, self.c_nominal, self._vec[V_Q_REDUNDANT:V_Q_REDUNDANT + 2])
        tau = self._supervise(t, bridge_ok)
        self._t, self._tau, self._bridge_ok = t, tau, bridge_ok

    def _decide_steady(self, t: float, wall: float, lateness: float, missed: bool,
                       reading: Any) -> bool:
        """The rest of a steady period's decision, compiled
        (:mod:`exocore.runtime.period_kernel`); False when the period is not steady after
        all (the reference is ramping): then nothing was changed and the Python path
        decides. A fault the supervisor latches here is handled as the Python path does."""
        timing = self.timing
        args = (t, lateness, missed, self.clock.now() - self.last_heartbeat, self.obs_first,
                wall, self.k, self.state.code, reading.q, reading.tau, reading.q_redundant,
                self.c_state)
        try:
            code = self._steady(*args, timing.block, *self._steady_arrays)
        except TypeError:
            # A bridge whose readings are not float64 vectors: nothing ran (numba found no
            # matching signature); this loop decides in Python from now on.
            logger.warning("the bridge's readings do not fit the compiled period: the loop "
                           "runs its Python path")
            self._steady = None
            return False
        if code == NEED_BLOCK:
            if not (timing.rate == 1.0 and timing.rate_from == timing.rate_to):
                return False
            timing.refill(timing.tau)
            code = self._steady(*args, timing.block, *self._steady_arrays)
            if code == NEED_BLOCK:
                return False
        if code & OBSERVED:
            self.obs_first = False
        self._t, self._tau, self._bridge_ok = t, None, True
        self._steady_state = self.state
        if code & NEW_FAULT:
            self._steady_state = None
            self._tau = self._after_supervise(t, True, (float(self._sup_tau[0]),
                                                        float(self._sup_tau[1])))
        elif code & PHASE_MOVED:  # the Python path moves the phase on and records
            self._steady_state = None
        return True

    def _act_steady(self, wall: float) -> None:
        """A steady period's write and sample (its row written by the decision)."""
        try:
            self.bridge.write(self.tau_sent)
        except Exception as exc:  # whatever a transport raises counts as a bridge error
            self._bridge_error = exception_text(exc)
            self._sup_state[S_BRIDGE_ERRORS] += 1.0
        history, ring, latest = self.history, self.ring, self.latest
        publish_sample(history.rows, history.pos, self.clock.now() - wall, ring.records,
                       ring.header, latest.records, latest.seq, self.status.slots, self.k,
                       self.state.code, self._sup_state)
        self.stop_phases_seen |= 1 << STOP_NONE
        self._steady_state = None
        self.steady_periods += 1
        self.k += 1

    def _act(self, wall: float, lateness: float) -> None:
        """Stop progression, write, phase events, record."""
        if self._steady_state is self.state:
            self._act_steady(wall)
            return
        self._steady_state = None
        t, bridge_ok = self._t, self._bridge_ok
        tau = self._tau if self._tau is not None else (float(self._sup_tau[0]),
                                                       float(self._sup_tau[1]))
        # Stop progression.
        if self.stop_seq.phase in (STOP_HOLD, STOP_RELEASE):
            self._stop_progress(t)
        # Write.
        if self.torque_on and bridge_ok:
            self.tau_sent[0], self.tau_sent[1] = tau
            try:
                self.bridge.write(self.tau_sent)
                if self.state is SessionState.ESTOPPED and self.status[ESTOP_HELD] < 0 \
                        and self.stop_seq.phase in (STOP_HOLD, STOP_RELEASE):
                    self.status[ESTOP_HELD] = self.k
            except Exception as exc:  # whatever a transport raises counts as a bridge error
                self._bridge_error = exception_text(exc)
                self._sup_state[S_BRIDGE_ERRORS] += 1.0
        elif not self.torque_on:
            self.tau_sent[:] = 0.0
        if self.state in ACTIVE and self.stop_seq.phase == STOP_NONE:
            self._phase_events()
        if self.note is not None and self.fault_message is not self._noted:
            # Before the period's sample: a parent that sees the fault finds its words.
            self._noted = self.fault_message
            self.note.publish(self._noted)
        self._record(t, wall, lateness, self.clock.now() - wall)
        if self._freeze_cause:
            # Frozen after recording, so the flight recorder holds the sample of the period
            # that tripped the fault.
            self.history.freeze_into(self.flight, self._freeze_cause)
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
        if self.stop_seq.phase == STOP_HOLD and self._bridge_ok:
            self._hold_law(self._t)
            self._tau = shape_torque(self.parts.limits, tuple(self.q.tolist()),
                                     tuple(self.qd.tolist()), tuple(self.tau_cmd.tolist()),
                                     self._tau_before, self.period)
            self._set_tau_prev(self._tau)

    @property
    def sup(self) -> SupervisorState:
        """The supervisor's state (read back from its arrays: for tests and reports, not
        for every period — :attr:`sup_fault` is)."""
        return unpack_state(self._sup_state)

    @sup.setter
    def sup(self, state: SupervisorState) -> None:
        self._sup_state[:] = pack_state(state, 2)

    @property
    def sup_fault(self) -> Fault:
        """The supervisor's latched fault."""
        return Fault(int(self._sup_state[S_FAULT]))

    def _set_tau_prev(self, tau: tuple[float, ...]) -> None:
        i = self._tau_prev_at
        self._sup_state[i], self._sup_state[i + 1] = tau[0], tau[1]

    def _supervise(self, t: float, bridge_ok: bool) -> tuple[float, ...]:
        """The supervisor's torque for this period (its input written by :meth:`_decide`),
        and the stop a new fault starts."""
        st = self._sup_state
        i = self._tau_prev_at
        # What join_stop (and a fault's hold below) shapes a hold from, this period.
        self._vec[V_TAU_BEFORE:V_TAU_BEFORE + 2] = st[i:i + 2]
        was_clear = st[S_FAULT] == 0.0
        if self.cfg.compiled:
            supervise_kernel(self._sup_limits, st, self._sup_in, st, self._sup_tau)
            tau: tuple[float, ...] = (float(self._sup_tau[0]), float(self._sup_tau[1]))
        else:
            # The oracle, on the same input (its dataclass read from the same array).
            tau, new = supervise(self.parts.limits, self.sup, leg_input(self._sup_in))
            self.sup = new
            self._sup_tau[0], self._sup_tau[1] = tau
        if was_clear and st[S_FAULT] != 0.0:
            return self._after_supervise(t, bridge_ok, tau)
        if self.stop_seq.phase in (STOP_HOLD, STOP_RELEASE) and \
                Fault(int(st[S_DETECTED])) in CATEGORY_0:
            # A second fault during a category-1 stop that makes the hold untrustworthy (a
            # sensor gone bad, the bridge lost): torque off now. The first fault stays latched.
            self._cut(Fault(int(st[S_DETECTED])))
        return tau

    @property
    def _tau_before(self) -> tuple[float, ...]:
        """The torque sent last period as this period's supervisor saw it."""
        v = self._vec
        return (float(v[V_TAU_BEFORE]), float(v[V_TAU_BEFORE + 1]))

    def _after_supervise(self, t: float, bridge_ok: bool, tau: tuple[float, ...]
                         ) -> tuple[float, ...]:
        """The period's torque once the supervisor latched a fault (``tau``: its own): the
        stop the fault starts, and its hold law in this very period."""
        st = self._sup_state
        tau_before = self._tau_before
        if self.state not in LATCHED:
            fault = Fault(int(st[S_FAULT]))
            self._fault(fault, self._describe(fault, int(st[S_FAULT_JOINT])))
            if self.stop_seq.phase == STOP_HOLD and bridge_ok:
                # The hold law takes over in this very period, through the same limits
                # (shaped from the torque sent last period, as the controller's was).
                self._hold_law(t)
                tau = shape_torque(self.parts.limits, (float(self.q[0]), float(self.q[1])),
                                   (float(self.qd[0]), float(self.qd[1])),
                                   tuple(self.tau_cmd.tolist()), tau_before, self.period)
                self._set_tau_prev(tau)
        elif self.stop_seq.phase in (STOP_HOLD, STOP_RELEASE) and \
                Fault(int(st[S_DETECTED])) in CATEGORY_0:
            self._cut(Fault(int(st[S_DETECTED])))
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

    def _cut(self, fault: Fault) -> None:
        """Category 0 during a category-1 stop: the hold can no longer be trusted."""
        logger.warning("%s during a controlled stop: torque cut", fault.slug)
        self.stop_seq.phase = STOP_CUT
        self.fault_message = appended(self.fault_message,
                                      f"then {FAULT_MESSAGES[fault]}: torque cut")
        self._torque_off()

    def _hold_law(self, t: float) -> None:
        """The stop's hold torque into the command (:meth:`StopSequence.hold_law`)."""
        self.stop_seq.hold_law(t, self.q, self.qd, self.c_nominal, self.tau_cmd)

    def _stop_progress(self, t: float) -> None:
        seq = self.stop_seq
        outcome = seq.progress(t, self.q)
        if outcome == BRAKE_FAILED:
            logger.warning("controlled stop failed to brake in %.2f s (%.2f rad/s): "
                           "torque cut", seq.cfg.brake_time, seq.brake_mean_speed)
            self.fault_message = appended(self.fault_message,
                                          "controlled stop failed: torque cut")
            self._torque_off()
        elif outcome == RELEASED:
            self._torque_off()

    def _record(self, t: float, wall: float, lateness: float, compute: float) -> None:
        stop_phase = self.stop_seq.phase
        rec = self.history.record(t, wall, self.k, self.state.code, int(self._sup_state[S_FAULT]),
                                  stop_phase, self.torque_on, self.q, self.qd, self.ref,
                                  self.tau_cmd, self.tau_sent, self.tau_meas, self.internals,
                                  self.n_int, lateness, compute)
        self.stop_phases_seen |= 1 << stop_phase
        # When the ring is full the next period's supervisor sees its overflow flag and
        # latches the fault; the flight recorder keeps this sample.
        self.ring.push(rec)
        self.latest.publish(rec)
        st = self.status
        st[ALIVE] = st[ALIVE] + 1
        st[STATE] = self.state.code
        st[FAULT] = int(self._sup_state[S_FAULT])
        st[FAULT_JOINT] = int(self._sup_state[S_FAULT_JOINT])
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


# The stop's configuration and phase names, and the brake window, live with the stop
# sequence (exocore.runtime.stop_sequence); they are importable from here as before.
__all__ = ["BRAKE_WINDOW", "MAX_BUSY_FRACTION", "MAX_SKIPS_LISTED", "PACES", "START_MAX_SPEED",
           "START_TOLERANCE", "STOP_CUT", "STOP_HOLD", "STOP_NONE", "STOP_OFF", "STOP_RELEASE",
           "CommandItem", "CommandSource", "ControlLoop", "LoopConfig", "LoopOutcome",
           "LoopParts", "Pace", "QueueCommands", "RoutineChange", "StopConfig", "StopSource",
           "check_scheduled",
           "run_loop", "spin_time"]
