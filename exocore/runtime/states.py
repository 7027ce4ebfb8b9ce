"""The session state machine: which command moves a session from which state to which.

The states, commands and fault codes themselves are plain names in :mod:`exocore.lifecycle`
(re-exported here), where the supervisor can import them without reaching into ``runtime/``;
why a stop is category 0 or 1 is explained there. Transitions happen two ways:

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
    idle ──(the host ends the session on purpose: SessionProcess.release)──▶ stopped
    any state ──(marked from outside, e.g. after a crash)──▶ interrupted
"""

from __future__ import annotations

from dataclasses import dataclass

from exocore.lifecycle import (
    ACTIVE,
    CATEGORY_0,
    COMMANDS,
    FAULT_MESSAGES,
    LATCHED,
    STATE_CODES,
    STATES,
    TERMINAL,
    Command,
    Fault,
    SessionState,
)

__all__ = ["ACTIVE", "CATEGORY_0", "COMMANDS", "FAULT_MESSAGES", "LATCHED", "STATES",
           "STATE_CODES", "TERMINAL", "Command", "Fault", "SessionState", "Transition",
           "apply_command"]


@dataclass(frozen=True, slots=True)
class Transition:
    """The outcome of a command: the new state, or a refusal with its reason."""

    state: SessionState
    accepted: bool
    reason: str = ""


def apply_command(state: SessionState, command: Command, *, resume_to: SessionState | None = None,
                  cause_cleared: bool = True, stopping: str = "") -> Transition:
    """The state after ``command`` in ``state``; a refusal leaves ``state`` unchanged.

    ``resume_to`` is the state a pause interrupted (``lead_in`` or ``running``);
    ``cause_cleared`` is False while the cause of a latched stop persists (an e-stop button
    still pressed), which refuses the acknowledgement. ``stopping`` names the phase of a
    category-1 stop still under way (braking and holding, or releasing), empty once torque
    is off: an acknowledgement is refused during it.

    Why refused, not deferred until torque is off: acknowledging returns to ``idle``, where
    nothing holds the leg, so accepting it mid-stop drops the leg (34° and 38° in a
    second). A deferred acknowledgement would take effect seconds after it was given, when
    the operator may have turned away, and would make one command act at two times; a
    refusal with its reason keeps every command's effect immediate and visible, and the
    operator acknowledges again once the console shows torque off.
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
    if c is Command.ADJUST:
        if s in (SessionState.LEAD_IN, SessionState.RUNNING, SessionState.PAUSED):
            return Transition(s, True, "the routine changes at the cycle boundary named")
        return Transition(s, False, f"cannot change the routine while {s.value} (only during "
                                    "the lead-in, the routine or a pause)")
    if c is Command.ACKNOWLEDGE:
        if s in LATCHED:
            if stopping:
                return Transition(s, False, f"the controlled stop is still {stopping}; "
                                            "acknowledge once torque is off")
            if not cause_cleared:
                return Transition(s, False, "the cause is still present (e-stop input pressed "
                                            "or the device unreachable)")
            return Transition(SessionState.IDLE, True)
        return Transition(s, False, f"nothing to acknowledge while {s.value}")
    raise AssertionError(f"unhandled command {c!r}")  # pragma: no cover - enum is exhaustive
