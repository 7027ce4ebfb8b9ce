"""Session states, commands and fault codes — defined here once, used everywhere.

The control loop, the server, the recorder and the console all name states with
:class:`SessionState`. Transitions happen two ways:

* commands from outside (:class:`Command`), checked by :func:`apply_command`, which refuses an
  illegal one with a reason and changes nothing;
* events inside the loop (the lead-in or the routine ends, the lead-out reaches rest, the
  supervisor latches a fault), which the control loop applies itself, entering ``FAULTED``
  or ``ESTOPPED`` on a latched fault.

::

    idle ──start──▶ lead_in ──(lead-in done)──▶ running ──(routine done)──▶ lead_out
                      │  ▲                        │  ▲                       │
                   pause resume                pause resume          (at rest)├──▶ finished
                      ▼  │                        ▼  │                       │   (or stopped,
                     paused ◀────────────────────────┘                       │    after stop)
    lead_in / running / paused ──stop──▶ lead_out (a controlled ramp to rest) ─┘
    any live state ──estop──▶ estopped   any active state ──(fault)──▶ faulted
    faulted / estopped ──acknowledge──▶ idle   (never moves; a new start does)
    any state ──(marked from outside, e.g. after a crash)──▶ interrupted

Stop categories (IEC 60204-1 §9.2.2) and why. Cutting torque at once (category 0) drops an
extended leg: a seated patient's extended shank and foot fall under about 4–6 N·m of gravity
onto a healing ACL graft, and a standing patient's hip and knee buckle. E-stops and protective
stops are therefore **category 1**: on the next control period the controller is replaced by
a hold law (nominal gravity compensation plus joint damping) that brakes the joints and holds
the leg; once it is still, the hold torque is ramped to zero over a set time, so the leg
settles under damping, and then torque is switched off. **Category 0** is the fallback when a
category-1 stop cannot be trusted: the bridge is lost (no reading, no command path), the
sensors are implausible (the hold law would act on a wrong angle), or the braking fails to
slow the joints below its brake speed within its brake time. Both latch: only an
acknowledgement clears them, and that returns to ``idle`` with torque off; motion needs a new
explicit start.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, StrEnum


class SessionState(StrEnum):
    IDLE = "idle"
    LEAD_IN = "lead_in"
    RUNNING = "running"
    PAUSED = "paused"
    LEAD_OUT = "lead_out"
    FINISHED = "finished"
    STOPPED = "stopped"
    FAULTED = "faulted"
    ESTOPPED = "estopped"
    INTERRUPTED = "interrupted"  # set from outside (the server after a crash), never by the loop

    @property
    def code(self) -> int:
        """Small integer stored in every recorded sample."""
        return STATE_CODES[self]


#: Order fixed for the recorded ``state`` column; append only.
STATES: tuple[SessionState, ...] = tuple(SessionState)
STATE_CODES: dict[SessionState, int] = {s: i for i, s in enumerate(STATES)}

#: States in which the controller drives the joints.
ACTIVE = frozenset({SessionState.LEAD_IN, SessionState.RUNNING, SessionState.PAUSED,
                    SessionState.LEAD_OUT})
#: States a session never leaves (a new session is needed).
TERMINAL = frozenset({SessionState.FINISHED, SessionState.STOPPED, SessionState.INTERRUPTED})
#: States that latch until acknowledged.
LATCHED = frozenset({SessionState.FAULTED, SessionState.ESTOPPED})


class Command(StrEnum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "estop"
    ACKNOWLEDGE = "acknowledge"
    HEARTBEAT = "heartbeat"


COMMANDS: tuple[Command, ...] = tuple(Command)


class Fault(IntEnum):
    """Why a session left normal operation; the code is recorded in every sample."""

    NONE = 0
    TRACKING = 1  # tracking error above its threshold for longer than its time
    SENSOR_NAN = 2  # a non-finite reading
    SENSOR_RANGE = 3  # a reading outside the joint's plausible range
    SENSOR_STUCK = 4  # identical readings while the reference moves
    BRIDGE = 5  # the bridge reported an error or did not answer
    OVERRUN = 6  # more missed deadlines in a row than the budget
    STALL = 7  # one period far too late (the loop stalled)
    HEARTBEAT = 8  # no heartbeat from the watching console / script
    RECORDER_OVERFLOW = 9  # the lossless sample channel is full: its reader stopped
    HOST_LOST = 10  # the process that started the session is gone
    OVERSPEED = 11  # a joint faster than its speed limit by the fault factor
    STOP_FAILED = 12  # a category-1 stop did not brake in time (category 0 followed)
    ESTOP_INPUT = 13  # the hardware e-stop input (recorded as the e-stop's cause)
    ESTOP_COMMAND = 14  # the e-stop command (recorded as the e-stop's cause)

    @property
    def slug(self) -> str:
        return self.name.lower()


FAULT_MESSAGES: dict[Fault, str] = {
    Fault.NONE: "no fault",
    Fault.TRACKING: "tracking error above its limit for too long",
    Fault.SENSOR_NAN: "a joint sensor returned a non-finite value",
    Fault.SENSOR_RANGE: "a joint sensor reading is outside the plausible range",
    Fault.SENSOR_STUCK: "a joint sensor reading stopped changing while the joint should move",
    Fault.BRIDGE: "the device bridge reported an error or stopped answering",
    Fault.OVERRUN: "the control loop missed too many deadlines in a row",
    Fault.STALL: "the control loop stalled",
    Fault.HEARTBEAT: "the heartbeat from the watching console or script stopped",
    Fault.RECORDER_OVERFLOW: "the recorder stopped reading samples (buffer full)",
    Fault.HOST_LOST: "the process that started the session is gone",
    Fault.OVERSPEED: "a joint moved faster than its speed limit",
    Fault.STOP_FAILED: "the controlled stop did not brake in time; torque was cut",
    Fault.ESTOP_INPUT: "the hardware emergency stop was pressed",
    Fault.ESTOP_COMMAND: "emergency stop commanded",
}

#: Faults after which a category-1 (hold) stop cannot be trusted: torque is cut at once.
CATEGORY_0 = frozenset({Fault.SENSOR_NAN, Fault.SENSOR_RANGE, Fault.SENSOR_STUCK, Fault.BRIDGE,
                        Fault.STOP_FAILED})


@dataclass(frozen=True, slots=True)
class Transition:
    """The outcome of a command: the new state, or a refusal with its reason."""

    state: SessionState
    accepted: bool
    reason: str = ""


def apply_command(state: SessionState, command: Command, *, resume_to: SessionState | None = None,
                  cause_cleared: bool = True) -> Transition:
    """The state after ``command`` in ``state``; a refusal leaves ``state`` unchanged.

    ``resume_to`` is the state a pause interrupted (``lead_in`` or ``running``);
    ``cause_cleared`` is False while the cause of a latched stop persists (an e-stop button
    still pressed), which refuses the acknowledgement.
    """
    s, c = state, command
    if c is Command.HEARTBEAT:
        return Transition(s, True)
    if s is SessionState.INTERRUPTED:
        return Transition(s, False, "the session was interrupted; start a new session")
    if c is Command.ESTOP:
        if s is SessionState.ESTOPPED:
            return Transition(s, True, "already e-stopped")
        if s in TERMINAL:
            return Transition(s, True, f"the session has {s.value}; torque is already off")
        return Transition(SessionState.ESTOPPED, True)
    if c is Command.START:
        if s is SessionState.IDLE:
            return Transition(SessionState.LEAD_IN, True)
        if s in LATCHED:
            return Transition(s, False, f"the session is {s.value}: acknowledge it first")
        if s in TERMINAL:
            return Transition(s, False, f"the session has {s.value}; start a new session")
        return Transition(s, False, f"the session is already {s.value}")
    if c is Command.PAUSE:
        if s in (SessionState.LEAD_IN, SessionState.RUNNING):
            return Transition(SessionState.PAUSED, True)
        return Transition(s, False, f"cannot pause while {s.value} (only during the lead-in "
                                    "or the routine)")
    if c is Command.RESUME:
        if s is SessionState.PAUSED:
            target = resume_to or SessionState.RUNNING
            if target not in (SessionState.LEAD_IN, SessionState.RUNNING):
                return Transition(s, False, f"cannot resume into {target.value}")
            return Transition(target, True)
        return Transition(s, False, f"cannot resume while {s.value} (only when paused)")
    if c is Command.STOP:
        if s in (SessionState.LEAD_IN, SessionState.RUNNING, SessionState.PAUSED):
            return Transition(SessionState.LEAD_OUT, True)
        if s is SessionState.LEAD_OUT:
            return Transition(s, True, "already ramping down")
        return Transition(s, False, f"nothing to stop while {s.value}")
    if c is Command.ACKNOWLEDGE:
        if s in LATCHED:
            if not cause_cleared:
                return Transition(s, False, "the cause is still present (e-stop input pressed "
                                            "or the device unreachable)")
            return Transition(SessionState.IDLE, True)
        return Transition(s, False, f"nothing to acknowledge while {s.value}")
    raise AssertionError(f"unhandled command {c!r}")  # pragma: no cover - enum is exhaustive
