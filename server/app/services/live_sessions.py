"""Sessions running through the real-time runtime, owned by the server while they run.

Each :class:`LiveSession` holds the core's :class:`~exocore.runtime.process.SessionProcess`
(the loop in its own process, with its watchdog) and one drain thread that

* drains the lossless sample ring every few milliseconds,
* writes the samples to SQLite in chunks of about one second, and everything it holds
  every half ``flush_seconds`` of wall time: a recorded sample is committed within
  ``flush_seconds`` even when the drain's turn and the commit (an fsync on a busy disk) take
  up to half of it, so a killed server loses at most that much (measured:
  ``exoconsole bench crash``),
* sends decimated samples, state changes and faults to every WebSocket viewer,
* records state changes and faults as events, and the session's status, fault, fault
  message and stop category in its row, each the moment it changes (not only when the loop
  exits: a server killed after a fault must leave the fault written), and the loop's
  outcome when it exits.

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
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.runtime.process import SessionProcess
from exocore.runtime.samples import LEG_CODES, SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig
from exocore.runtime.states import STATES, Command, Fault, SessionState
from exocore.session import ROUTINE_DEVICES
from server.app.services import recordings
from server.storage import SAMPLE_CODEC, Store, encode_chunk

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


class SessionEndedError(RuntimeError):
    """A command for a session whose loop has ended (the API answers 409)."""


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


def session_fault(last: list[int]) -> Fault:
    """The session's fault from each leg's newest sample (``last``: their fault codes).

    In a bilateral session the leg that stopped itself carries its own fault and the other
    one ``other_leg``. Reading whichever leg's sample came last made the session's fault
    flip between the two every drain (a ``fault`` event each time) and hid the cause."""
    faults = [Fault(int(code)) for code in last]
    own = [f for f in faults if f not in (Fault.NONE, Fault.OTHER_LEG)]
    if own:
        return own[0]
    return Fault.OTHER_LEG if Fault.OTHER_LEG in faults else Fault.NONE


class LiveSession:
    def __init__(self, session_id: int, config: RuntimeConfig, leg: str, store: Store,
                 flush_seconds: float, live_rate_hz: float,
                 on_end: Callable[[LiveSession], None],
                 unattended_end_s: float = 120.0) -> None:
        self.session_id = session_id
        self.config = config
        self.leg = leg
        self.legs: tuple[str, ...] = ("left", "right") if leg == "both" else (leg,)
        self.store = store
        self.flush_seconds = flush_seconds
        # See the module docstring: half the bound for the cadence, half for the write.
        self.flush_every = flush_seconds / 2.0
        self.process = SessionProcess(config)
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
        self._message_version = 0
        self._row_fault: str | None = None
        self.unattended_end_s = unattended_end_s
        self._attended_at = time.monotonic()  # the last client heartbeat or command

    # -- life -------------------------------------------------------------------------------
    def start(self) -> None:
        """Spawn the loop and wait until it runs (seconds: a fresh interpreter)."""
        self.process.start()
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

    def command(self, command: Command) -> None:
        """Forward ``command`` to the loop; :class:`SessionEndedError` once it has ended."""
        self._check_running()
        self._attended_at = time.monotonic()
        if command is Command.START and not self._started_sent:
            self._started_sent = True
            self.store.update_session(self.session_id, started_at=time.time())
        try:
            self.process.send(command)
        except (BrokenPipeError, OSError) as exc:  # it ended between the check and the send
            raise SessionEndedError(f"session {self.session_id} has ended: {exc}") from None

    def heartbeat(self) -> None:
        """A client's heartbeat, forwarded; :class:`SessionEndedError` once it has ended."""
        self.command(Command.HEARTBEAT)

    def _own_heartbeat(self) -> None:
        """The drain thread's heartbeat at the fast pace (an ended loop needs none)."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self.process.heartbeat()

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
        return {"state": self.state.value, "fault": self.fault.name.lower(),
                "t": self.last_t, "samples_recorded": self.samples_recorded,
                "viewers": len(self._viewers), "rate_hz": self.process.rate_hz,
                "loop_pid": self.process.pid, "heartbeat_required":
                    self.config.pace == "realtime", "leg": self.leg}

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
    def split_legs(self, arr: np.ndarray) -> dict[str, np.ndarray]:
        """A drained batch by leg: a bilateral loop records both legs per period, told
        apart by the records' ``leg`` column (the core's ``LEG_CODES``)."""
        if len(self.legs) == 1 or "leg" not in (arr.dtype.names or ()):
            return {self.legs[0]: arr}
        return {leg: arr[arr["leg"] == LEG_CODES[leg]] for leg in self.legs}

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
            writes.append(self.store.add_chunk(self.session_id, leg, seq, float(chunk["t"][0]),
                                               float(chunk["t"][-1]), int(chunk.size),
                                               SAMPLE_CODEC, encode_chunk(chunk),
                                               last_sample_at=min(at, now)))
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
        })

    def _watch_state(self, arr: np.ndarray) -> None:
        """Record what changed in this drain, at once: the row's status, fault, fault
        message and stop category, and a ``fault`` / ``state`` event. Queued on the writer
        (never awaited here), in order with the chunks."""
        # A change within one drain (a few ms) is reported as the state it ended in.
        state = STATES[int(arr["state"][-1])]
        t = float(arr["t"][-1])
        # The newest sample of each leg (a bilateral loop writes both legs every period).
        fault = session_fault(arr["fault"][-len(self.legs):].tolist())
        row: dict[str, Any] = {}
        if fault is not Fault.NONE and fault is not self.fault:
            self.store.add_event(self.session_id, "fault", {"fault": fault.name.lower()},
                                 t=t, wait=False)
            self._broadcast({"type": "alarm", "fault": fault.name.lower(), "t": t})
        self.fault = fault
        # The row holds the session's current fault, as the loop's outcome will (None once
        # acknowledged); the events keep every one.
        row_fault = None if fault is Fault.NONE else fault.name.lower()
        if row_fault != self._row_fault:
            self._row_fault = row_fault
            row["fault"] = row_fault
        self._read_message(row)
        # The stop category is the first leg's, as the end of the session reads it.
        first = self.split_legs(arr)[self.legs[0]]
        category = self._stop.category
        if self._stop.feed(first) != category:
            row["stop_category"] = self._stop.category
        if state is not self.state:
            self.state = state
            row["status"] = state.value
        if row:
            self.store.update_session(self.session_id, wait=False, **row)
        if "status" in row:
            self.store.add_event(self.session_id, "state", {"state": state.value}, t=t,
                                 wait=False)
            self._broadcast({"type": "state", **self.snapshot()})

    def _read_message(self, row: dict[str, Any]) -> None:
        """The loop's fault message, into ``row`` when it changed (see MessageSlot)."""
        if self.process.note.version == self._message_version:
            return
        got = self.process.message()
        if got is None:  # being rewritten this instant: the next drain reads it
            return
        self._message_version, message = got
        if message != self._message:
            self._message = message
            row["fault_message"] = message or None

    def _drain(self) -> None:
        pending: dict[str, list[np.ndarray]] = {leg: [] for leg in self.legs}
        live: dict[str, list[np.ndarray]] = {leg: [] for leg in self.legs}
        last_flush = last_live = time.monotonic()
        last_hb = 0.0
        fast = self.config.pace == "fast"
        try:
            while True:
                alive = self.process.alive()
                if self._closing.is_set() and alive:
                    # Ended from here, on purpose: a loop that never moved ends ``stopped``;
                    # one that moves makes itself safe (host gone, a category-1 stop).
                    self.process.release()
                    self.process.close(timeout=10.0)
                    alive = False
                arr = self.process.drain()
                if arr.size:
                    self.last_t = float(arr["t"][-1])
                    self._watch_state(arr)
                    for leg, part in self.split_legs(arr).items():
                        if part.size:
                            pending[leg].append(part)
                            live[leg].append(recordings.decimate(part, self.live_every))
                    self.samples_recorded += arr.size // len(self.legs)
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
                if fast and now - last_hb > FAST_HEARTBEAT:
                    self._own_heartbeat()
                    last_hb = now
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
        self.store.add_event(self.session_id, "unattended",
                             {"state": self.state.value, "unattended_s": round(idle_for, 1),
                              "limit_s": self.unattended_end_s}, t=self.last_t, wait=False)
        self._closing.set()  # the next turn drops the loop's host: it makes itself safe

    def _finish(self) -> None:
        outcome = self.process.result(2.0)
        with contextlib.suppress(Exception):
            self.process.close(timeout=5.0)
        try:
            samples = recordings.read_samples(self.store, self.session_id)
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
        fault = None if outcome is None else outcome.get("fault")
        self.final_status = status
        self.store.update_session(
            self.session_id, status=status, ended_at=time.time(),
            fault=None if fault in (None, "none") else fault,
            fault_message=None if outcome is None else (outcome.get("message") or None),
            stop_category=recordings.stop_category(arr) if arr.size else None,
            skipped_periods=recordings.skipped_periods(arr), outcome=outcome, metrics=metrics)
        self.store.add_event(self.session_id, "ended", {"status": status,
                                                        "outcome": outcome or {}},
                             t=self.last_t)
        self.state = STATES[0] if outcome is None else SessionState(outcome["state"])
        self._broadcast({"type": "end", "status": status, "outcome": outcome})
        self.ended.set()
        self._on_end(self)


class RunningSessions:
    """The sessions this server runs now, by session id."""

    def __init__(self, store: Store, max_running: int, flush_seconds: float,
                 live_rate_hz: float, unattended_end_s: float = 120.0) -> None:
        self.store = store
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

    def launch(self, session_id: int, config: RuntimeConfig, leg: str) -> LiveSession:
        """Spawn the session's loop (blocks until it is ready; raises if it cannot start)."""
        live = LiveSession(session_id, config, leg, self.store, self.flush_seconds,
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
