"""The loop in its own process: a real-time session end to end, and what happens when the
process that started it dies, stops heartbeating or stops reading — and when the loop
process itself is killed while driving an (emulated) MX-106 over a real serial protocol."""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest

from exocore.bridges.dynamixel import Mx106Config
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig
from exocore.clock import MonotonicClock
from exocore.emulators.mx106 import Mx106Emulator
from exocore.runtime.loop import LoopConfig, StopConfig
from exocore.runtime.process import TERMINATION_SIGNALS, SessionProcess
from exocore.runtime.session_runtime import LimitOverrides, RuntimeConfig
from exocore.runtime.states import Fault, SessionState
from exocore.session import SessionConfig
from tests.support.runtime import FAST_PROCESS

SHORT = SessionConfig(duration=1.0, lead_in=0.5, lead_out=0.5)


def _wait_for(predicate, timeout: float, sp: SessionProcess | None = None,  # type: ignore[no-untyped-def]
              heartbeat: bool = True) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if sp is not None:
            if heartbeat:
                sp.heartbeat()
            sp.drain()
        time.sleep(0.02)
    return bool(predicate())


def test_a_real_time_session_runs_in_its_own_process_and_every_sample_arrives() -> None:
    chunks: list[np.ndarray] = []
    with SessionProcess(RuntimeConfig(session=SHORT)) as sp:
        sp.start()
        assert sp.pid is not None
        sp.send("start")
        result = sp.wait(timeout=60, on_samples=chunks.append)
    assert result is not None and result["state"] == "finished"
    samples = np.concatenate(chunks)
    periods = samples["period"]
    # Lossless: consecutive periods, except where a whole deadline was skipped (counted).
    gaps = np.diff(periods)
    assert np.all(gaps >= 1)
    assert int(np.sum(gaps - 1)) <= result["missed_deadlines"] * 1000
    assert samples["torque_on"][-1] == 0
    assert sp.latest() is not None


def test_the_loop_makes_itself_safe_when_its_host_goes_away(realtime_config: RuntimeConfig) -> None:
    sp = SessionProcess(realtime_config)
    sp.start()
    sp.send("start")
    assert _wait_for(lambda: sp.state is SessionState.RUNNING, 20, sp)
    sp._cmd.close()  # the host's end of the command pipe: as if the host had died
    sp._cmd = None
    assert _wait_for(lambda: not sp.alive(), 10)
    assert sp.fault is Fault.HOST_LOST
    assert sp.status[6] == 0  # TORQUE_ON
    sp.close()


def test_an_estop_sent_just_before_the_host_goes_is_what_the_session_records(
        realtime_config: RuntimeConfig) -> None:
    # A console that e-stops and exits at once (a therapist's E-STOP, then the server shut
    # down): the loop reads the e-stop before the pipe's end-of-file. It used to drop the
    # command with the end-of-file and record only ``host_lost``.
    sp = SessionProcess(realtime_config)
    sp.start()
    sp.send("start")
    assert _wait_for(lambda: sp.state is SessionState.RUNNING, 20, sp)
    sp.send("estop")
    sp._cmd.close()
    sp._cmd = None
    assert _wait_for(lambda: not sp.alive(), 15)
    result = sp.result(5.0)
    sp.close()
    assert result is not None, "the loop reported no outcome"
    assert (result["state"], result["fault"]) == ("estopped", "estop_command"), result
    assert "hold" in result["stop_phases"]  # the category-1 sequence, not a cut
    assert sp.status[6] == 0  # TORQUE_ON


def test_a_missing_heartbeat_stops_a_real_time_session(realtime_config: RuntimeConfig) -> None:
    with SessionProcess(realtime_config) as sp:
        sp.start()
        sp.send("start")
        assert _wait_for(lambda: sp.fault is Fault.HEARTBEAT, 10, sp, heartbeat=False), \
            (sp.state, sp.fault)
        assert sp.state is SessionState.FAULTED


def test_a_recorder_that_stops_reading_is_a_fault_not_a_silent_drop() -> None:
    cfg = RuntimeConfig(session=SessionConfig(duration=30.0), ring_seconds=0.5)
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("start")
        deadline = time.monotonic() + 10
        while sp.fault is Fault.NONE and time.monotonic() < deadline:
            sp.heartbeat()  # heartbeats keep coming; only the reading stops
            time.sleep(0.05)
        assert sp.fault is Fault.RECORDER_OVERFLOW
        kept = sp.drain()
        assert kept.size == sp.ring.capacity  # everything up to the overflow, nothing dropped
        # One sample per period run (a period skipped under load shows as a jump).
        assert np.all(np.diff(kept["period"]) >= 1)
        assert kept["period"][-1] - kept["period"][0] < 2 * kept.size
        code, flight = sp.flight.read()
        assert code == Fault.RECORDER_OVERFLOW and flight.size > 0


@pytest.mark.parametrize("protocol", [1, 2])
def test_the_watchdog_switches_the_servo_off_when_the_loop_process_is_killed(protocol: int
                                                                            ) -> None:
    """Protocol 1.0 has no bus watchdog: only the external watchdog can stop the servo."""
    with Mx106Emulator(protocol, MonotonicClock()) as emu:
        # The ankle at 35° (its rest); a pseudo-terminal to a Python emulator is slower
        # than a real bus, so the bridge declares a slower rate (safety factor 5); and
        # 2.0's own bus watchdog is off, so this tests ours alone.
        ankle = Mx106Config(port=emu.port, protocol=protocol, bus_watchdog=0.0,
                            zero_offset=emu.params.initial_position - math.radians(35.0),
                            safety_factor=5.0)
        cfg = RuntimeConfig(session=SessionConfig(duration=30.0), bridge="emulated_rig",
                            hardware=KneeAnkleHardwareConfig(ankle=ankle))
        # A Python emulator behind a pseudo-terminal answers in milliseconds, not the
        # microseconds of a real bus: the watchdog allows 0.5 s before it calls a stall.
        sp = SessionProcess(cfg, watchdog_timeout=0.5)
        try:
            sp.start()
            sp.send("start")
            # Torque on, as the loop reports it and as the servo's own register says.
            assert _wait_for(lambda: sp.status[6] == 1, 20, sp), (sp.state, sp.fault)
            assert _wait_for(lambda: emu.torque_enabled, 2, sp), (sp.state, sp.fault)
            assert sp.rate_hz > 0
            sp.kill()
            assert _wait_for(lambda: sp.watchdog_fired, 5)
            assert _wait_for(lambda: not emu.torque_enabled, 5)
        finally:
            sp.close()


def test_an_unhomed_servo_refuses_to_start_on_the_hardware_path() -> None:
    with Mx106Emulator(2, MonotonicClock()) as emu:
        ankle = Mx106Config(port=emu.port, protocol=2, zero_offset=None, safety_factor=5.0)
        cfg = RuntimeConfig(session=SessionConfig(duration=30.0), bridge="emulated_rig",
                            hardware=KneeAnkleHardwareConfig(ankle=ankle))
        sp = SessionProcess(cfg)
        try:
            sp.start()
            sp.send("start")
            _wait_for(lambda: False, 0.5, sp)
            assert sp.state is SessionState.IDLE, sp.fault
            assert not emu.torque_enabled
        finally:
            sp.close()
        result = sp.result(2.0)
        assert result is not None
        assert any("homed" in reason for _, reason in result["refusals"])


def test_close_after_a_failed_start_lets_the_real_error_through() -> None:
    """An unpicklable failsafe fails the watchdog's start; close() (here: the ``with``)
    must neither raise AssertionError over it nor leave the loop running."""
    sp = SessionProcess(RuntimeConfig(session=SHORT), failsafe=lambda: None)
    with pytest.raises(Exception) as info, sp:
        sp.start()
    assert not isinstance(info.value, AssertionError)
    assert "pickle" in f"{type(info.value).__name__} {info.value}".lower()
    assert not sp.alive()
    sp.close()  # twice is fine too


def test_close_waits_for_a_category_1_stop_longer_than_five_seconds() -> None:
    """A hold that never gets still (a band finer than one encoder count) releases only
    after ``hold_timeout`` (5 s), then ramps over ``release_time``: 6.5 s. close() waits
    for it (its bound comes from the stop configuration) instead of killing the loop."""
    stop = StopConfig(still_band=1e-4)
    cfg = RuntimeConfig(session=SessionConfig(duration=30.0), loop=LoopConfig(stop=stop))
    sp = SessionProcess(cfg)
    assert sp.stop_bound() == pytest.approx(stop.hold_timeout + stop.release_time + 2.0)
    sp.start()
    sp.send("start")
    assert _wait_for(lambda: sp.state is SessionState.LEAD_IN, 20, sp), \
        (sp.state, sp.fault, sp.result(0.1))
    _wait_for(lambda: False, 0.3, sp)
    sp.close()  # the loop sees its host gone: a category-1 stop of 6.5 s
    result = sp.result(1.0)
    assert result is not None, "the loop was killed before it finished its stop"
    assert result["fault"] == "host_lost"
    assert result["stop_phases"] == ["hold", "release", "off"]
    assert not sp.watchdog_fired


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_termination_signal_to_the_loop_is_a_controlled_stop_not_a_crash(sig: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    with SessionProcess(FAST_PROCESS) as sp:
        sp.start()
        # The handlers live in the children; this process's are untouched.
        assert {s: signal.getsignal(s) for s in before} == before
        assert os.getsid(sp.pid) == sp.pid and os.getsid(sp.watchdog_pid) == sp.watchdog_pid
        sp.send("start")
        assert _wait_for(lambda: sp.state is SessionState.LEAD_IN, 20, sp)
        os.kill(sp.pid, sig)
        result = sp.wait(timeout=20)
    assert result is not None
    assert result["fault"] == "terminated"
    assert signal.Signals(sig).name in result["message"]
    assert result["stop_phases"] == ["hold", "release", "off"]  # category 1, completed
    assert not sp.watchdog_fired


def test_a_termination_signal_to_the_watchdog_stops_the_session_and_it_keeps_watching(
) -> None:
    with SessionProcess(FAST_PROCESS) as sp:
        sp.start()
        sp.send("start")
        assert _wait_for(lambda: sp.state is SessionState.LEAD_IN, 20, sp)
        os.kill(sp.watchdog_pid, signal.SIGTERM)
        result = sp.wait(timeout=20)
        assert result is not None and result["fault"] == "terminated"
        assert result["stop_phases"] == ["hold", "release", "off"]


def test_the_loop_stops_the_session_when_its_watchdog_is_killed() -> None:
    with SessionProcess(FAST_PROCESS) as sp:
        sp.start()
        sp.send("start")
        assert _wait_for(lambda: sp.state is SessionState.LEAD_IN, 20, sp)
        os.kill(sp.watchdog_pid, signal.SIGKILL)
        result = sp.wait(timeout=20)
    assert result is not None and result["fault"] == "watchdog_lost"
    assert result["stop_phases"] == ["hold", "release", "off"]


@pytest.mark.parametrize("sig", TERMINATION_SIGNALS)
def test_a_loop_started_with_termination_signals_blocked_still_honours_them(sig: int) -> None:
    """A signal mask is inherited through fork and exec: a server thread that blocks the
    termination signals (event loops and thread pools do) would hand a loop that never sees
    SIGTERM. The loop and the watchdog unblock them first thing."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, TERMINATION_SIGNALS)
    try:
        sp = SessionProcess(FAST_PROCESS)
        sp.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    with sp:
        sp.send("start")
        assert _wait_for(lambda: sp.state is SessionState.LEAD_IN, 20, sp)
        os.kill(sp.pid, sig)
        result = sp.wait(timeout=20)
    assert result is not None and result["fault"] == "terminated", result
    assert result["stop_phases"] == ["hold", "release", "off"]


def test_a_host_that_ends_an_idle_session_on_purpose_leaves_it_stopped_not_host_lost(
        realtime_config: RuntimeConfig) -> None:
    """The console's Stop of a session that never started: the host says so
    (``release``), then closes the pipe; nothing moved, so nothing is a fault."""
    sp = SessionProcess(realtime_config)
    sp.start()
    sp.release()
    sp.close()
    result = sp.result(2.0)
    assert result is not None
    assert (result["state"], result["fault"], result["message"]) == ("stopped", "none", "")
    assert result["host_lost_at"] == {"period": None, "clock": None}
    assert sp.fault is Fault.NONE and not sp.watchdog_fired


def test_a_release_does_not_end_a_moving_leg_without_its_stop(
        realtime_config: RuntimeConfig) -> None:
    """Released or not, a host that goes while the leg moves is a lost host: a category-1
    stop, and the outcome says in which period the loop saw it."""
    sp = SessionProcess(realtime_config)
    sp.start()
    sp.send("start")
    assert _wait_for(lambda: sp.state is SessionState.RUNNING, 20, sp)
    sp.release()
    gone = time.perf_counter()
    sp.close()
    result = sp.result(2.0)
    assert result is not None
    assert (result["state"], result["fault"]) == ("faulted", "host_lost"), result
    assert result["stop_phases"] == ["hold", "release", "off"]
    seen, off = result["host_lost_at"], result["torque_off_at"]
    assert seen["period"] is not None and off["period"] > seen["period"]
    # The loop polls its pipe every period: it saw the end within its heartbeat timeout.
    heartbeat_timeout = LimitOverrides().heartbeat_timeout
    assert 0.0 <= seen["clock"] - gone <= heartbeat_timeout, seen["clock"] - gone


def test_the_loop_publishes_its_fault_message_the_moment_it_faults(
        realtime_config: RuntimeConfig) -> None:
    with SessionProcess(realtime_config) as sp:
        sp.start()
        assert sp.message() is None  # nothing to say yet
        sp.send("start")
        assert _wait_for(lambda: sp.fault is Fault.HEARTBEAT, 10, sp, heartbeat=False)
        got = sp.message()
        assert got is not None
        assert got[1] == "the heartbeat from the controlling console page or script stopped"


@pytest.mark.parametrize("legs", ["right", "both"])
def test_the_loop_publishes_each_refusal_as_it_happens(legs: str) -> None:
    """A refused command reaches the parent while the loop runs (not only in the outcome
    at its exit), numbered, in the loop's own words; both legs refusing for the same reason
    make one refusal, not one per leg."""
    cfg = RuntimeConfig.from_dict({**FAST_PROCESS.to_dict(),
                                   "session": {**FAST_PROCESS.session.to_dict(), "legs": legs}})
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("acknowledge")  # idle: nothing to acknowledge
        assert _wait_for(lambda: len(sp.refusals()) == 1, 20, sp)
        sp.send("resume")
        assert _wait_for(lambda: len(sp.refusals()) == 2, 20, sp)
        got = sp.refusals()
        assert [(n, c) for n, c, _, _ in got] == [(1, "acknowledge"), (2, "resume")]
        assert "nothing to acknowledge" in got[0][2] and not got[0][2].startswith("left")
        assert sp.refusals(after=1) == got[1:]
        assert sp.alive()  # published while it runs
        os.kill(sp.pid, signal.SIGTERM)  # type: ignore[arg-type]
        result = sp.wait(timeout=20)
    assert result is not None
    assert [c for c, _ in result["refusals"]] == ["acknowledge", "resume"]
