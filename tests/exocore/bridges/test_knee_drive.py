"""The CiA 402 knee joint (:class:`Cia402Joint`) end to end over real transports: python-can's
SLCAN interface on a pseudo-terminal to the emulated SLCAN adapter, the emulated FHA-14C-100
drive behind it, and the emulated AMT203 on the link reading the drive's output angle. Real
time (MonotonicClock) throughout: the drive's heartbeat watchdog runs on it."""

from __future__ import annotations

import math
import pickle
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import can
import numpy as np
import pytest

from exocore.bridges.amt203 import Amt203, Amt203Config
from exocore.bridges.base import BridgeError
from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.drive import Cia402DriveConfig
from exocore.bridges.cia402.joint import (
    Cia402Failsafe,
    Cia402Joint,
    Cia402JointConfig,
    can_period_time,
    open_can_bus,
)
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, KneeConfig
from exocore.clock import MonotonicClock
from exocore.config import from_dict
from exocore.emulators.amt203 import Amt203Emulator
from exocore.emulators.cia402_drive import Cia402DriveEmulator, LoadParams
from exocore.emulators.rig import EmulatedKneeDrive
from exocore.validation import ConfigError

PERIOD = 0.02  # [s] a pty and Python emulators answer in milliseconds, not the bus's 0.45 ms
NODE = 2


@contextmanager
def _knee(motor_sign: int = 1, link_offset: float = 0.0
          ) -> Iterator[tuple[Cia402Joint, EmulatedKneeDrive, MonotonicClock]]:
    clock = MonotonicClock()
    # an unloaded link at 0 rad (the rig's seated shank hangs at −90° under gravity)
    emulated = EmulatedKneeDrive(clock, NODE, LoadParams(inertia=0.05, damping=2.0))
    encoder = Amt203Emulator(clock, lambda t: link_offset + emulated.angle(t))
    # replies wait up to 60 % of the period: a loaded test machine holds the emulators'
    # threads for several ms now and then, and a reply later than the window is counted late
    drive = Cia402DriveConfig(node_id=NODE, period=PERIOD, heartbeat_every=2,
                              heartbeat_timeout=0.2, reply_window=0.6 * PERIOD)
    joint = Cia402Joint("knee", lambda: open_can_bus("slcan", emulated.start(), 1_000_000),
                        # the link encoder is mounted the same way round as the motor; its
                        # read may wait out a GIL switch (5 ms) behind the emulators' threads
                        Amt203(encoder, clock, Amt203Config(sign=float(motor_sign),
                                                            timeout=0.05)),
                        clock, drive,
                        # late TPDOs tolerated as on the rig (a loaded machine's stalls)
                        Cia402JointConfig(motor_sign=motor_sign, max_missed=10))
    try:
        joint.open()
        yield joint, emulated, clock
    finally:
        joint.close()
        emulated.stop()


def _periods(joint: Cia402Joint, clock: MonotonicClock, n: int, tau: float = 0.0) -> list:
    readings = []
    for _ in range(n):
        start = clock.now()
        readings.append(joint.read())
        joint.command_torque(tau)
        clock.sleep(max(0.0, PERIOD - (clock.now() - start)))
    return readings


def _drive(emulated: EmulatedKneeDrive) -> Cia402DriveEmulator:
    assert emulated.drive is not None
    return emulated.drive


def test_enable_reaches_operation_enabled_and_torque_off_leaves_it() -> None:
    with _knee() as (joint, emulated, clock):
        drive = _drive(emulated)
        assert drive.state == o.SWITCH_ON_DISABLED and drive.nmt_state == "OPERATIONAL"
        joint.enable_torque()
        _periods(joint, clock, 8, tau=2.0)
        assert drive.state == o.OPERATION_ENABLED
        assert drive.applied_torque == pytest.approx(2.0, abs=0.01)
        joint.disable_torque()
        _periods(joint, clock, 2, tau=2.0)
        assert drive.state == o.SWITCH_ON_DISABLED and drive.applied_torque == 0.0


@pytest.mark.parametrize("sign", [1, -1])
def test_a_positive_torque_turns_the_knee_towards_plus_q_for_either_motor_sign(sign: int
                                                                                ) -> None:
    with _knee(motor_sign=sign) as (joint, emulated, clock):
        joint.enable_torque()
        q0 = joint.read().position
        readings = _periods(joint, clock, 40, tau=3.0)
        drive = _drive(emulated)
        assert math.copysign(1.0, drive.applied_torque) == sign  # the drive's own direction
        assert readings[-1].position - q0 > 0.02  # [rad] the link moved towards +q
        # a period whose TPDOs came late on this loaded machine reads NaN, never stale
        last = [r for r in readings if math.isfinite(r.velocity)][-1]
        assert last.velocity > 0.0 and last.torque == pytest.approx(3.0, abs=0.01)


def test_homing_puts_the_motor_angle_through_the_gear_on_the_link_angle() -> None:
    # the link encoder reads 0.3 rad where the drive's incremental encoder counts from 0
    with _knee(link_offset=0.3) as (joint, emulated, clock):
        assert joint.link_angle == pytest.approx(0.3, abs=2e-3)
        assert joint.motor_angle == pytest.approx(joint.link_angle, abs=1e-9)
        joint.enable_torque()
        _periods(joint, clock, 40, tau=3.0)
        joint.disable_torque()
        _periods(joint, clock, 60)  # the link's damping brings it to rest
        moved = _drive(emulated).position
        assert moved > 0.02 and abs(_drive(emulated).velocity) < 1e-3
        count = 2.0 * math.pi / 4096  # [rad] the link encoder's resolution
        # after the move both still agree, within a link count, and the motor angle is the
        # true link angle to within the homing's one count
        assert joint.motor_angle == pytest.approx(joint.link_angle, abs=count)
        assert joint.motor_angle == pytest.approx(0.3 + moved, abs=count)


def test_a_drive_emcy_is_a_bridge_error_naming_the_code() -> None:
    with _knee() as (joint, emulated, clock):
        joint.enable_torque()
        _periods(joint, clock, 8, tau=2.0)
        _drive(emulated).inject_emcy(0x2310)
        with pytest.raises(BridgeError) as err:
            _periods(joint, clock, 3, tau=2.0)
        assert err.value.code == "hardware_error" and err.value.joint == "knee"
        assert "EMCY 0x2310 (continuous over-current)" in str(err.value)
        assert _drive(emulated).applied_torque == 0.0


def test_a_silent_host_loses_the_drive_to_its_heartbeat_watchdog() -> None:
    with _knee() as (joint, emulated, clock):
        joint.enable_torque()
        _periods(joint, clock, 8, tau=2.0)
        drive = _drive(emulated)
        assert drive.applied_torque > 0.0
        threading.Event().wait(0.5)  # the loop stalls: no heartbeat for 2.5 timeouts
        assert drive.heartbeat_lost and drive.applied_torque == 0.0
        assert drive.state == o.SWITCH_ON_DISABLED
        with pytest.raises(BridgeError) as err:
            _periods(joint, clock, 4, tau=2.0)
        assert "EMCY 0x8130 (life guard or heartbeat error)" in str(err.value)


def test_an_unplugged_adapter_is_a_link_lost_bridge_error() -> None:
    with _knee() as (joint, emulated, clock):
        _periods(joint, clock, 3)
        assert emulated.adapter is not None
        emulated.adapter.unplug()
        with pytest.raises(BridgeError) as err:
            _periods(joint, clock, 3)
        assert err.value.code == "link_lost" and err.value.joint == "knee"


def test_the_drive_io_time_per_period(capsys: pytest.CaptureFixture[str]) -> None:
    """Not a timed assertion: the figure, for the record (the bench's p50/p99)."""
    with _knee() as (joint, _emulated, clock):
        joint.enable_torque()
        _periods(joint, clock, 200, tau=1.0)
        io = np.array(joint.io_times[-200:]) * 1e3
    p50, p99 = np.percentile(io, [50, 99])
    with capsys.disabled():
        print(f"\nknee drive I/O per period over the pty SLCAN: p50 {p50:.2f} ms, "
              f"p99 {p99:.2f} ms ({io.size} periods; the bus alone: "
              f"{can_period_time(1_000_000) * 1e3:.2f} ms at 1 Mbit/s)")
    assert p50 > 0.0


def test_the_socketcan_failsafe_disables_the_drive_over_a_bus_of_its_own() -> None:
    """Run here on python-can's in-process virtual bus (no vcan on this machine): the
    failsafe's SDO path, pickled as the watchdog receives it."""
    clock = MonotonicClock()
    wire = f"fs-{uuid.uuid4()}"
    drive = Cia402DriveEmulator(can.Bus(interface="virtual", channel=wire), clock, node_id=NODE)
    drive.start()
    try:
        drive._on_controlword(o.CMD_SHUTDOWN)
        drive._on_controlword(o.CMD_ENABLE_OPERATION)
        assert drive.state == o.OPERATION_ENABLED
        failsafe = pickle.loads(pickle.dumps(Cia402Failsafe("virtual", wire, 1_000_000, NODE)))
        failsafe()
        assert drive.state == o.SWITCH_ON_DISABLED and drive.nmt_state == "PRE-OPERATIONAL"
    finally:
        drive.stop()


def test_knee_configuration_is_validated_with_field_and_range() -> None:
    with pytest.raises(ConfigError) as err:
        from_dict(KneeConfig, {"node_id": 0})
    assert err.value.field == "node_id" and "1" in str(err.value) and "127" in str(err.value)
    with pytest.raises(ConfigError) as err:
        KneeConfig(bitrate=300_000)
    assert err.value.field == "bitrate" and "1000000" in str(err.value)
    with pytest.raises(ConfigError) as err:
        KneeConfig(node_id=5, host_id=5)
    assert err.value.field == "host_id"
    with pytest.raises(ConfigError) as err:
        from_dict(KneeConfig, {"interface": "pcan"})
    assert err.value.field == "interface"
    with pytest.raises(ConfigError) as err:
        KneeAnkleHardwareConfig(knee=KneeConfig(heartbeat_timeout=0.002))
    assert err.value.field == "knee.heartbeat_timeout" and "65 s" in str(err.value)


def test_the_loop_rate_is_the_slower_of_the_mx106_and_the_can_bus() -> None:
    fast_ankle = KneeAnkleHardwareConfig()
    assert 1.0 / fast_ankle.loop_period() == pytest.approx(
        min(fast_ankle.ankle.rate_hz, fast_ankle.knee.rate_hz()))
    slow_bus = KneeAnkleHardwareConfig(knee=KneeConfig(bitrate=125_000))
    assert slow_bus.knee.rate_hz() < slow_bus.ankle.rate_hz
    assert 1.0 / slow_bus.loop_period() == pytest.approx(slow_bus.knee.rate_hz())
    # 445 bits a period (RPDO1, SYNC, TPDO1, TPDO2, heartbeat, with 20 % stuffing)
    assert can_period_time(125_000) == pytest.approx(445.2 / 125_000)


def test_the_motor_encoder_through_the_gear_is_the_knees_second_position_sensor() -> None:
    """Each reading carries the motor's angle as the second position (the supervisor's
    sensor_disagree judges it against the link's with the declared tolerance); frozen on
    the drive while the knee moves, the two part beyond the tolerance."""
    with _knee() as (joint, emulated, clock):
        # the configured 15 mrad plus a period at the FHA-14C's top speed (58 r/min)
        assert joint.redundancy_tolerance == pytest.approx(0.015 + PERIOD * 58 * math.pi / 30)
        joint.enable_torque()
        moving = [r for r in _periods(joint, clock, 40, tau=3.0)
                  if math.isfinite(r.redundant_position)]
        assert moving and all(abs(r.redundant_position - r.position) < 0.005 for r in moving)
        _drive(emulated).freeze_motor_encoder()
        after = [r for r in _periods(joint, clock, 60, tau=3.0)
                 if math.isfinite(r.redundant_position)]
        assert after[-1].position - after[-1].redundant_position > joint.redundancy_tolerance
