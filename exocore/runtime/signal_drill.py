"""Signal drill: end a running hardware session the ways an operating system does, and watch
the servo.

A console's processes are stopped from outside: a service manager sends SIGTERM to the
process group, a closed terminal SIGHUP, Ctrl-C SIGINT; an out-of-memory killer or an
impatient operator SIGKILLs one process. :func:`run_signal_drill` starts a *parent* program
(:func:`drill_parent`, its own process group, as a console would be) which starts a
:class:`~exocore.runtime.process.SessionProcess` on the knee–ankle bridge against an emulated
MX-106 (Protocol 1.0, which has no bus watchdog, or 2.0 with its bus watchdog off, so only our
processes can stop it), starts the session, and — once the servo's Torque Enable reads 1 —
signals the group or kills one of the three processes. It then watches the emulated servo's
Torque Enable register until it reads 0, and reads the loop's last words (its outcome, logged
when nobody is left to receive it) to tell how it got there: through the category-1 sequence
(hold, release, torque off) where the loop lived, or the watchdog's failsafe where it did not.

The same drill runs against the CiA 402 drive (:func:`run_drive_signal_drill`): the parent
runs the knee–ankle *hardware* bridge (``bridge = "knee_ankle"``) against the emulated bench
in the drill's process (:class:`~exocore.emulators.knee_bench.KneeBench`: the drive behind
its emulated SLCAN adapter, the AMT203 behind an emulated serial SPI bridge, the MX-106), so
the drive outlives whatever is killed, as a real one does; the row times the drive leaving
OPERATION ENABLED and the servo's torque going off.

The drill is slow (a spawned loop, a real-time category-1 stop of up to
``hold_timeout + release_time``): it is ``exoconsole faults --signals`` and its own test.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

from exocore.bridges.dynamixel import Mx106Config, P1Table, P2Table
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig
from exocore.clock import MonotonicClock
from exocore.emulators.mx106 import Mx106Emulator
from exocore.lifecycle import Fault
from exocore.runtime.channels import TORQUE_ON
from exocore.runtime.process import LAST_WORDS, TERMINATION_SIGNALS, SessionProcess
from exocore.runtime.session_runtime import LimitOverrides, RuntimeConfig
from exocore.session.config import SessionConfig

logger = logging.getLogger(__name__)

#: What the drill does to the running session.
SIGNAL_ACTIONS = ("group_sigterm", "group_sighup", "group_sigint", "kill_loop",
                  "kill_watchdog", "kill_parent")


#: A Python emulator behind a pseudo-terminal answers in milliseconds, not the microseconds
#: of a real bus: the watchdog allows this long before it calls a stall.
DRILL_WATCHDOG_TIMEOUT = 0.5  # [s]


def drill_config(port: str, protocol: int, initial_position: float) -> RuntimeConfig:
    """The knee–ankle ACL session against the emulated servo on ``port`` (ankle at 35°).

    The emulator is a Python thread behind a pseudo-terminal, on a machine shared with other
    work: its replies take milliseconds and come late under load. So the rig declares a
    slower bus (safety factor 5), waits 50 ms for a reply, and gives the loop's overrun and
    stall rules room (50 periods, 0.25 s) — timing is not what the drill tests, and a
    timing fault before the event under test would hide it."""
    ankle = Mx106Config(port=port, protocol=protocol, bus_watchdog=0.0,
                        zero_offset=initial_position - math.radians(35.0), safety_factor=5.0,
                        reply_timeout=0.05)
    return RuntimeConfig(session=SessionConfig(duration=30.0), bridge="emulated_rig",
                         hardware=KneeAnkleHardwareConfig(ankle=ankle),
                         limits=LimitOverrides(overrun_budget=50, stall_time=0.25))


def drill_parent(config_json: str, lifetime: float) -> int:
    """The console stand-in: start the session, announce the three pids once torque is on,
    then heartbeat and read samples until the loop ends or ``lifetime`` [s] passes."""
    logging.basicConfig(level=logging.WARNING)
    # A console with the default dispositions, whatever the drill's launcher had: a blocked
    # or ignored signal mask is inherited through exec (a test runner's threads can leave
    # SIGHUP blocked), and a stand-in that never saw the group's signal would drill nothing.
    inherited = {"blocked": sorted(signal.Signals(s).name for s in
                                   signal.pthread_sigmask(signal.SIG_UNBLOCK,
                                                          TERMINATION_SIGNALS)
                                   if s in TERMINATION_SIGNALS),
                 "ignored": sorted(signal.Signals(s).name for s in TERMINATION_SIGNALS
                                   if signal.getsignal(s) is signal.SIG_IGN)}
    for sig in TERMINATION_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    cfg = RuntimeConfig.from_dict(json.loads(config_json))
    end = time.monotonic() + lifetime
    with SessionProcess(cfg, watchdog_timeout=DRILL_WATCHDOG_TIMEOUT) as sp:
        sp.start()
        sp.send("start")
        announced = False
        while sp.alive() and time.monotonic() < end:
            if not announced and sp.fault is not Fault.NONE:
                logger.error("the rig's session faulted before torque was on: %s",
                             sp.fault.slug)
                return 1  # the driver sees no announcement: the rig did not start
            sp.heartbeat()
            sp.drain()
            if not announced and sp.status[TORQUE_ON] == 1:
                sys.stdout.write(json.dumps({"parent": os.getpid(), "loop": sp.pid,
                                             "watchdog": sp.watchdog_pid,
                                             "inherited": inherited}) + "\n")
                sys.stdout.flush()
                announced = True
            time.sleep(0.02)
    return 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    try:  # a zombie answers signal 0: reap it if it is ours, or ask /proc
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def _last_words(log: str) -> dict[str, Any] | None:
    for line in reversed(log.splitlines()):
        i = line.find(LAST_WORDS)
        if i >= 0:
            try:
                out: dict[str, Any] = json.loads(line[i + len(LAST_WORDS):])
            except ValueError:
                return None
            return out
    return None


class RigStartError(RuntimeError):
    """The emulated rig's session did not get going (before anything under test happened)."""


#: Tries of a rig whose session fails to start: on a loaded machine the emulated devices
#: (Python threads, real clocks) sometimes miss their first replies.
RIG_ATTEMPTS = 5


def with_rig_retries(run: Any, *args: Any, **kw: Any) -> dict[str, Any]:
    """``run(*args, **kw)`` again (up to RIG_ATTEMPTS) while its rig fails to start; the row
    says how many tries it took."""
    for attempt in range(1, RIG_ATTEMPTS + 1):
        try:
            row: dict[str, Any] = run(*args, **kw)
        except RigStartError as exc:
            logger.warning("rig did not start (try %d of %d): %s", attempt, RIG_ATTEMPTS,
                           str(exc)[-300:])
            if attempt == RIG_ATTEMPTS:
                raise
            continue
        row["rig_attempts"] = attempt
        return row
    raise AssertionError("unreachable")  # pragma: no cover


def run_signal_drill(action: str, protocol: int, **kw: Any) -> dict[str, Any]:
    """One drill against the emulated MX-106 (see the module docstring); a campaign row."""
    return with_rig_retries(_signal_drill, action, protocol, **kw)


def run_drive_signal_drill(action: str, **kw: Any) -> dict[str, Any]:
    """One drill against the knee–ankle hardware bridge on the emulated bench
    (:class:`~exocore.emulators.knee_bench.KneeBench`: the CiA 402 drive behind its SLCAN
    adapter, the AMT203 behind a serial SPI bridge, the MX-106, all in this process): the
    same signals and kills, the drive watched leaving OPERATION ENABLED; a campaign row."""
    return with_rig_retries(_drive_signal_drill, action, **kw)


def _signal_drill(action: str, protocol: int, *, start_timeout: float = 120.0,
                  off_timeout: float = 15.0) -> dict[str, Any]:
    if protocol not in (1, 2):
        raise ValueError(f"protocol {protocol!r}: 1 or 2")
    _check_action(action)
    torque_enable = P1Table.TORQUE_ENABLE if protocol == 1 else P2Table.TORQUE_ENABLE
    row: dict[str, Any] = {"action": action, "protocol": protocol}
    with Mx106Emulator(protocol, MonotonicClock()) as emu:
        cfg = drill_config(emu.port, protocol, emu.params.initial_position)

        def before() -> None:
            row["torque_enable_before"] = emu.register(torque_enable)

        def after() -> None:
            row["torque_enable_at_end"] = emu.register(torque_enable)

        log = _drill(action, cfg, {"servo": lambda: emu.torque_enabled}, before, after, row,
                     start_timeout, off_timeout)
    return _judged(row, log)


def _drive_signal_drill(action: str, *, start_timeout: float = 120.0,
                        off_timeout: float = 15.0) -> dict[str, Any]:
    # Imported here: only this drill loads the bench's emulators.
    from exocore.emulators.knee_bench import KneeBench

    _check_action(action)
    row: dict[str, Any] = {"action": action, "device": "cia402_drive"}
    with KneeBench(MonotonicClock()) as bench:
        cfg = RuntimeConfig(session=SessionConfig(duration=30.0), bridge="knee_ankle",
                            hardware=bench.hardware(),
                            limits=LimitOverrides(overrun_budget=50, stall_time=0.25))

        def before() -> None:
            row["drive_state_before"] = bench.drive_state
            row["servo_torque_before"] = int(bench.servo_enabled)

        def after() -> None:
            row["drive_state_at_end"] = bench.drive_state
            row["servo_torque_at_end"] = int(bench.servo_enabled)

        # the drive's torque is on in OPERATION ENABLED only
        log = _drill(action, cfg, {"drive": lambda: bench.drive_enabled,
                                   "servo": lambda: bench.servo_enabled},
                     before, after, row, start_timeout, off_timeout)
    return _judged(row, log)


def _check_action(action: str) -> None:
    if action not in SIGNAL_ACTIONS:
        raise ValueError(f"action {action!r}: one of {', '.join(SIGNAL_ACTIONS)}")


def _drill(action: str, cfg: RuntimeConfig, actuators: dict[str, Callable[[], bool]],
           before: Callable[[], None], after: Callable[[], None], row: dict[str, Any],
           start_timeout: float, off_timeout: float) -> str:
    """Start the parent program on ``cfg``, wait until every one of ``actuators`` (name →
    its torque is on) is on, signal or kill, and time each one's torque going off
    (``<name>_off_after_s``) and the last of them (``torque_off_after_s``); fills ``row``,
    returns the parent's log."""
    with tempfile.TemporaryFile("w+") as err:
        lifetime = start_timeout + off_timeout + 30.0
        proc = subprocess.Popen(
            [sys.executable, "-m", "exocore.runtime.signal_drill",
             json.dumps(cfg.to_dict()), str(lifetime)],
            stdout=subprocess.PIPE, stderr=err, text=True,
            start_new_session=True)  # the console's own group: the drill signals only it
        pids: dict[str, int] = {}
        try:
            assert proc.stdout is not None
            ready, _, _ = select.select([proc.stdout], [], [], start_timeout)
            line = proc.stdout.readline() if ready else ""
            if not line:
                err.seek(0)
                raise RigStartError("the drill's session did not start: "
                                     + err.read()[-2000:])
            announced = json.loads(line)
            # What the stand-in inherited from its launcher (and reset): the row says it.
            row["launcher_signals"] = announced.pop("inherited")
            pids = {k: int(v) for k, v in announced.items()}
            deadline = time.monotonic() + 5.0
            while not all(on() for on in actuators.values()) \
                    and time.monotonic() < deadline:
                time.sleep(0.002)
            before()
            t0 = time.monotonic()
            if action.startswith("group_"):
                sig = {"group_sigterm": signal.SIGTERM, "group_sighup": signal.SIGHUP,
                       "group_sigint": signal.SIGINT}[action]
                os.killpg(pids["parent"], sig)
            else:
                os.kill(pids[action.removeprefix("kill_")], signal.SIGKILL)
            off: dict[str, float] = {}
            while time.monotonic() - t0 < off_timeout and len(off) < len(actuators):
                for name, on in actuators.items():
                    if name not in off and not on():
                        off[name] = time.monotonic() - t0
                time.sleep(0.001)
            for name in actuators:
                row[f"{name}_off_after_s"] = off.get(name)
            row["torque_off_after_s"] = (max(off.values()) if len(off) == len(actuators)
                                         else None)
            # The loop exits after its stop; give it (and the others) time to finish.
            deadline = time.monotonic() + off_timeout
            while time.monotonic() < deadline and any(_alive(p) for p in pids.values()):
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(0.05)
            after()
            row["processes_left"] = sorted(k for k, p in pids.items() if _alive(p))
        finally:
            for pid in (*pids.values(), proc.pid):  # only what this drill started
                if _alive(pid):
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(5.0)
            if proc.stdout is not None:
                proc.stdout.close()
        err.seek(0)
        return err.read()


def _judged(row: dict[str, Any], log: str) -> dict[str, Any]:
    """How the torque went off, from the parent's log: the loop's last words (its stop
    phases) and whether the watchdog fired."""
    words = _last_words(log)
    row["loop_outcome"] = words
    row["watchdog_fired"] = "watchdog: the control loop" in log
    # Why it fired: the loop "died", or "stalled" (no period for the watchdog's timeout —
    # on a loaded machine a live loop can stall that long, and the watchdog rightly acts).
    row["watchdog_reason"] = ("died" if "watchdog: the control loop died" in log
                              else "stalled" if row["watchdog_fired"] else None)
    phases = set(words.get("stop_phases", ())) if words else set()
    row["stop"] = ("category 1 (hold, release, torque off)"
                   if {"hold", "release", "off"} <= phases and "cut" not in phases
                   else "category 0 (cut)" if "cut" in phases
                   else "watchdog failsafe" if row["watchdog_fired"]
                   else "none")
    return row


if __name__ == "__main__":  # the drill's parent program (see drill_parent)
    raise SystemExit(drill_parent(sys.argv[1], float(sys.argv[2])))
