"""Both legs of a bilateral session in one control loop.

Decision: **one loop driving both legs' joints in the same period**, not two loops locked to
one clock. Each leg keeps its own :class:`~exocore.runtime.loop.ControlLoop` (its controller,
observer, supervisor with its own per-joint limits, stop sequence and bridge), and
:class:`BilateralLoop` steps both inside one period in two halves: first each leg *decides*
(commands, read, estimate, command, supervise), then — still in that period — a leg whose
supervisor latched a fault stops the other (:meth:`ControlLoop.join_stop`: the other leg's
hold law replaces the command it had decided), then each leg *acts* (stop progression,
write, record). Why:

* "an e-stop, a fault on either leg, a lost host or heartbeat stops both legs in the same
  period" is then true by construction: a command, the pipe's end-of-file and a termination
  request are read once per period and given to both legs; a fault is seen before either
  leg writes. Two processes would need a barrier every period and a way to pass a fault
  across within it — a millisecond is too short for either to be trustworthy;
* one deadline, one command pipe, one heartbeat, one watchdog, one ring: the samples of both
  legs carry the same period index by construction, and a skipped period is skipped for
  both;
* the cost is one core doing twice the per-period work (two controllers, two supervisors),
  which the benchmark (``exoconsole bench loop --legs both``) measures.

Both legs start their routines in the same period: each leg's lead-in runs from its own
measured pose (:meth:`ControlLoop._begin`: at most ``max_lead_speed``), so two legs at
different distances from their routines' first points — a two-leg custom table's legs start
apart — would otherwise enter their routines at different times; a start gives both legs the
longer lead-in (:meth:`BilateralLoop._share_lead_in`; the built-in gait's legs start alike
and nothing changes for them).

The leg that did not fault stops with a category-1 stop (``other_leg``): its sensors are not
in doubt, so it holds and releases even when the faulted leg's stop is category 0.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

from exocore.lifecycle import LATCHED, Command, Fault, SessionState
from exocore.routines.base import SessionTrajectory
from exocore.runtime.channels import FAULT, STATE, TORQUE_ON, MessageSlot, RefusalLog
from exocore.runtime.loop import ControlLoop, QueueCommands
from exocore.supervisor import SupervisorState

LEG_NAMES = ("left", "right")


class _FannedCommands:
    """What one leg's loop polls: this period's commands, read once for both legs."""

    def __init__(self) -> None:
        self.pending: list[tuple[Command, float]] = []
        self.closed = False

    def poll(self) -> list[tuple[Command, float]]:
        if self.closed:
            raise EOFError("command sender closed")
        out, self.pending = self.pending, []
        return out


class BilateralLoop:
    """Two legs' :class:`ControlLoop` stepped together (see the module docstring); what
    :func:`~exocore.runtime.loop.run_loop` needs of a loop, for both."""

    def __init__(self, legs: tuple[ControlLoop, ControlLoop], commands: Any,
                 stops: Any | None = None, names: tuple[str, str] = LEG_NAMES,
                 note: MessageSlot | None = None) -> None:
        if len(legs) != 2:
            raise ValueError("a bilateral loop has two legs")
        if legs[0].period != legs[1].period:
            raise ValueError("both legs' bridges must run at the same rate")
        self.legs = legs
        self.names = names
        self.commands = commands
        self.stops = stops
        self._fanned = (_FannedCommands(), _FannedCommands())
        for leg, fan in zip(legs, self._fanned, strict=True):
            leg.commands = fan
            leg.stops = None  # read here, once, for both
        first = legs[0]
        self.clock, self.period, self.cfg = first.clock, first.period, first.cfg
        self.status, self.ring = first.status, first.ring
        self.extra_refusals: list[tuple[Command, str]] = []
        # Each leg's refusals, named, and the pair's own, to the parent as they happen.
        self.refusal_log: RefusalLog | None = None
        self._refused_now: list[tuple[str, Command, str]] = []  # this period's, per leg
        for name, leg in zip(names, legs, strict=True):
            leg.on_refusal = partial(self._leg_refused, name)
        self.origin: int | None = None  # the leg whose fault stopped both
        self.host_lost = False
        self.must_exit = False
        self.note = note
        self._noted = tuple(leg.fault_message for leg in legs)

    # ------------------------------------------------------------ run_loop's view
    @property
    def k(self) -> int:
        return self.legs[0].k

    @k.setter
    def k(self, value: int) -> None:
        for leg in self.legs:
            leg.k = value

    @property
    def done(self) -> bool:
        return all(leg.done for leg in self.legs)

    @property
    def torque_on(self) -> bool:
        return any(leg.torque_on for leg in self.legs)

    @torque_on.setter
    def torque_on(self, value: bool) -> None:
        for leg in self.legs:
            leg.torque_on = value

    @property
    def state(self) -> SessionState:
        """A latched leg's state (the origin's first), else the legs' common state."""
        order = [self.origin] if self.origin is not None else []
        for i in [*order, 0, 1]:
            if self.legs[i].state in LATCHED:
                return self.legs[i].state
        return self.legs[0].state

    @property
    def sup(self) -> SupervisorState:
        i = self.origin if self.origin is not None else 0
        return self.legs[i].sup

    @property
    def sup_fault(self) -> Fault:
        i = self.origin if self.origin is not None else 0
        return self.legs[i].sup_fault

    @property
    def fault_message(self) -> str:
        return "; ".join(f"{name}: {leg.fault_message}"
                         for name, leg in zip(self.names, self.legs, strict=True)
                         if leg.fault_message)

    @property
    def refusals(self) -> list[tuple[Command, str]]:
        out = list(self.extra_refusals)
        for name, leg in zip(self.names, self.legs, strict=True):
            for command, reason in leg.refusals:
                if (command, reason) not in out and (command, f"{name}: {reason}") not in out:
                    out.append((command, reason))
        return out

    @property
    def host_lost_at(self) -> int:
        return max(leg.host_lost_at for leg in self.legs)

    @property
    def host_lost_clock(self) -> float:
        seen = [leg.host_lost_clock for leg in self.legs if leg.host_lost_at >= 0]
        return max(seen) if seen else math.nan

    @property
    def torque_off_at(self) -> int:
        return max(leg.torque_off_at for leg in self.legs)

    @property
    def torque_off_clock(self) -> float:
        seen = [leg.torque_off_clock for leg in self.legs if leg.torque_off_at >= 0]
        return max(seen) if seen else math.nan

    @property
    def stop_phases_seen(self) -> int:
        return self.legs[0].stop_phases_seen | self.legs[1].stop_phases_seen

    def open(self) -> None:
        for leg in self.legs:
            leg.open()

    def close(self) -> None:
        try:
            self.legs[0].close()
        finally:
            self.legs[1].close()

    # ----------------------------------------------------------------- period
    def step(self, wall: float, lateness: float, missed: bool) -> None:
        legs = self.legs
        try:
            pending = self.commands.poll()
        except EOFError:
            pending = []
            for fan in self._fanned:
                fan.closed = True  # each leg sees its host gone, in this period
            self.commands = QueueCommands()
        pending = [c for c in pending if not self._refuse_start(c[0])]
        for fan in self._fanned:
            fan.pending = list(pending)
        if self.stops is not None:
            request = self.stops.poll()
            if request is not None:
                self.must_exit = True
                for leg in legs:
                    leg.must_exit = True
                    leg._fault(*request)
        latched_before = [leg.state in LATCHED for leg in legs]
        idle_before = all(leg.state is SessionState.IDLE for leg in legs)
        for leg in legs:
            leg._decide(wall, lateness, missed)
        if self._refused_now:
            self._log_leg_refusals()
        # Each leg tells its host's end from a deliberate one (ControlLoop._host_gone).
        self.host_lost = self.host_lost or any(leg.host_lost for leg in legs)
        if idle_before and all(leg.state is SessionState.LEAD_IN for leg in legs):
            self._share_lead_in()
        tripped = [i for i in (0, 1) if legs[i].state in LATCHED and not latched_before[i]]
        for i in tripped:
            if self.origin is None:
                self.origin = i
            other = 1 - i
            if legs[other].state not in LATCHED:
                cause = legs[i].sup_fault
                legs[other].join_stop(f"the {self.names[i]} leg stopped ({cause.slug}: "
                                      f"{legs[i].fault_message})")
        noted = tuple(leg.fault_message for leg in legs)
        if self.note is not None and any(
                a is not b for a, b in zip(noted, self._noted, strict=True)):
            self._noted = noted
            self.note.publish(self.fault_message)
        for leg in legs:
            leg._act(wall, lateness)
        if self.origin is not None and all(leg.state not in LATCHED for leg in legs):
            self.origin = None  # acknowledged
        # Both legs wrote the status block; say what is true of the pair.
        st = self.status
        st[TORQUE_ON] = 1 if self.torque_on else 0
        st[STATE] = self.state.code
        st[FAULT] = int(self.sup_fault)

    def _share_lead_in(self) -> None:
        """Both legs just started: each gets the longer of their lead-ins (module
        docstring), before either acts."""
        lead_in = max(leg.trajectory.lead_in for leg in self.legs)
        for leg in self.legs:
            tr = leg.trajectory
            if tr.lead_in != lead_in:
                leg.trajectory = SessionTrajectory(tr.routine, tr.start_pose, tr.rest_pose,
                                                   lead_in, tr.lead_out)

    def _refuse_start(self, command: Command) -> bool:
        """Both legs start, or neither: a start one leg would refuse is refused for both."""
        if command is not Command.START or not all(
                leg.state is SessionState.IDLE for leg in self.legs):
            return False
        reasons = [f"{name}: {r}" for name, leg in zip(self.names, self.legs, strict=True)
                   if (r := leg._start_refusal())]
        if reasons:
            self.extra_refusals.append((command, "; ".join(reasons)))
            if self.refusal_log is not None:
                self.refusal_log.add(command.value, "; ".join(reasons), self.k)
            return True
        return False

    def _leg_refused(self, name: str, command: Command, reason: str) -> None:
        self._refused_now.append((name, command, reason))

    def _log_leg_refusals(self) -> None:
        """This period's refusals by the legs: one line where both legs gave the same
        reason for the same command (a pause while idle), the leg named where they differ."""
        seen = self._refused_now
        self._refused_now = []
        if self.refusal_log is None:
            return
        for command in dict.fromkeys(c for _, c, _ in seen):
            reasons = [(n, r) for n, c, r in seen if c is command]
            if len(reasons) == len(self.legs) and len({r for _, r in reasons}) == 1:
                self.refusal_log.add(command.value, reasons[0][1], self.k)
            else:
                self.refusal_log.add(command.value,
                                     "; ".join(f"{n}: {r}" for n, r in reasons), self.k)


__all__ = ["LEG_NAMES", "BilateralLoop"]
