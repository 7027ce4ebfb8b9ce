"""The names of a session's life — its states, the commands it takes and the faults that stop
it — defined here once, used everywhere.

Plain names with no logic, at the base of exocore: the supervisor (which latches a
:class:`Fault`), the control loop, the recorder, the server and the console all import them
from here. The state machine that moves between the states is
:func:`exocore.runtime.states.apply_command` (and the loop's own events).

Every recorded sample carries a state's :attr:`SessionState.code` and a fault's value, so
both enums are append-only.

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
    #: change the routine's settings from a cycle on (it carries a RoutineChange)
    ADJUST = "adjust"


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
    TERMINATED = 15  # the loop or its watchdog was asked to terminate (SIGTERM/SIGHUP/SIGINT)
    WATCHDOG_LOST = 16  # the watchdog process is gone: nothing could stop a dead loop
    OTHER_LEG = 17  # bilateral session: the other leg latched a fault; this one stops with it
    CONTROL_NAN = 18  # the controller's command or the reference is not a finite number
    SENSOR_DISAGREE = 19  # a joint's two position sensors disagree beyond their tolerance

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
    Fault.HEARTBEAT: "the heartbeat from the controlling console page or script stopped",
    Fault.RECORDER_OVERFLOW: "the recorder stopped reading samples (buffer full)",
    Fault.HOST_LOST: "the process that started the session is gone",
    Fault.OVERSPEED: "a joint moved faster than its speed limit",
    Fault.STOP_FAILED: "the controlled stop did not brake in time; torque was cut",
    Fault.ESTOP_INPUT: "the hardware emergency stop was pressed",
    Fault.ESTOP_COMMAND: "emergency stop commanded",
    Fault.TERMINATED: "the control loop was asked to terminate (a signal): controlled stop",
    Fault.WATCHDOG_LOST: "the watchdog process is gone: the session stops while it can",
    Fault.OTHER_LEG: "the other leg of the bilateral session stopped",
    Fault.CONTROL_NAN: "the controller or the reference produced a non-finite value",
    Fault.SENSOR_DISAGREE: "a joint's two position sensors disagree beyond their tolerance "
                           "(or the second one was lost)",
}

#: Faults after which a category-1 (hold) stop cannot be trusted: torque is cut at once.
CATEGORY_0 = frozenset({Fault.SENSOR_NAN, Fault.SENSOR_RANGE, Fault.SENSOR_STUCK, Fault.BRIDGE,
                        Fault.STOP_FAILED, Fault.SENSOR_DISAGREE})
