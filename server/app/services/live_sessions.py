"""Sessions running through the real-time runtime, owned by the server while they run.

Each :class:`LiveSession` holds the service layer's :class:`~exocore.service.RuntimeSession`
(the loop in its own process, with its watchdog: the same one the CLI runs) and one drain
thread that

* polls it every few milliseconds; its hooks take each change of state or fault and every
  drained sample,
* writes the samples to SQLite in chunks of about one second, and everything it holds
  every half ``flush_seconds`` of wall time: a recorded sample is committed within
  ``flush_seconds`` even when the drain's turn and the commit (an fsync on a busy disk) take
  up to half of it, so a killed server loses at most that much (measured:
  ``exoconsole bench crash``),
* sends decimated samples, state changes and faults to every WebSocket viewer,
* records state changes and faults as events, and the session's status, fault, fault
  message and stop category in its row, each the moment it changes (not only when the loop
  exits: a server killed after a fault must leave the fault written), and the loop's
  outcome and its health (:mod:`exocore.service.loop_health`) when it exits.

Each chunk's write also moves the session's ``last_sample_at`` (the Unix time of its newest
stored sample): a session a killed server left running is ended there at the next start.

Heartbeats: a real-time session needs the client's heartbeat (the browser page or the
script sends it; the server forwards each one to the loop), so a closed tab or a dead
script stops the leg. At the fast pace nothing is attached to a patient, the loop does not
require one, and the drain thread sends them itself.

If the server process dies, the loop sees its command pipe close and makes itself safe
(the runtime's ``host_lost``); the next start marks the session ``interrupted``. When the
server ends a session itself (Stop, unattended, shutdown) it says so first
(:meth:`SessionProcess.release`): a loop that never started moving then ends ``stopped``.

What a page needs after a stop comes with it: the session's snapshot (the state message)
has the present fault with the session time it latched at and its joint, each leg's newest
stop phase and torque, the routine's progress (:class:`RoutineProgress`) and, per command,
why the loop would refuse it now (exocore's own ``apply_command``); a command the loop would
refuse is answered with its reason, recorded (``command_refused``) and told to the viewers as
it happens, and one it refuses by its own checks (a start's leg moving or out of range, the
device not homed) is told as the loop publishes it (SessionProcess.refusals). One page
controls a session (:meth:`LiveSession.claim`): its heartbeats and commands carry its own id,
another page's are refused until it takes over; E-STOP is taken from any page.

Unattended sessions end. A latched (faulted, e-stopped) or idle real-time session keeps its
1 kHz loop running, at real-time priority on a CPU of its own, until it is acknowledged or
stopped: that is how a therapist can acknowledge an e-stop and carry on. One left behind
(the page closed, or the therapist went on to the next patient) held that CPU for as long as
the server ran, and the next session's loop shared the machine with it (on 2 cores its
checks slowed 5-10×: the e-stopped session of one e2e test under the next). So once nothing
moves and no client has sent a heartbeat or a command for ``unattended_end_s`` (setting
``EXO_UNATTENDED_END_S``, default 120 s), the session ends as Stop would end it, with an
``unattended`` event saying so; its status (``estopped``, ``faulted``, ``stopped`` for an
idle one) and its recording are kept as they are.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.models.device import DeviceSpec
from exocore.routines.acl import PAPER_CYCLE
from exocore.routines.spliced import cycle_length
from exocore.runtime.channels import FAULT_JOINT
from exocore.runtime.loop import START_MAX_SPEED, START_TOLERANCE, LoopParts
from exocore.runtime.process import SessionProcess
from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts
from exocore.runtime.states import STATES, Command, Fault, SessionState, apply_command
from exocore.runtime.stop_sequence import STOP_HOLD, STOP_RELEASE
from exocore.service import LoopChange, RuntimeSession, leg_names, split_legs
from exocore.service.routine_adjustment import adjusted_config, changed_settings, routine_change
from exocore.session import ROUTINE_DEVICES
from exocore.session.config import CYCLE_RANGE, GAIT_PERIOD
from exocore.validation import ConfigError
from server.app.services import recordings
from server.app.services.session_preview import preview
from server.storage import SAMPLE_CODEC, Storage, encode_chunk
from server.storage.sessions import KEEP, Keep

logger = logging.getLogger(__name__)

#: [s] how often the drain thread looks at the ring (sets the live view's latency floor).
DRAIN_INTERVAL = 0.004
#: [s] the live samples of a leg go out at most this often, in one message (still every
#: sample decimated to ``live_rate_hz``). Why: one message per drain was ~250 a second per
#: leg, each parsed and handled on the viewer page's main thread, and with both legs that
#: backlog could hold the state message behind it, so that a bilateral E-STOP showed more
#: than 1 s after the loop had stopped. 20 ms adds at most that to a sample's way to the
#: viewer (bench api's target is p99 < 50 ms).
LIVE_BATCH = 0.02
#: [s] the drain thread's own heartbeat at the fast pace.
FAST_HEARTBEAT = 0.2
#: Queued messages per viewer; a viewer that falls this far behind loses samples, not us.
VIEWER_QUEUE = 256
LATCHED = frozenset({SessionState.FAULTED, SessionState.ESTOPPED})
IDLE_OR_LATCHED = LATCHED | {SessionState.IDLE}


#: [s] a controlling page unheard of (no heartbeat, no command) this long has let go:
#: another page takes control without "Take over" (the loop has stopped the leg by then:
#: its heartbeat timeout is 1 s).
CONTROLLER_LAPSE_S = 3.0
#: [s] after a take-over, the page taken over from may still keep the loop alive for this
#: long, until the new page's first heartbeat: a new page's heartbeat worker takes a moment
#: to start, and a gap of the loop's heartbeat limit (1 s) would stop the leg.
HANDOVER_S = 2.0
#: [s] after a command was forwarded, the drained state may not show it yet: no refusal is
#: predicted from that state for this long (the command goes to the loop, which decides).
COMMAND_SETTLE_S = 0.15
#: Commands whose refusal the server predicts from the loop's state (exocore's own
#: apply_command) and reports; E-STOP is never refused, Stop is the router's.
PREDICTED = (Command.START, Command.PAUSE, Command.RESUME, Command.ACKNOWLEDGE)
_STATE_CODE = {state: code for code, state in enumerate(STATES)}


class SessionEndedError(RuntimeError):
    """A command for a session whose loop has ended (the API answers 409)."""


class CommandRefusedError(SessionEndedError):
    """A command the loop refuses in its present state, with the loop's own reason. A
    :class:`SessionEndedError` so that every caller that answers an ended session with 409
    (the command routes) answers this with 409 and its reason too."""


class NotControllerError(SessionEndedError):
    """A command or a heartbeat from a page that does not control the session (409)."""


@dataclass
class RoutineProgress:
    """How far the routine has got, as a therapist counts it: repetition (ACL, a custom
    routine) or cycle (gait) *i* of *n*, and the routine's time left.

    Counted from the loop's own samples: the periods spent ``running`` (the routine itself,
    not the lead-in or out), so it stands still while paused and after any stop, and a new
    start after an acknowledgement counts from 0 again (the loop starts the routine afresh).
    The pause ramp lets the reference run on for half ``pause_ramp`` after a pause and lose
    as much on the resume: the count is that much behind while paused and even after."""

    unit: str  # "repetition" or "cycle"
    count: int
    cycle_s: float  # [s] one repetition or cycle (the latest change's)
    routine_s: float  # [s] the whole routine
    done_s: float = 0.0  # [s] of the routine run so far
    #: The therapist's changes: (first cycle changed, 0-based; its start [s] of routine
    #: time; its cycle [s]), oldest first. A cycle before the first is ``first_cycle_s``.
    changes: list[tuple[int, float, float]] = field(default_factory=list)
    first_cycle_s: float = math.nan
    #: [s] the routine's length whole with the latest settings (what a restart runs)
    whole_s: float = math.nan

    def __post_init__(self) -> None:
        if math.isnan(self.first_cycle_s):
            self.first_cycle_s = self.cycle_s
        if math.isnan(self.whole_s):
            self.whole_s = self.routine_s

    def cycles_done(self, done_s: float) -> float:
        """Cycles (fractional) done at ``done_s`` of routine time."""
        for first, at, cycle in reversed(self.changes):
            if done_s >= at:
                return first + (done_s - at) / cycle
        return done_s / self.first_cycle_s

    def cycle_starts_at(self, k: int) -> float:
        """[s] the routine time cycle ``k`` (0-based) starts at."""
        for first, at, cycle in reversed(self.changes):
            if k >= first:
                return at + (k - first) * cycle
        return k * self.first_cycle_s

    def next_cycle(self) -> int:
        """The cycle a change sent now applies from (0-based): the first, before the
        routine has begun; else the one after the cycle running."""
        if self.done_s <= 0.0:
            return 0
        return int(self.cycles_done(self.done_s) + 1e-9) + 1

    def change(self, first: int, cycle_s: float, whole_s: float) -> None:
        """Cycles ``first`` on take ``cycle_s`` each; ``whole_s``: the routine whole with
        the new settings (its cycles planned, each ``cycle_s``)."""
        at = self.cycle_starts_at(first)
        self.changes = [c for c in self.changes if c[0] < first] + [(first, at, cycle_s)]
        self.routine_s = at + whole_s - first * cycle_s
        self.cycle_s, self.whole_s = cycle_s, whole_s
        # the cycles the routine now holds: those before the change, then the rest at the
        # new length (a last, partial one counted, as at the start: "cycle k of n")
        self.count = first + _cycles_in(self.routine_s - at, cycle_s)

    def restart(self) -> None:
        """A start: the loop runs the routine from its start with the latest settings."""
        self.done_s = 0.0
        self.changes = []
        self.first_cycle_s, self.routine_s = self.cycle_s, self.whole_s
        self.count = _cycles_in(self.whole_s, self.cycle_s)

    @classmethod
    def of(cls, config: RuntimeConfig, routine_s: float) -> RoutineProgress:
        sess = config.session
        if sess.routine_table is not None:  # a custom routine, of one leg or of both
            count = sess.repetitions
            return cls("repetition", count, routine_s / count, routine_s)
        cycle = sess.cycle_duration or (PAPER_CYCLE if sess.routine == "acl" else GAIT_PERIOD)
        return cls("cycle" if sess.routine == "gait" else "repetition",
                   _cycles_in(routine_s, cycle), cycle, routine_s)

    def feed(self, states: np.ndarray, dt: float) -> None:
        running = int(np.count_nonzero(states == _STATE_CODE[SessionState.RUNNING]))
        self.done_s = min(self.routine_s, self.done_s + running * dt)

    def document(self) -> dict[str, Any]:
        index = min(self.count, int(self.cycles_done(self.done_s) + 1e-9) + 1)
        return {"unit": self.unit, "index": index, "count": self.count,
                "done_s": round(self.done_s, 3), "routine_s": round(self.routine_s, 3),
                "left_s": round(max(0.0, self.routine_s - self.done_s), 3)}


def _cycles_in(seconds: float, cycle_s: float) -> int:
    """Cycles of ``cycle_s`` in ``seconds`` of routine, a last partial one counted (≥ 1)."""
    return max(1, math.ceil(seconds / cycle_s - 1e-9))


def _violation_key(v: dict[str, Any]) -> tuple[Any, ...]:
    return (v.get("source"), v.get("leg"), v.get("joint"), v.get("limit"), v.get("kind"))


def routine_settings_now(config: RuntimeConfig) -> dict[str, Any] | None:
    """The settings a therapist may change now and their values as the loop runs them
    (SI; None for a custom routine, which has none)."""
    sess = config.session
    if sess.routine_table is not None:
        return None
    cycle = sess.cycle_duration or (PAPER_CYCLE if sess.routine == "acl" else GAIT_PERIOD)
    out: dict[str, Any] = {"cycle_duration": cycle,
                           "cycle_range": list(CYCLE_RANGE[sess.routine])}
    if sess.routine == "acl":
        out["rom_scale"] = list(sess.rom_scale)
    else:
        out["amplitude"] = sess.amplitude
    return out


def start_refusal_words(last: dict[str, np.ndarray], parts: dict[str, LoopParts],
                        device: DeviceSpec) -> str:
    """Why the loop refused a start, read from each leg's newest sample with the loop's own
    rules (ControlLoop._start_refusal: the leg still, each joint within its range of motion
    plus START_TOLERANCE), in clinical degrees: the loop says why in model coordinates,
    which a therapist does not read."""
    for leg, sample in last.items():
        speed = float(np.max(np.abs(sample["qd"])))
        if speed > START_MAX_SPEED:
            return (f"the {leg} leg is moving ({speed:.2f} rad/s): wait until it is still, "
                    "then start")
        lim = parts[leg].limits
        q = np.asarray(sample["q"], dtype=float)
        for j, joint in enumerate(device.joint_names):
            if lim.rom_low[j] - START_TOLERANCE <= q[j] <= lim.rom_high[j] + START_TOLERANCE:
                continue
            shown = recordings.clinical_degrees(device, q)[j]
            ends = sorted(recordings.clinical_degrees(device, np.array(
                [[lim.rom_low[0], lim.rom_low[1]], [lim.rom_high[0], lim.rom_high[1]]]))[:, j])
            return (f"the {leg} {joint} is at {shown:.0f}°, more than "
                    f"{math.degrees(START_TOLERANCE):.0f}° outside its range of motion "
                    f"({ends[0]:.0f}° to {ends[1]:.0f}°): move the leg into range, then start")
    return ("the loop did not start (the device may need homing); the session's record "
            "gives the loop's reason when it ends")


@dataclass(eq=False)
class Viewer:
    """One viewer's outbox. Samples queue up to VIEWER_QUEUE and are dropped beyond it (a
    slow viewer loses samples, not us); state changes, alarms and the end are never dropped
    and overtake the samples waiting: a page that fell behind on samples must still show
    ``estopped`` (or a fault) as soon as it reads its socket, not after the backlog — once
    a state message was dropped, the page showed the old state for good."""

    loop: asyncio.AbstractEventLoop
    queue: asyncio.PriorityQueue[tuple[int, int, dict[str, Any]]] = field(
        default_factory=asyncio.PriorityQueue)
    dropped: int = 0
    _seq: int = 0
    _samples: int = 0

    def offer(self, message: dict[str, Any]) -> None:
        """Called on the viewer's event loop (scheduled from the drain thread)."""
        is_samples = message.get("type") == "samples"
        if is_samples and self._samples >= VIEWER_QUEUE:
            self.dropped += 1
            return
        self._seq += 1
        self._samples += is_samples
        self.queue.put_nowait((1 if is_samples else 0, self._seq, message))

    async def get(self) -> dict[str, Any]:
        """The next message: state, alarms and the end first, then samples in order."""
        _, _, message = await self.queue.get()
        if message.get("type") == "samples":
            self._samples -= 1
        return message


class LiveSession:
    def __init__(self, session_id: int, config: RuntimeConfig, leg: str, storage: Storage,
                 flush_seconds: float, live_rate_hz: float,
                 on_end: Callable[[LiveSession], None],
                 unattended_end_s: float = 120.0) -> None:
        self.session_id = session_id
        self.config = config
        self.leg = leg
        self.legs = leg_names(leg)
        self.storage = storage
        self.flush_seconds = flush_seconds
        # See the module docstring: half the bound for the cadence, half for the write.
        self.flush_every = flush_seconds / 2.0
        # The core's one drain: its hooks record and broadcast what each poll drains. The
        # client's heartbeats are forwarded at the real-time pace; at the fast pace nothing
        # is attached to a patient and the drain keeps one itself.
        self.runtime = RuntimeSession(
            config, heartbeat_every=FAST_HEARTBEAT if config.pace == "fast" else None,
            keep=False, on_change=self._on_change, on_samples=self._on_samples)
        self._pending: dict[str, list[np.ndarray]] = {leg: [] for leg in self.legs}
        self._live_parts: dict[str, list[np.ndarray]] = {leg: [] for leg in self.legs}
        rate = 1.0 / config.session.dt
        self.chunk_samples = max(1, round(rate))  # about one second per chunk
        self.live_every = max(1, round(rate / live_rate_hz))
        self.device = ROUTINE_DEVICES[config.session.routine]
        self._on_end = on_end
        self._viewers: set[Viewer] = set()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self.state: SessionState = SessionState.IDLE
        self.fault: Fault = Fault.NONE
        self.samples_recorded = 0
        self.last_t = 0.0
        self.ended = threading.Event()
        self.final_status: str | None = None
        self._seq: dict[str, int] = {}
        self._last_write: Any = None  # the newest queued chunk write (awaited at the end)
        self._started_sent = False
        # What the session's row says so far (written as it changes, see _watch_state).
        self._stop = recordings.StopCategory()
        self._message = ""
        self._row_fault: str | None = None
        self.unattended_end_s = unattended_end_s
        self._attended_at = time.monotonic()  # the last client heartbeat or command
        # The loop's parts per leg (their limits word a refused start) and the routine's
        # progress, as a therapist counts it.
        leg_parts, plan = build_leg_parts(config)
        self.parts = dict(zip(self.legs, leg_parts, strict=False))
        self.progress = RoutineProgress.of(config, plan.legs[0].trajectory.routine.duration)
        # Each leg's newest sample; the time the session's present fault latched, and its
        # joint (None: none, or not a joint's).
        self._last: dict[str, np.ndarray] = {}
        self.fault_t: float | None = None
        self.fault_joint: str | None = None
        # The page that controls the session (see claim) and when it was last heard of.
        self._controller: str | None = None
        self._controller_seen = 0.0
        # The page a take-over took control from, whose heartbeats still count until the new
        # page beats or HANDOVER_S has passed (see claim).
        self._handing_over: str | None = None
        self._handover_until = 0.0
        # A forwarded command whose effect the loop's state has not shown yet: (command,
        # session time it was sent at, each leg's newest sample then).
        self._awaiting: tuple[Command, float, dict[str, np.ndarray]] | None = None
        self._forwarded_at = -1e300
        # The routine's settings as they run now (the therapist's changes applied; the
        # session's record keeps those it started with), and what the latest change
        # replaced, restored if the loop refuses it.
        self.current_config = config
        self._adjusting = threading.Lock()
        self._undo_adjust: tuple[RuntimeConfig, RoutineProgress] | None = None
        self._preview_now: tuple[RuntimeConfig, dict[str, Any]] | None = None

    @property
    def process(self) -> SessionProcess:
        """The loop's process (once started)."""
        return self.runtime.process

    # -- life -------------------------------------------------------------------------------
    def start(self) -> None:
        """Spawn the loop and wait until it runs (seconds: a fresh interpreter)."""
        self.runtime.start()
        self._thread = threading.Thread(target=self._drain, name=f"drain-{self.session_id}",
                                        daemon=True)
        self._thread.start()

    def has_ended(self) -> bool:
        """The loop takes no more commands: it has exited, or the session is being closed
        (its command pipe is, or is about to be, gone)."""
        return (self.ended.is_set() or self._closing.is_set()
                or (self._thread is not None and not self.process.alive()))

    def _check_running(self) -> None:
        if self.has_ended():
            status = self.final_status or "ending"
            raise SessionEndedError(f"session {self.session_id} has ended (status {status}); "
                                    "its loop takes no more commands")

    def command(self, command: Command, page: str | None = None) -> None:
        """Forward ``command`` to the loop; :class:`SessionEndedError` once it has ended,
        :class:`NotControllerError` from a page that does not control the session (E-STOP
        excepted: any page may stop the leg), :class:`CommandRefusedError` (recorded, and
        told to the viewers) when the loop would refuse it in its present state."""
        self._check_running()
        if command is not Command.ESTOP:
            self.check_control(page, beat=command is Command.HEARTBEAT)
        self._attended_at = now = time.monotonic()
        if command in PREDICTED and now - self._forwarded_at >= COMMAND_SETTLE_S:
            reason = self.refusal(command)
            if reason:
                self._refused(command, reason)
                raise CommandRefusedError(f"{command.value} refused: {reason}")
        if command is Command.START and not self._started_sent:
            self._started_sent = True
            self.storage.sessions.mark_started(self.session_id, time.time())
        try:
            self.runtime.send(command)
        except (BrokenPipeError, OSError) as exc:  # it ended between the check and the send
            raise SessionEndedError(f"session {self.session_id} has ended: {exc}") from None
        if command in PREDICTED:
            self._forwarded_at = now
            self._awaiting = (command, self.last_t, dict(self._last))

    def adjust(self, changes: dict[str, Any], page: str | None = None) -> dict[str, Any]:
        """Change the routine's settings from the next cycle on (see
        :mod:`exocore.service.routine_adjustment`): checked by name and range, then the
        whole session with them previewed as a new one would be, then sent; the event's
        detail is returned. ``ConfigError`` (naming the setting) for a refused setting or a
        failed preview; :class:`CommandRefusedError` when the loop's state takes no change;
        :class:`SessionEndedError`, :class:`NotControllerError` as for a command. A change
        the loop itself refuses (its cycle had begun) is undone here when the refusal comes
        (``_watch_refusal``)."""
        self._check_running()
        self.check_control(page)
        self._attended_at = time.monotonic()
        reason = self.refusal(Command.ADJUST)
        if reason:
            self._refused(Command.ADJUST, reason)
            raise CommandRefusedError(f"adjust refused: {reason}")
        with self._adjusting:
            before = self.current_config
            after = adjusted_config(before, changes)  # ConfigError naming the setting
            new_violations = self._new_violations(before, after)
            if new_violations:
                words = "; ".join(v["message"] for v in new_violations)
                raise ConfigError(next(iter(changes)), f"the session with this change does "
                                                       f"not pass its preview: {words}")
            first = self.progress.next_cycle()
            change = routine_change(after, first)
            try:
                self.runtime.send_change(change)
            except (BrokenPipeError, OSError) as exc:
                raise SessionEndedError(f"session {self.session_id} has ended: {exc}") from None
            self._undo_adjust = (before, copy.deepcopy(self.progress))
            self.current_config = after
            whole = change.routines[0].duration
            cycle = cycle_length(change.routines[0]) or whole / self.progress.count
            self.progress.change(first, cycle, whole)
        detail = {"from_cycle": first + 1, "unit": self.progress.unit,
                  "settings": changed_settings(before, after),
                  "routine_s": round(self.progress.routine_s, 3)}
        self.storage.events.add(self.session_id, "adjusted", detail, t=self.last_t,
                                wait=False)
        self._broadcast({"type": "adjusted", **detail, "t": self.last_t,
                         "progress": self.progress.document()})
        return detail

    def _new_violations(self, before: RuntimeConfig, after: RuntimeConfig
                        ) -> list[dict[str, Any]]:
        """The preview's violations of the session with the change that the session as it
        runs does not have (each limit of each joint): a change may not break a limit the
        running session keeps; one it already breaks (a simulated session started without
        a passing preview) is not the change's doing."""
        if self._preview_now is None or self._preview_now[0] is not before:
            self._preview_now = (before, preview(before))
        known = {_violation_key(v) for v in self._preview_now[1]["violations"]}
        checked = preview(after)
        self._preview_now = (after, checked)
        return [v for v in checked["violations"] if _violation_key(v) not in known]

    def heartbeat(self, page: str | None = None) -> None:
        """A client's heartbeat, forwarded; :class:`SessionEndedError` once it has ended,
        :class:`NotControllerError` from a page that does not control the session."""
        self.command(Command.HEARTBEAT, page)

    # -- the controlling page ---------------------------------------------------------------
    # One page controls a session (sends its heartbeat and its commands); others watch. A
    # page says who it is with an id of its own (one per loaded page, never stored); a
    # request without one is a script's, which no page check concerns.
    def claim(self, page: str, take_over: bool = False) -> bool:
        """Make ``page`` the controlling page: when none is, it already is, the one that
        was has not been heard of for CONTROLLER_LAPSE_S, or ``take_over``. True when it
        took control from another page that was still there; :class:`NotControllerError`
        otherwise."""
        with self._lock:
            now = time.monotonic()
            holder = self._controller
            present = holder is not None and holder != page \
                and now - self._controller_seen < CONTROLLER_LAPSE_S
            if present and not take_over:
                raise NotControllerError(
                    f"session {self.session_id} is controlled from another page, heard from "
                    f"{now - self._controller_seen:.1f} s ago; watch it, or take over")
            if present:
                self._handing_over, self._handover_until = holder, now + HANDOVER_S
            self._controller, self._controller_seen = page, now
            return present

    def release_control(self, page: str) -> None:
        """``page`` lets go (it is being closed or left); another page may then claim."""
        with self._lock:
            if self._controller == page:
                self._controller = None

    def check_control(self, page: str | None, beat: bool = False) -> None:
        """A page's heartbeat (``beat``) or command: the first page heard of takes control.
        The heartbeat of a page just taken over from still counts until the new page beats
        (HANDOVER_S at most); its commands do not."""
        if page is None:
            return
        with self._lock:
            if beat and page == self._handing_over and time.monotonic() < self._handover_until:
                return
        try:
            self.claim(page)
        except NotControllerError:
            raise NotControllerError(f"session {self.session_id} is controlled from another "
                                     "page; a page that does not control it only watches it "
                                     "and must take over to control it") from None
        if beat:
            with self._lock:
                self._handing_over = None  # the controlling page beats: the hand-over is done

    def controlled(self) -> bool:
        """Whether a page controls the session now."""
        with self._lock:
            return self._controller is not None and \
                time.monotonic() - self._controller_seen < CONTROLLER_LAPSE_S

    # -- refusals ---------------------------------------------------------------------------
    def _stopping(self) -> str:
        """The phase of a controlled stop still driving a leg ("" once torque is off), from
        each leg's newest sample, in the loop's words (StopSequence.driving)."""
        phases = {int(sample["stop_phase"]) for sample in self._last.values()}
        if STOP_HOLD in phases:
            return "braking and holding the leg"
        if STOP_RELEASE in phases:
            return "releasing the leg (hold torque ramping down)"
        return ""

    def refusal(self, command: Command) -> str:
        """Why the loop would refuse ``command`` now ("" when it would take it): exocore's
        own state machine on the loop's state and latest stop phase. (The loop's further
        checks — the e-stop input still pressed, a start's leg moving or out of range —
        show as a refusal after it: see _watch_refusal.)"""
        tr = apply_command(self._loop_state(), command, stopping=self._stopping())
        return "" if tr.accepted else tr.reason

    def _loop_state(self) -> SessionState:
        """The loop's state this period (its status block: ahead of the drained samples,
        which a loaded machine's drain can hold back for many periods)."""
        with contextlib.suppress(Exception):
            return self.process.state
        return self.state

    @property
    def loop_state(self) -> SessionState:
        """The loop's own state now (its status block), ahead of :attr:`state`, which
        follows the drained samples: what a command's answer says."""
        return self._loop_state()

    def _refused(self, command: Command, reason: str) -> None:
        """A refusal recorded and told to the viewers, as it happens."""
        self.storage.events.add(self.session_id, "command_refused",
                                {"command": command.value, "reason": reason}, t=self.last_t,
                                wait=False)
        self._broadcast({"type": "refused", "command": command.value, "reason": reason,
                         "t": self.last_t})

    def _watch_refusal(self) -> None:
        """The loop's refusals as it published them (called per drained batch), each
        recorded and told to the viewers in the loop's own words — a refused start's
        position or speed in clinical degrees, from the leg's sample when the start was sent
        (the loop words them in model coordinates)."""
        for name, reason, _period in self.runtime.new_refusals():
            command = Command(name)
            words = reason
            awaiting = self._awaiting
            if command is Command.START and "homed" not in reason and awaiting is not None \
                    and awaiting[0] is Command.START:
                clinical = start_refusal_words(awaiting[2], self.parts, self.device)
                if clinical and "homing" not in clinical:
                    words = clinical
            if awaiting is not None and awaiting[0] is command:
                self._awaiting = None
            if command is Command.ADJUST and self._undo_adjust is not None:
                self.current_config, self.progress = self._undo_adjust
                self._undo_adjust = None
            self._refused(command, words)

    def _own_heartbeat(self) -> None:
        """The drain thread's heartbeat at the fast pace (an ended loop needs none)."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self.runtime.heartbeat()

    def close(self, timeout: float = 10.0) -> None:
        """End the session safely: stop it if it moves, else drop the loop's host (it makes
        itself safe and exits), then wait for the recording to be complete."""
        if not self.process.alive():
            self.ended.wait(timeout)
            return
        if self.state not in IDLE_OR_LATCHED:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.process.send(Command.STOP)
            deadline = time.monotonic() + timeout / 2
            while self.process.alive() and time.monotonic() < deadline:
                self._own_heartbeat()
                time.sleep(0.05)
        self._closing.set()
        self.ended.wait(timeout)

    def snapshot(self) -> dict[str, Any]:
        """The session now. Besides the state: the present fault with the session time it
        latched at (``fault_t``) and its joint, the loop's message, the stop phase and
        torque of each leg's newest sample, the routine's progress, whether a page controls
        it, and for each command a page offers why the loop would refuse it now ("" when
        it would take it: ``refusals``)."""
        last = self._last
        return {"state": self.state.value, "fault": self.fault.name.lower(),
                "t": self.last_t, "samples_recorded": self.samples_recorded,
                "viewers": len(self._viewers), "rate_hz": self.process.rate_hz,
                "loop_pid": self.process.pid, "heartbeat_required":
                    self.config.pace == "realtime", "leg": self.leg,
                "fault_t": self.fault_t, "fault_joint": self.fault_joint,
                "message": self._message or None,
                "stop_phase": {leg: int(x["stop_phase"]) for leg, x in last.items()},
                "torque_on": {leg: bool(x["torque_on"]) for leg, x in last.items()},
                "progress": self.progress.document(), "controlled": self.controlled(),
                "refusals": {c.value: self.refusal(c) for c in (*PREDICTED, Command.ADJUST)},
                "settings": routine_settings_now(self.current_config)}

    # -- viewers ----------------------------------------------------------------------------
    def add_viewer(self, loop: asyncio.AbstractEventLoop) -> Viewer:
        viewer = Viewer(loop)
        with self._lock:
            self._viewers.add(viewer)
        viewer.offer({"type": "state", **self.snapshot()})
        return viewer

    def remove_viewer(self, viewer: Viewer) -> None:
        with self._lock:
            self._viewers.discard(viewer)

    def _broadcast(self, message: dict[str, Any]) -> None:
        with self._lock:
            viewers = list(self._viewers)
        for v in viewers:
            with contextlib.suppress(RuntimeError):  # its event loop has closed
                v.loop.call_soon_threadsafe(v.offer, message)

    # -- the drain thread -------------------------------------------------------------------
    def _flush(self, leg: str, arr: np.ndarray) -> list[Any]:
        """Queue ``arr`` as chunks on the writer; the writes' futures (not awaited here)."""
        writes = []
        realtime = self.config.pace == "realtime"
        for start in range(0, arr.size, self.chunk_samples):
            chunk = arr[start:start + self.chunk_samples]
            seq = self._seq.get(leg, 0)
            # The newest sample's Unix time: at the real-time pace its ``wall`` is the
            # loop's perf_counter (CLOCK_MONOTONIC, shared by every process here), mapped by
            # this process's offset; a fast-pace wall is simulated time, so now it is.
            now = time.time()
            at = now - time.perf_counter() + float(chunk["wall"][-1]) if realtime else now
            writes.append(self.storage.samples.add_chunk(
                self.session_id, leg, seq, float(chunk["t"][0]), float(chunk["t"][-1]),
                int(chunk.size), SAMPLE_CODEC, encode_chunk(chunk), last_sample_at=min(at, now)))
            self._seq[leg] = seq + 1
        if writes:
            self._last_write = writes[-1]  # one writer thread, in order: the newest suffices
        return writes

    def _live(self, leg: str, picked: np.ndarray) -> None:
        if not picked.size:
            return
        self._broadcast({
            "type": "samples", "leg": leg, "t": picked["t"].tolist(),
            "wall": picked["wall"].tolist(), "state": picked["state"].tolist(),
            "q_deg": recordings.clinical_degrees(self.device, picked["q"]).tolist(),
            "q_ref_deg": recordings.clinical_degrees(self.device, picked["q_ref"]).tolist(),
            "tau": picked["tau"].tolist(), "lateness": picked["lateness"].tolist(),
            "stop_phase": picked["stop_phase"].tolist(),
            "torque_on": picked["torque_on"].astype(bool).tolist(),
            "progress": self.progress.document(),
        })

    def _on_change(self, change: LoopChange) -> None:
        """The state or the session's fault moved (the runtime's hook, before the samples
        that carry it): the row's status and fault, a ``fault`` / ``state`` event and the
        viewers' alarm and state, at once. Queued on the writer (never awaited here), in
        order with the chunks."""
        t = change.t
        self.last_t = t
        self._awaiting = None  # the state moved: whatever was sent had its effect
        if change.state_changed and change.previous_state is SessionState.IDLE \
                and change.state not in LATCHED:
            self.progress.restart()  # a start: the loop runs the routine from its start
        if change.new_fault:
            self.fault_t, self.fault_joint = t, self._fault_joint()
            detail = {"fault": change.fault.name.lower(), "joint": self.fault_joint}
            self.storage.events.add(self.session_id, "fault", detail, t=t, wait=False)
            self._broadcast({"type": "alarm", **detail, "t": t})
        elif change.fault is Fault.NONE:
            self.fault_t = self.fault_joint = None
        self.fault = change.fault
        # The row holds the session's current fault, as the loop's outcome will (None once
        # acknowledged); the events keep every one.
        row_fault = None if change.fault is Fault.NONE else change.fault.name.lower()
        new_fault: str | Keep | None = KEEP
        if row_fault != self._row_fault:
            self._row_fault = new_fault = row_fault
        new_status: str | Keep = KEEP
        if change.state_changed:
            self.state = change.state
            new_status = change.state.value
        if new_status is not KEEP or new_fault is not KEEP:
            self.storage.sessions.record_live_state(
                self.session_id, status=new_status, fault=new_fault, fault_message=KEEP,
                stop_category=KEEP)
        if new_status is not KEEP:
            self.storage.events.add(self.session_id, "state", {"state": change.state.value},
                                    t=t, wait=False)
            self._broadcast({"type": "state", **self.snapshot()})

    def _on_samples(self, arr: np.ndarray) -> None:
        """Every drained sample (the runtime's hook): the loop's fault message and the stop
        category into the row as they change, then into the chunks and the live batch."""
        self.last_t = float(arr["t"][-1])
        new_message = self._read_message()
        by_leg = split_legs(arr, self.legs)
        first = by_leg[self.legs[0]]
        if first.size:
            self.progress.feed(first["state"], self.config.session.dt)
        before = self._stop_and_torque()
        for leg, part in by_leg.items():
            if part.size:
                self._last[leg] = part[-1]
        # The stop category is the first leg's, as the end of the session reads it.
        category = self._stop.category
        new_category: str | Keep | None = KEEP
        if self._stop.feed(by_leg[self.legs[0]]) != category:
            new_category = self._stop.category
        if new_message is not KEEP or new_category is not KEEP:
            self.storage.sessions.record_live_state(
                self.session_id, status=KEEP, fault=KEEP, fault_message=new_message,
                stop_category=new_category)
        for leg, part in by_leg.items():
            if part.size:
                self._pending[leg].append(part)
                self._live_parts[leg].append(recordings.decimate(part, self.live_every))
        self.samples_recorded += arr.size // len(self.legs)
        self._watch_refusal()
        # What a page offers follows the stop's phase and the loop's message, not only the
        # state: Acknowledge once the torque is off, the stop said in the loop's words.
        if new_message is not KEEP or self._stop_and_torque() != before:
            self._broadcast({"type": "state", **self.snapshot()})

    def _stop_and_torque(self) -> tuple[tuple[int, bool], ...]:
        return tuple((int(x["stop_phase"]), bool(x["torque_on"])) for x in self._last.values())

    def _fault_joint(self) -> str | None:
        """The joint that tripped the present fault (the loop's status), else None."""
        with contextlib.suppress(Exception):
            joint = self.process.status[FAULT_JOINT]
            if 0 <= joint < len(self.device.joint_names):
                return str(self.device.joint_names[joint])
        return None

    def _read_message(self) -> str | Keep | None:
        """The loop's fault message when it changed, else KEEP (see MessageSlot)."""
        message = self.runtime.new_message()
        if message is None or message == self._message:
            return KEEP
        self._message = message
        return message or None

    def _drain(self) -> None:
        pending, live = self._pending, self._live_parts
        last_flush = last_live = time.monotonic()
        fast = self.config.pace == "fast"
        try:
            while True:
                alive = self.runtime.alive()
                if self._closing.is_set() and alive:
                    # Ended from here, on purpose: a loop that never moved ends ``stopped``;
                    # one that moves makes itself safe (host gone, a category-1 stop).
                    self.runtime.release()
                    self.process.close(timeout=10.0)
                    alive = False
                self.runtime.poll()  # the hooks take what it drains
                now = time.monotonic()
                if now - last_live >= LIVE_BATCH or not alive:
                    for leg, parts in live.items():
                        if parts:
                            self._live(leg, np.concatenate(parts) if len(parts) > 1
                                       else parts[0])
                            live[leg] = []
                    last_live = now
                due = now - last_flush >= self.flush_every
                for leg, parts in pending.items():
                    n = sum(p.size for p in parts)
                    if not n or (n < self.chunk_samples and not due):
                        continue
                    joined = np.concatenate(parts) if len(parts) > 1 else parts[0]
                    # Whole one-second chunks while they fill; everything once it is due.
                    cut = joined.size if due else (n // self.chunk_samples) * self.chunk_samples
                    self._flush(leg, joined[:cut])
                    rest = joined[cut:]
                    pending[leg] = [rest] if rest.size else []
                if due:
                    last_flush = now
                if not alive:
                    break
                if not fast and self._unattended(now):
                    self._end_unattended(now)
                time.sleep(DRAIN_INTERVAL)
            for leg, parts in pending.items():
                if parts:
                    self._flush(leg, np.concatenate(parts))
            # The session's end is read back from the database (stop category, skipped
            # periods, metrics): the last chunk must be written first, not merely queued
            # (the writer thread writes in order, so the newest write stands for them all).
            if self._last_write is not None:
                self._last_write.result(30.0)
        except Exception:  # the recording must end cleanly whatever happened
            logger.exception("session %d: the drain thread failed", self.session_id)
        finally:
            self._finish()

    def _unattended(self, now: float) -> bool:
        return (self.state in IDLE_OR_LATCHED and not self._closing.is_set()
                and now - self._attended_at >= self.unattended_end_s)

    def _end_unattended(self, now: float) -> None:
        """End a session nobody attends (see the module's docstring): as Stop does."""
        idle_for = now - self._attended_at
        logger.info("session %d: %s and unattended for %.0f s: ending it", self.session_id,
                    self.state.value, idle_for)
        self.storage.events.add(self.session_id, "unattended",
                                {"state": self.state.value, "unattended_s": round(idle_for, 1),
                                 "limit_s": self.unattended_end_s}, t=self.last_t, wait=False)
        self._closing.set()  # the next turn drops the loop's host: it makes itself safe

    def _finish(self) -> None:
        outcome = self.process.result(2.0)
        with contextlib.suppress(Exception):
            self.process.close(timeout=5.0)
        try:
            # This server's own running session, recorded by it: no request's clinic.
            samples = recordings.read_samples(self.storage.samples, self.session_id,
                                              clinic_id=None)
        except Exception:  # pragma: no cover - reported below as no samples
            logger.exception("session %d: could not read the recording back", self.session_id)
            samples = {}
        arr = samples.get(self.legs[0], np.zeros(0, dtype=SAMPLE_DTYPE))
        if outcome is None:
            status = "failed"
        elif outcome["state"] in ("idle", "lead_in", "running", "paused", "lead_out"):
            status = "stopped"  # the host let go of a loop that was not done
        else:
            status = str(outcome["state"])
        config = self.config.to_dict()
        try:
            metrics = recordings.session_metrics(config, samples)
        except Exception:
            logger.exception("session %d: metrics failed", self.session_id)
            metrics = None
        try:
            # From the outcome's own counts when the loop reported them; from the samples
            # alone (partial) when it did not (the loop process died without its report).
            health = recordings.loop_health_document(outcome, samples)
        except Exception:
            logger.exception("session %d: loop health failed", self.session_id)
            health = None
        fault = None if outcome is None else outcome.get("fault")
        self.final_status = status
        self.storage.sessions.end(
            self.session_id, status=status, ended_at=time.time(),
            fault=None if fault in (None, "none") else fault,
            fault_message=None if outcome is None else (outcome.get("message") or None),
            stop_category=recordings.stop_category(arr) if arr.size else None,
            skipped_periods=recordings.skipped_periods(arr), outcome=outcome, metrics=metrics,
            loop_health=health)
        self.storage.events.add(self.session_id, "ended", {"status": status,
                                                           "outcome": outcome or {}},
                                t=self.last_t)
        self.state = STATES[0] if outcome is None else SessionState(outcome["state"])
        self._broadcast({"type": "end", "status": status, "outcome": outcome,
                         "loop_health": health})
        self.ended.set()
        self._on_end(self)


class RunningSessions:
    """The sessions this server runs now, by session id."""

    def __init__(self, storage: Storage, max_running: int, flush_seconds: float,
                 live_rate_hz: float, unattended_end_s: float = 120.0) -> None:
        self.storage = storage
        self.unattended_end_s = unattended_end_s
        self.max_running = max_running
        self.flush_seconds = flush_seconds
        self.live_rate_hz = live_rate_hz
        self._live: dict[int, LiveSession] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            return len(self._live)

    def get(self, session_id: int) -> LiveSession | None:
        with self._lock:
            return self._live.get(session_id)

    def bridges_in_use(self) -> set[str]:
        """The runtime bridges (``RuntimeConfig.bridge``) the running sessions drive."""
        with self._lock:
            return {live.config.bridge for live in self._live.values()}

    def launch(self, session_id: int, config: RuntimeConfig, leg: str) -> LiveSession:
        """Spawn the session's loop (blocks until it is ready; raises if it cannot start)."""
        live = LiveSession(session_id, config, leg, self.storage, self.flush_seconds,
                           self.live_rate_hz, self._ended, self.unattended_end_s)
        with self._lock:
            if len(self._live) >= self.max_running:
                raise RuntimeError(f"{self.max_running} sessions are already running")
            self._live[session_id] = live
        try:
            live.start()
        except BaseException:
            with self._lock:
                self._live.pop(session_id, None)
            with contextlib.suppress(Exception):
                live.process.close(timeout=2.0)
            raise
        return live

    def _ended(self, live: LiveSession) -> None:
        with self._lock:
            self._live.pop(live.session_id, None)

    def shutdown(self, timeout: float = 15.0) -> None:
        """Stop every running session safely and wait for its recording to be complete."""
        with self._lock:
            running = list(self._live.values())
        threads = [threading.Thread(target=live.close, args=(timeout,)) for live in running]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout + 5.0)
