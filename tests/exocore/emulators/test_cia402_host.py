"""The host-side CiA 402 drive (configure by SDO with read-back, then one non-blocking period
at a time) against the emulated FHA-14C-100 drive on the virtual bus and on a ManualClock."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can
import canopen
import pytest

from exocore.bridges.base import BridgeError
from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.drive import Cia402Drive, Cia402DriveConfig
from exocore.bridges.cia402.objects import FHA_14C_100_DRIVE, Fha14cDrive
from exocore.clock import ManualClock
from exocore.emulators.cia402_drive import Cia402DriveEmulator

NODE = 3
PERIOD = 0.01  # [s] (the reply window is a period: room for a loaded test machine)


@contextmanager
def _setup(drive: Fha14cDrive = FHA_14C_100_DRIVE, configure: bool = True
           ) -> Iterator[tuple[Cia402Drive, Cia402DriveEmulator, ManualClock]]:
    clock = ManualClock()
    channel = f"can-{uuid.uuid4()}"
    emulator = Cia402DriveEmulator(can.Bus(interface="virtual", channel=channel), clock,
                                   node_id=NODE, drive=drive)
    emulator.start(poll_interval=None)
    network = canopen.Network(can.Bus(interface="virtual", channel=channel))
    network.NOTIFIER_CYCLE = 0.05
    network.connect()
    # a reply window long enough for a loaded test machine; cycle() returns as soon as both
    # TPDOs are in, and the ManualClock does not move while it waits
    config = Cia402DriveConfig(node_id=NODE, period=PERIOD, heartbeat_every=2,
                               heartbeat_timeout=0.05, reply_window=PERIOD)
    host = Cia402Drive(network, clock, config)
    host._node.sdo.RESPONSE_TIMEOUT = 2.0
    try:
        if configure:
            host.configure()
            host.start()
        yield host, emulator, clock
    finally:
        network.disconnect()
        emulator.stop()


def _eventually(condition: Callable[[], bool], timeout: float = 2.0) -> bool:
    waiter = threading.Event()
    for _ in range(int(timeout / 0.005)):
        if condition():
            return True
        waiter.wait(0.005)
    return condition()


def _run(host: Cia402Drive, clock: ManualClock, emulator: Cia402DriveEmulator, torque: float,
         n: int) -> list:
    readings = []
    for _ in range(n):
        clock.advance(PERIOD)
        emulator.poll()
        readings.append(host.cycle(torque))
    return readings


def test_configure_reads_back_and_enable_steps_one_transition_a_period() -> None:
    with _setup() as (host, emulator, clock):
        host.enable()
        states = [r.state for r in _run(host, clock, emulator, 5.0, 5)]
        assert emulator.nmt_state == "OPERATIONAL"  # (frames are handled in order)
        # the reading shows the state after the SYNC that applied this period's controlword
        assert states[:3] == ["READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"]
        assert all(r.complete for r in _run(host, clock, emulator, 5.0, 3))


def test_a_commanded_torque_moves_the_joint_as_tau_t2_over_2j() -> None:
    with _setup() as (host, emulator, clock):
        host.enable()
        while _run(host, clock, emulator, 0.0, 1)[0].state != "OPERATION ENABLED":
            pass
        start = emulator.position
        tau = FHA_14C_100_DRIVE.torque_for(FHA_14C_100_DRIVE.permille_for(4.0))
        synced = emulator.sync_count - host.periods
        readings = _run(host, clock, emulator, 4.0, 101)
        # every SYNC sent has been handled (the last reply may have been late on a busy box)
        assert _eventually(lambda: emulator.sync_count - host.periods == synced)
        assert readings[-1].torque == pytest.approx(tau)
        t = 100 * PERIOD  # the first SYNC applies the torque; 100 periods of it follow
        expected = tau * t * t / (2.0 * 0.20)
        assert emulator.position - start == pytest.approx(expected, rel=1e-9)
        assert readings[-1].position == pytest.approx(start + expected, abs=2e-5)
        assert readings[-1].velocity == pytest.approx(tau * t / 0.20, rel=1e-3)


def test_disable_turns_the_torque_off_at_the_next_sync() -> None:
    with _setup() as (host, emulator, clock):
        host.enable()
        _run(host, clock, emulator, 3.0, 6)
        assert emulator.applied_torque > 0.0
        host.disable()
        reading = _run(host, clock, emulator, 3.0, 1)[0]
        assert reading.state == "SWITCH ON DISABLED"
        assert reading.torque == 0.0 and emulator.applied_torque == 0.0


def test_an_emcy_fault_is_reported_and_reset() -> None:
    with _setup() as (host, emulator, clock):
        host.enable()
        _run(host, clock, emulator, 3.0, 6)
        emulator.inject_emcy(0x2310)
        reading = _run(host, clock, emulator, 3.0, 1)[0]
        assert reading.state == "FAULT" and reading.torque == 0.0
        assert reading.fault == "drive 3: EMCY 0x2310 (continuous over-current), register 0x03"
        host.reset_fault()
        states = [r.state for r in _run(host, clock, emulator, 3.0, 8)]
        assert "SWITCH ON DISABLED" in states and states[-1] == "OPERATION ENABLED"
        assert host.fault is None


def test_a_stalled_host_loses_the_drive_to_its_watchdog(caplog: pytest.LogCaptureFixture
                                                        ) -> None:
    with _setup() as (host, emulator, clock):
        host.enable()
        _run(host, clock, emulator, 3.0, 12)
        clock.advance(0.2)  # the loop stalls: no heartbeat, no SYNC
        emulator.poll()
        assert emulator.heartbeat_lost and emulator.applied_torque == 0.0
        assert emulator.state == "SWITCH ON DISABLED"
        with caplog.at_level("WARNING", logger="exocore.bridges.cia402.drive"):
            reading = host.cycle(3.0)  # the drive went PRE-OPERATIONAL: no TPDOs now
        assert not reading.complete
        # the EMCY arrived; this period's heartbeat already cleared it again (EMCY 0x0000)
        assert "drive 3: EMCY 0x8130 (life guard or heartbeat error), register 0x11" in \
            caplog.text
        assert emulator.state == "SWITCH ON DISABLED" and emulator.applied_torque == 0.0


def test_configure_refuses_a_drive_with_another_gear_ratio() -> None:
    with _setup(drive=Fha14cDrive(gear_ratio=50), configure=False) as (host, _emulator, _clock):
        with pytest.raises(BridgeError) as refused:
            host.configure()
        assert refused.value.code == "hardware_error" and "0x6091" in str(refused.value)


def test_bad_torque_and_config_are_refused() -> None:
    with _setup() as (host, _emulator, _clock):
        with pytest.raises(BridgeError) as refused:
            host.cycle(25.0)
        assert refused.value.code == "out_of_range"
    with pytest.raises(ValueError) as bad:
        Cia402DriveConfig(heartbeat_every=50, heartbeat_timeout=0.05)
    assert "heartbeat_timeout" in str(bad.value)
    assert o.MODE_CYCLIC_SYNC_TORQUE in o.TORQUE_MODES
