"""A session's control loop in its own process, and a watchdog in another.

:class:`SessionProcess` is the parent's handle (the server's, a script's, a benchmark's). It
spawns the loop process (``spawn``: a fresh interpreter, nothing inherited from a web
server's threads), hands it the shared-memory channels of :mod:`exocore.runtime.channels`
and a command pipe, and starts a watchdog process.

Why a separate watchdog: the MX-106 in Protocol 1.0 keeps applying its last goal torque and
has no bus watchdog, so if the loop process dies or hangs, nothing inside it can switch
torque off. The watchdog watches the loop's liveness counter; when it stops advancing for
``watchdog_timeout`` (or the process is gone without a clean exit) it runs the bridge's
failsafe (:meth:`exocore.bridges.base.Bridge.failsafe`) — its own connection to the device —
and records that it fired.

The loop, in turn, goes to its safe state when its parent vanishes (the command pipe reaches
end-of-file: ``host_lost``) or stops reading samples (the ring fills: ``recorder_overflow``).

Signals from outside. A console is stopped by signals to its whole process group: a service
manager's SIGTERM, a closed terminal's SIGHUP, Ctrl-C's SIGINT. Left in that group with the
default actions, the loop and the watchdog would die with the console in the same instant and
a Protocol 1.0 MX-106 would keep its last goal torque. So each of them, first thing in its
process, starts its own session (``os.setsid``: out of the console's group and terminal) and
turns SIGTERM, SIGHUP and SIGINT — which can still reach it directly, e.g. from a service
manager that signals every process of its control group — into a stop request
(:data:`~exocore.runtime.channels.STOP_SIGNAL`): the loop latches ``terminated`` and runs the
category-1 stop, then leaves (never a ``KeyboardInterrupt`` in the middle of a period, which
would cut torque at once). The handlers are installed only in these child processes, never in
the process that imports this module. Each death is covered by another process:

* the console dies (any signal): the command pipe's end-of-file — ``host_lost``, category 1,
  seen in the next period (the pipe is polled every period; the console's processes hold
  its only write end); the loop's outcome names that period and the one torque went off
  (``host_lost_at``, ``torque_off_at``: period index and clock reading);
* the loop dies (SIGKILL, a crash): the watchdog runs the bridge's failsafe;
* the watchdog dies: the loop holds the read end of a pipe whose only write end the watchdog
  holds (the *lifeline*); its end-of-file latches ``watchdog_lost`` and the loop stops the
  session (category 1) while it still can, and leaves.

A signal that arrives while a child is still starting (before its handlers are installed)
ends it with the default action; nothing has been switched on by then.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing
import os
import select
import signal
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from exocore.clock import ManualClock, MonotonicClock
from exocore.lifecycle import FAULT_MESSAGES, STATES, Command, Fault, SessionState
from exocore.runtime.channels import (
    ALIVE,
    EXITED,
    FAULT,
    HOST_RELEASED,
    RATE_MHZ,
    READY,
    STATE,
    STOP_SIGNAL,
    WATCHDOG_FIRED,
    WATCHDOG_UP,
    FlightRecorder,
    LatestSample,
    MessageSlot,
    RefusalLog,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.loop import CommandItem, RoutineChange, check_scheduled, run_loop
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    failsafe_for,
    make_bridges,
    make_loop,
)
from exocore.spawn import single_threaded_blas

logger = logging.getLogger(__name__)

_CTX = multiprocessing.get_context("spawn")
#: The watchdog arms, and start() returns, once the loop has run this many periods.
ARM_AFTER_PERIODS = 50
#: Signals a console's processes receive when it is stopped; the loop and the watchdog turn
#: each into a stop request.
TERMINATION_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
#: Prefix of the log line with the loop's outcome, written when its parent cannot receive it
#: (the parent is gone, or the loop was asked to terminate): its last words, for the journal.
LAST_WORDS = "exocore-loop outcome: "
#: [s] close() waits this much longer than the longest category-1 stop.
CLOSE_MARGIN = 2.0
STOP_PHASE_NAMES = ("none", "hold", "release", "off", "cut")  # by loop.STOP_* value


def _own_session_and_stop_handlers(status: StatusBlock) -> None:
    """In a child process (the loop or the watchdog): leave the console's session and
    process group, and turn every termination signal into a stop request."""
    with contextlib.suppress(OSError):  # already a session leader
        os.setsid()

    def request_stop(signum: int, _frame: object) -> None:
        if status[STOP_SIGNAL] == 0:
            status[STOP_SIGNAL] = signum

    for sig in TERMINATION_SIGNALS:
        signal.signal(sig, request_stop)
    # A signal mask survives fork and exec: a console thread that blocks these signals
    # (event loops and thread pools do, and so may a launcher) would otherwise hand over a
    # loop that never sees its service manager's SIGTERM.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, TERMINATION_SIGNALS)


class StopRequests:
    """The loop's :class:`~exocore.runtime.loop.StopSource`: a termination signal received by
    the loop or its watchdog, or the watchdog gone (its lifeline pipe at end-of-file)."""

    def __init__(self, status: StatusBlock, lifeline: Any | None) -> None:
        self._status = status
        self._lifeline = lifeline
        self._ready = readable_now(lifeline) if lifeline is not None else None

    def poll(self) -> tuple[Fault, str] | None:
        sig = self._status[STOP_SIGNAL]
        if sig:
            return Fault.TERMINATED, (f"{FAULT_MESSAGES[Fault.TERMINATED]} "
                                      f"({signal.Signals(sig).name})")
        # Nothing is ever sent on the lifeline: readable (or hung up) means EOF.
        if self._ready is not None and self._ready():
            return Fault.WATCHDOG_LOST, FAULT_MESSAGES[Fault.WATCHDOG_LOST]
        return None


def readable_now(conn: Any) -> Callable[[], bool]:
    """A zero-timeout "is there something to read, or has the other end gone?" for a
    ``multiprocessing`` connection, cheap enough to ask every period.

    Decision: ``Connection.poll(0)`` goes through ``multiprocessing.connection.wait`` and a
    new ``selectors`` object on every call, 6.4 µs here; the loop asks twice a period (its
    commands and its watchdog's lifeline). A ``select.poll`` object registered once asks
    the same of the kernel in about 1 µs. A connection's messages are not buffered in the
    process, so the descriptor's readability is exactly ``Connection.poll``'s answer.
    An error or a closed descriptor counts as readable: the caller's read then reports it
    (``EOFError``, ``OSError``) as before, or, for the lifeline, the watchdog is gone.
    """
    if not hasattr(select, "poll"):
        def ask() -> bool:
            try:
                return bool(conn.poll(0))
            except OSError:
                return True
        return ask
    poller = select.poll()
    poller.register(conn.fileno(), select.POLLIN | select.POLLPRI)

    def ask_kernel() -> bool:
        try:
            return bool(poller.poll(0))  # POLLHUP, POLLERR and POLLNVAL are always reported
        except OSError:
            return True
    return ask_kernel


class PipeCommands:
    """Commands from the parent over a pipe, polled without waiting."""

    def __init__(self, conn: Any) -> None:
        self._conn = conn
        self._pending = readable_now(conn)
        self._eof = False

    def wait(self, timeout: float) -> None:
        """Block until a command is pending (or EOF, or ``timeout``) — the fast pace's idle."""
        self._conn.poll(timeout)

    def poll(self) -> list[CommandItem]:
        """The commands pending; :class:`EOFError` once the parent has gone. Commands it
        sent before going (an e-stop, then the console's exit) are handed over first, and
        the end-of-file is raised at the next poll, so the session records the e-stop as
        what stopped it, not only the lost host. A message is (name, sent) or, scheduled,
        (name, sent, at) (:meth:`SessionProcess.send`)."""
        if self._eof:
            raise EOFError("the process that started the session is gone")
        out: list[CommandItem] = []
        while self._pending():
            try:
                message = self._conn.recv()
            except EOFError:
                if not out:
                    raise
                self._eof = True
                break
            if isinstance(message[-1], RoutineChange):
                out.append((Command.ADJUST, float(message[1]), message[2]))
            elif len(message) > 2:
                out.append((Command(message[0]), float(message[1]), float(message[2])))
            else:
                out.append((Command(message[0]), float(message[1])))
        return out


#: [s] the watchdog's stall limit at the fast pace (see SessionProcess.__init__).
FAST_PACE_WATCHDOG_TIMEOUT = 5.0
_PF_KTHREAD = 0x00200000  # /proc/<pid>/stat flags: a kernel thread
_SCHED_FIFO_RR = (1, 2)


def _cpus_held_by_realtime_tasks() -> set[int]:
    """CPUs that another user process running at SCHED_FIFO/RR is pinned to (one CPU in
    its affinity): another session's loop, this program's or anyone's. Kernel threads (one
    per CPU by design) do not count. Linux only; empty elsewhere or when /proc is unreadable.
    """
    held: set[int] = set()
    if not os.path.isdir("/proc"):
        return held
    me = os.getpid()
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == me:
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            # fields[0] is field 3 (state): flags is field 9, policy field 41
            if int(fields[6]) & _PF_KTHREAD or int(fields[38]) not in _SCHED_FIFO_RR:
                continue
            cpus = os.sched_getaffinity(int(entry))
        except (OSError, IndexError, ValueError):
            continue
        if len(cpus) == 1:
            held |= cpus
    return held


def default_loop_cpu() -> int | None:
    """The CPU to pin the loop to, when there are at least two (None: do not pin): the last
    one that no other real-time task is pinned to, else the last one.

    Why not always the last CPU: two SCHED_FIFO loops of the same priority on one CPU wait
    for each other (each busy-waits up to ``spin`` before every deadline, and a loop's burst
    holds the other off), so a second session — a server runs up to four, a test machine
    runs several suites — would make both late. The loop's CPU is
    chosen when its process is set up, so two sessions started at the same instant may
    still pick the same one.
    """
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    held = _cpus_held_by_realtime_tasks()
    free = [c for c in cpus if c not in held]
    return free[-1] if free else cpus[-1]


def _pin(cpu: int | None) -> None:
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:  # pragma: no cover - depends on the machine
        logger.warning("could not pin to CPU %d: %s", cpu, exc)


def realtime_priority_wanted(pace: str, allowed: bool) -> bool:
    """Whether a loop asks for SCHED_FIFO: at the real-time pace only, and only once its
    start-up is done (``_loop_main`` asks after building the legs and warming the kernels).

    Decision (found on the shared 2-core development machine, where loops from several
    sessions are pinned to the same last CPU): a FIFO task runs until it blocks, and other
    tasks of the same priority wait for it. A fast-pace loop never blocks (simulated time,
    no sleeping), so at FIFO it held that CPU for up to the kernel's real-time throttling
    limit (950 ms of every second), and a loop's start-up (building the plants, loading the
    compiled kernels) held it for about 350 ms: every real-time loop sharing the CPU then
    stalled (``stall`` faults, skipped periods) and everything else on it waited. The fast
    pace has no deadline to keep, and start-up work has none either.
    """
    return allowed and pace == "realtime"


def _try_realtime_priority() -> bool:
    """SCHED_FIFO when the process may have it (CAP_SYS_NICE); False otherwise."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return True
    except (OSError, PermissionError):
        return False


def _drop_realtime_priority() -> None:
    """Back to SCHED_OTHER once the loop has ended (torque is off by then).

    Why: a FIFO task keeps its CPU until it blocks, and tasks of the same priority wait for
    it. The loop's teardown — its report, the interpreter's exit freeing numba's and numpy's
    modules — is 100–300 ms of CPU with no deadline; at FIFO it held off every other
    session's loop pinned to the same CPU, which then faulted ``stall`` (240–300 ms late
    periods on the 2-core development machine, with no CPU stolen by the hypervisor).
    """
    if not hasattr(os, "sched_setscheduler"):
        return
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _at(period: int, clock: float) -> dict[str, float | int | None]:
    """A moment of the loop for its outcome: period index and clock reading (None: never)."""
    if period < 0:
        return {"period": None, "clock": None}
    return {"period": int(period), "clock": float(clock) if math.isfinite(clock) else None}


def _loop_main(config: dict[str, Any], ring: SampleRing, latest: LatestSample,
               status: StatusBlock, flight: FlightRecorder, commands: Any, results: Any,
               cpu: int | None, realtime_priority: bool, lifeline: Any,
               note: MessageSlot | None = None,
               refused: MessageSlot | None = None) -> None:
    _own_session_and_stop_handlers(status)
    logging.basicConfig(level=logging.WARNING)
    _pin(cpu)
    cfg = RuntimeConfig.from_dict(config)
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock() if cfg.pace == "fast" else MonotonicClock()
    bridges = make_bridges(cfg, plan, clock)
    loop = make_loop(cfg, parts, bridges, clock, ring, latest, status, flight,
                     PipeCommands(commands), StopRequests(status, lifeline), note)
    if refused is not None:
        loop.refusal_log = RefusalLog(refused)
    ring.touch()
    # Warm the compiled kernels before the first deadline (numba loads from its cache).
    for leg in parts:
        leg.controller.step(leg.controller.initial_state(), 0.0, loop.period, np.zeros(2),
                            np.zeros(2), np.zeros(2), np.zeros(6))
    # SCHED_FIFO only now, and only at the real-time pace (see realtime_priority_wanted).
    rt = _try_realtime_priority() if realtime_priority_wanted(cfg.pace, realtime_priority) \
        else False
    try:
        outcome = run_loop(loop)
    finally:
        if rt:
            _drop_realtime_priority()
    report = {"state": outcome.state.value, "fault": outcome.fault.slug,
              "message": outcome.message, "periods": outcome.periods,
              "missed_deadlines": outcome.missed_deadlines,
              "refusals": [list(r) for r in outcome.refusals],
              "skipped_periods": outcome.skipped_periods,
              "skips": [list(g) for g in outcome.skips],
              "stop_phases": [name for i, name in enumerate(STOP_PHASE_NAMES)
                              if loop.stop_phases_seen >> i & 1 and i > 0],
              "realtime_priority": rt,
              # When the loop saw its host gone and when torque last went off (its clock is
              # the machine's CLOCK_MONOTONIC at the real-time pace: comparable with the
              # parent's and any other process's time.perf_counter()).
              "host_lost_at": _at(loop.host_lost_at, loop.host_lost_clock),
              "torque_off_at": _at(loop.torque_off_at, loop.torque_off_clock)}
    delivered = False
    with contextlib.suppress(BrokenPipeError, OSError):
        results.send(report)
        delivered = True
    if not delivered or loop.host_lost or loop.must_exit:
        logger.warning("%s%s", LAST_WORDS, json.dumps(report))


def _watchdog_main(status: StatusBlock, pid: int, failsafe: Callable[[], None] | None,
                   timeout: float, interval: float, lifeline: Any) -> None:
    # ``lifeline``: the write end of the loop's lifeline, held (never written) until this
    # process ends, however it ends.
    _own_session_and_stop_handlers(status)
    status[WATCHDOG_UP] = 1
    last, since = status[ALIVE], time.monotonic()
    while True:
        time.sleep(interval)
        if status[EXITED]:
            return
        alive = status[ALIVE]
        now = time.monotonic()
        if alive != last:
            last, since = alive, now
            continue
        gone = False
        try:
            os.kill(pid, 0)
        except OSError:
            gone = True
        # Armed once the loop has run its first periods (start-up work is not a stall);
        # a loop that dies at any time is caught by the process check.
        armed = status[READY] == 1 and alive >= ARM_AFTER_PERIODS
        if (armed and now - since > timeout) or gone:
            logging.getLogger(__name__).error(
                "watchdog: the control loop %s; switching torque off from outside",
                "died" if gone else f"stalled for {now - since:.3f} s")
            if failsafe is not None:
                try:
                    failsafe()
                except Exception as exc:  # the watchdog must report, not die
                    logging.getLogger(__name__).error("watchdog failsafe failed: %s", exc)
            status[WATCHDOG_FIRED] = max(1, alive)
            return


class SessionProcess:
    """Parent-side handle of one session's loop process (see the module docstring)."""

    def __init__(self, config: RuntimeConfig, *, watchdog_timeout: float = 0.1,
                 cpu: int | str | None = "auto", realtime_priority: bool = True,
                 failsafe: Callable[[], None] | None = None) -> None:
        # Refuse a bad configuration here, before spawning.
        legs, plan = build_leg_parts(config)
        parts = legs[0]
        self.config = config
        self.n_legs = len(legs)
        # Sized for the session's rate (one sample per leg per period); a hardware bridge
        # may run slower (never faster than 1/dt), which only lengthens the time it holds.
        nominal_rate = 1.0 / plan.config.dt
        cap = max(16, round(config.ring_seconds * nominal_rate) * self.n_legs)
        self.ring = SampleRing(cap)
        self.latest_slot = LatestSample()
        self.status = StatusBlock()
        self.flight = FlightRecorder(max(1, round(config.loop.flight_seconds * nominal_rate)),
                                     sections=self.n_legs)
        self.note = MessageSlot()
        self.refused = MessageSlot()
        # At the fast pace (simulator only, nothing attached to a patient) the loop runs at
        # normal priority (realtime_priority_wanted) and a busy machine may hold it off its
        # CPU for longer than a real-time stall limit: the watchdog then watches for a dead
        # or hung loop, not for a late period.
        self._watchdog_timeout = (max(watchdog_timeout, FAST_PACE_WATCHDOG_TIMEOUT)
                                  if config.pace == "fast" else watchdog_timeout)
        self._cpu = default_loop_cpu() if cpu == "auto" else cpu if isinstance(cpu, int) else None
        self._rt = realtime_priority
        self._failsafe = failsafe if failsafe is not None else failsafe_for(config)
        self._proc: Any = None
        self._watchdog: Any = None
        self._cmd: Any = None
        self._results: Any = None
        self.outcome: dict[str, Any] | None = None
        self.internal_names = parts.controller.internals

    def start(self, timeout: float = 120.0) -> None:
        recv_cmd, self._cmd = _CTX.Pipe(duplex=False)
        self._results, send_res = _CTX.Pipe(duplex=False)
        life_read, life_write = _CTX.Pipe(duplex=False)
        try:
            proc = _CTX.Process(
                target=_loop_main, name="exocore-loop",
                args=(self.config.to_dict(), self.ring, self.latest_slot, self.status,
                      self.flight, recv_cmd, send_res, self._cpu, self._rt, life_read,
                      self.note, self.refused),
                daemon=True)
            with single_threaded_blas():  # the loop's core is its own (exocore.spawn)
                proc.start()
            self._proc = proc  # only a started process: close() joins it
            watchdog = _CTX.Process(
                target=_watchdog_main, name="exocore-watchdog",
                args=(self.status, proc.pid, self._failsafe, self._watchdog_timeout, 0.005,
                      life_write),
                daemon=True)
            watchdog.start()
            self._watchdog = watchdog
        finally:
            # The children hold the only other ends: the loop's command-pipe EOF means we
            # are gone, its lifeline's EOF that the watchdog is.
            for end in (recv_cmd, send_res, life_read, life_write):
                end.close()
        deadline = time.monotonic() + timeout
        while not (self.status[READY] and self.status[ALIVE] >= ARM_AFTER_PERIODS
                   and self.status[WATCHDOG_UP]):
            if not self._proc.is_alive():
                out = self.result(0.5)
                why = f": {out['fault']} — {out['message']}" if out else ""
                raise RuntimeError(f"the loop process exited during start-up "
                                   f"(exit code {self._proc.exitcode}){why}")
            if not watchdog.is_alive():
                raise RuntimeError(f"the watchdog process exited during start-up "
                                   f"(exit code {watchdog.exitcode})")
            if time.monotonic() > deadline:
                raise TimeoutError("the loop process did not become ready")
            time.sleep(0.01)

    def send(self, command: Command | str, at: float | None = None) -> None:
        """Send a command to the loop; :class:`BrokenPipeError` once the pipe is closed (by
        :meth:`close`, or never opened): the loop has ended or is ending, nothing reads it.

        With ``at`` [s] the command is scheduled: the loop applies it in the first period
        whose session time since the latest start reaches ``at`` — exactly that period
        whatever the pace, the load or the sender's timing, if it arrives before it (send it
        right after the start: at the fast pace the loop runs ahead of the wall clock).
        ``at`` must be finite and ≥ 0 (ConfigError naming ``at``)."""
        name = Command(command)
        checked = None if at is None else check_scheduled(name, at)
        pipe = self._cmd
        if pipe is None:
            raise BrokenPipeError("the loop's command pipe is closed: the loop has ended")
        sent = time.perf_counter()
        pipe.send((name.value, sent) if checked is None else (name.value, sent, checked))

    def send_change(self, change: RoutineChange) -> None:
        """Send ``adjust`` with its :class:`RoutineChange` (the loop splices the routines in
        at the change's cycle, or refuses it, in words, through the refusals);
        :class:`BrokenPipeError` once the pipe is closed."""
        pipe = self._cmd
        if pipe is None:
            raise BrokenPipeError("the loop's command pipe is closed: the loop has ended")
        pipe.send((Command.ADJUST.value, time.perf_counter(), change))

    def heartbeat(self) -> None:
        self.send(Command.HEARTBEAT)

    def release(self) -> None:
        """Say that the next end of the command pipe is on purpose (call before
        :meth:`close`): a loop that has not started moving then ends ``stopped`` instead of
        latching ``host_lost``. A loop that moves or is mid-stop still takes it as a lost
        host (a category-1 stop): only a Stop command ends motion."""
        self.status[HOST_RELEASED] = 1

    def message(self) -> tuple[int, str] | None:
        """(version, the loop's current fault message) — the version moves at each change;
        None before the loop has published anything."""
        if self.note.version == 0:
            return None
        return self.note.read()

    def refusals(self, after: int = 0) -> list[tuple[int, str, str, int]]:
        """The loop's refusals numbered above ``after`` as it published them, oldest first:
        (number, command, reason, period). The newest RefusalLog.KEPT only; the outcome
        has every one."""
        return RefusalLog.read(self.refused, after)

    def drain(self) -> np.ndarray:
        return self.ring.drain()

    def latest(self) -> np.ndarray | None:
        return self.latest_slot.read()

    @property
    def rate_hz(self) -> float:
        """[Hz] the rate the loop runs at (its bridge's), once started."""
        return self.status[RATE_MHZ] / 1000.0

    @property
    def state(self) -> SessionState:
        return STATES[self.status[STATE]]

    @property
    def fault(self) -> Fault:
        return Fault(self.status[FAULT])

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else int(self._proc.pid)

    @property
    def watchdog_pid(self) -> int | None:
        return None if self._watchdog is None else int(self._watchdog.pid)

    @property
    def watchdog_fired(self) -> bool:
        return self.status[WATCHDOG_FIRED] != 0

    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def pump(self, until: Callable[[], bool] | None = None, timeout: float | None = None,
             on_samples: Callable[[np.ndarray], None] | None = None,
             heartbeat: float | None = 0.2, period: float = 0.01) -> None:
        """The one drain-and-heartbeat loop: drain the samples (to ``on_samples``) and send a
        heartbeat every ``heartbeat`` seconds, until ``until()`` is true, the loop process has
        exited, or ``timeout`` has passed; the samples left are drained at the end."""
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        last_hb = -math.inf
        while self.alive() and time.monotonic() < deadline:
            chunk = self.drain()
            if on_samples is not None and chunk.size:
                on_samples(chunk)
            if until is not None and until():
                break
            if heartbeat is not None and time.monotonic() - last_hb > heartbeat:
                with contextlib.suppress(BrokenPipeError, OSError):
                    self.heartbeat()
                last_hb = time.monotonic()
            time.sleep(period)
        chunk = self.drain()
        if on_samples is not None and chunk.size:
            on_samples(chunk)

    def wait(self, timeout: float | None = None, heartbeat: float | None = 0.2,
             on_samples: Callable[[np.ndarray], None] | None = None) -> dict[str, Any] | None:
        """Until the loop exits: drain samples (to ``on_samples``), send heartbeats."""
        self.pump(timeout=timeout, on_samples=on_samples, heartbeat=heartbeat)
        return self.result(0.5)

    def result(self, timeout: float = 0.0) -> dict[str, Any] | None:
        if self.outcome is None and self._results is not None:
            try:
                if self._results.poll(timeout):
                    self.outcome = self._results.recv()
            except (EOFError, OSError):
                pass
        return self.outcome

    def kill(self) -> None:
        """SIGKILL the loop process (tests of the watchdog)."""
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()

    def stop_bound(self) -> float:
        """[s] how long close() waits for the loop: its longest category-1 stop (braked but
        never still: ``hold_timeout``, then ``release_time``) and a margin."""
        st = self.config.loop.stop
        return st.hold_timeout + st.release_time + CLOSE_MARGIN

    def close(self, timeout: float | None = None) -> None:
        """Stop talking (the loop sees its host gone and makes itself safe), wait for its stop
        (``timeout``, default :meth:`stop_bound`), then reap. Safe after a failed or no
        start, and twice; it raises nothing, so it never masks the error that led here."""
        if self._cmd is not None:
            with contextlib.suppress(OSError):
                self._cmd.close()
            self._cmd = None
        wait = self.stop_bound() if timeout is None else timeout
        if self._proc is not None:
            self._proc.join(wait)
            if self._proc.is_alive():
                # Past any stop sequence: the watchdog sees the loop die and runs the failsafe.
                logger.error("the loop did not stop within %.1f s; killing it", wait)
                self._proc.kill()
                self._proc.join(1.0)
        if self._watchdog is not None:
            self._watchdog.join(1.0)
            if self._watchdog.is_alive():
                self._watchdog.kill()
                self._watchdog.join(1.0)

    def __enter__(self) -> SessionProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
