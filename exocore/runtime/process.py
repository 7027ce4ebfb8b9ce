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
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from exocore.clock import ManualClock, MonotonicClock
from exocore.runtime.channels import (
    ALIVE,
    EXITED,
    FAULT,
    RATE_MHZ,
    READY,
    STATE,
    WATCHDOG_FIRED,
    FlightRecorder,
    LatestSample,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.loop import ControlLoop, run_loop
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_parts,
    failsafe_for,
    make_bridge,
)
from exocore.runtime.states import STATES, Command, Fault, SessionState
from exocore.spawn import single_threaded_blas

logger = logging.getLogger(__name__)

_CTX = multiprocessing.get_context("spawn")
#: The watchdog arms, and start() returns, once the loop has run this many periods.
ARM_AFTER_PERIODS = 50


class PipeCommands:
    """Commands from the parent over a pipe, polled without waiting."""

    def __init__(self, conn: Any) -> None:
        self._conn = conn

    def wait(self, timeout: float) -> None:
        """Block until a command is pending (or EOF, or ``timeout``) — the fast pace's idle."""
        self._conn.poll(timeout)

    def poll(self) -> list[tuple[Command, float]]:
        out = []
        while self._conn.poll(0):
            name, sent = self._conn.recv()  # raises EOFError once the parent has gone
            out.append((Command(name), float(sent)))
        return out


def default_loop_cpu() -> int | None:
    """The last CPU, for the loop, when there are at least two (None: do not pin)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[-1] if len(cpus) >= 2 else None


def _pin(cpu: int | None) -> None:
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:  # pragma: no cover - depends on the machine
        logger.warning("could not pin to CPU %d: %s", cpu, exc)


def _try_realtime_priority() -> bool:
    """SCHED_FIFO when the process may have it (CAP_SYS_NICE); False otherwise."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return True
    except (OSError, PermissionError):
        return False


def _loop_main(config: dict[str, Any], ring: SampleRing, latest: LatestSample,
               status: StatusBlock, flight: FlightRecorder, commands: Any, results: Any,
               cpu: int | None, realtime_priority: bool) -> None:
    logging.basicConfig(level=logging.WARNING)
    _pin(cpu)
    rt = _try_realtime_priority() if realtime_priority else False
    cfg = RuntimeConfig.from_dict(config)
    parts, plan = build_parts(cfg)
    clock = ManualClock() if cfg.pace == "fast" else MonotonicClock()
    bridge = make_bridge(cfg, plan, clock)
    loop = ControlLoop(parts, bridge, clock, cfg.loop, ring, latest, status, flight,
                       PipeCommands(commands))
    ring.touch()
    # Warm the compiled kernels before the first deadline (numba loads from its cache).
    parts.controller.step(parts.controller.initial_state(), 0.0, loop.period, np.zeros(2),
                          np.zeros(2), np.zeros(2), np.zeros(6))
    outcome = run_loop(loop)
    with contextlib.suppress(BrokenPipeError, OSError):
        results.send({"state": outcome.state.value, "fault": outcome.fault.slug,
                      "message": outcome.message, "periods": outcome.periods,
                      "missed_deadlines": outcome.missed_deadlines,
                      "refusals": [list(r) for r in outcome.refusals],
                      "realtime_priority": rt})


def _watchdog_main(status: StatusBlock, pid: int, failsafe: Callable[[], None] | None,
                   timeout: float, interval: float) -> None:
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
        parts, plan = build_parts(config)  # refuse a bad configuration here, before spawning
        self.config = config
        # Sized for the session's rate; a hardware bridge may run slower (never faster
        # than 1/dt), which only lengthens the time the ring holds.
        nominal_rate = 1.0 / plan.config.dt
        cap = max(16, round(config.ring_seconds * nominal_rate))
        self.ring = SampleRing(cap)
        self.latest_slot = LatestSample()
        self.status = StatusBlock()
        self.flight = FlightRecorder(max(1, round(config.loop.flight_seconds * nominal_rate)))
        self._watchdog_timeout = watchdog_timeout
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
        self._proc = _CTX.Process(
            target=_loop_main, name="exocore-loop",
            args=(self.config.to_dict(), self.ring, self.latest_slot, self.status, self.flight,
                  recv_cmd, send_res, self._cpu, self._rt), daemon=True)
        with single_threaded_blas():  # the loop's core is its own (exocore.spawn)
            self._proc.start()
        recv_cmd.close()  # the child holds the only read end: its EOF means we are gone
        send_res.close()
        self._watchdog = _CTX.Process(
            target=_watchdog_main, name="exocore-watchdog",
            args=(self.status, self._proc.pid, self._failsafe, self._watchdog_timeout, 0.005),
            daemon=True)
        self._watchdog.start()
        deadline = time.monotonic() + timeout
        while not (self.status[READY] and self.status[ALIVE] >= ARM_AFTER_PERIODS):
            if not self._proc.is_alive():
                raise RuntimeError(f"the loop process exited during start-up "
                                   f"(exit code {self._proc.exitcode})")
            if time.monotonic() > deadline:
                raise TimeoutError("the loop process did not become ready")
            time.sleep(0.01)

    def send(self, command: Command | str) -> None:
        self._cmd.send((Command(command).value, time.perf_counter()))

    def heartbeat(self) -> None:
        self.send(Command.HEARTBEAT)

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

    def close(self, timeout: float = 5.0) -> None:
        """Stop talking (the loop sees its host gone and makes itself safe), then reap."""
        if self._cmd is not None:
            self._cmd.close()
            self._cmd = None
        if self._proc is not None:
            self._proc.join(timeout)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(1.0)
        if self._watchdog is not None:
            self._watchdog.join(1.0)
            if self._watchdog.is_alive():
                self._watchdog.kill()

    def __enter__(self) -> SessionProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
