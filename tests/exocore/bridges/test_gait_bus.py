"""The hip–knee gait exoskeleton's bridge (:mod:`exocore.bridges.gait_hip_knee`) over its
real code path: canopen and python-can's host side on one shared bus (:class:`Cia402Bus`),
four series elastic joints (:class:`Cia402SeaJoint`), each with two AMT20s on SPI, against
the emulated rig (:mod:`exocore.emulators.gait_rig`): four emulated CiA 402 drives turning
the motor sides of the session's own series elastic legs, eight emulated encoders. Real time
(MonotonicClock): the drives' heartbeat watchdogs run on it."""

from __future__ import annotations

import math
import pickle
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from exocore.bridges.base import ActuatorBridge, BridgeError
from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.bus import bus_period_time
from exocore.bridges.cia402.sea_joint import Cia402SeaJoint
from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig, SeaDriveConfig
from exocore.clock import MonotonicClock
from exocore.config import from_dict
from exocore.emulators.gait_rig import GaitLegPlant, build_emulated_gait_rig
from exocore.models.sea import PAPER_STIFFNESS, SeaParams, spring_torques
from exocore.session import SessionConfig
from exocore.session.plan import build_session
from exocore.validation import ConfigError

#: the rig's configuration as the tests run it: an SLCAN interface name the host never opens
#: (the rig's bus is its own), the drives' watchdog generous for a loaded test machine
RIG = GaitHipKneeHardwareConfig(interface="slcan", channel="rig", heartbeat_timeout=0.3)


def _plants(legs: tuple[str, ...]) -> tuple[GaitLegPlant, ...]:
    session = SessionConfig(routine="gait", plant="sea", controller="antsmc",
                            legs="both" if len(legs) == 2 else legs[0])
    plan = build_session(session)
    out = []
    for lp in plan.legs:
        assert lp.compiled is not None
        out.append(GaitLegPlant(lp.compiled.deriv, lp.compiled.params, np.asarray(lp.x0)))
    return tuple(out)


@contextmanager
def _rig(legs: tuple[str, ...] = ("left", "right")
         ) -> Iterator[tuple[tuple[ActuatorBridge, ...], MonotonicClock]]:
    clock = MonotonicClock()
    bridges = build_emulated_gait_rig(RIG, legs, _plants(legs), PAPER_STIFFNESS, (20.0, 20.0),
                                      clock)
    opened: list[ActuatorBridge] = []
    try:
        for b in bridges:
            b.open()
            opened.append(b)
        yield bridges, clock
    finally:
        for b in opened:
            b.close()


def _periods(bridges: tuple[ActuatorBridge, ...], clock: MonotonicClock, n: int,
             tau: dict[tuple[int, int], float] | None = None) -> list[list]:
    period = bridges[0].capabilities.period
    out = []
    for _ in range(n):
        start = clock.now()
        readings = [b.read() for b in bridges]
        for i, b in enumerate(bridges):
            for j, joint in enumerate(b.joints):
                joint.command_torque((tau or {}).get((i, j), 0.0))
        out.append(readings)
        clock.sleep(max(0.0, period - (clock.now() - start)))
    return out


def _rig_of(bridges: tuple[ActuatorBridge, ...]):  # type: ignore[no-untyped-def]
    return bridges[0].rig  # type: ignore[attr-defined]


def test_the_bus_time_counts_every_drives_frames_once_a_sync() -> None:
    one = bus_period_time(1_000_000, 1)
    four = bus_period_time(1_000_000, 4)
    # one drive: RPDO1 4 B, SYNC, TPDO1 8 B, TPDO2 4 B, heartbeat 1 B → 445 bits with stuffing
    assert one == pytest.approx(1.2 * (5 * 47 + 8 * 17) / 1e6)
    # each further drive adds its RPDO1 and two TPDOs only (one SYNC and heartbeat for all)
    assert four - one == pytest.approx(3 * 1.2 * (3 * 47 + 8 * 16) / 1e6)


def test_four_drives_share_one_sync_a_period_whatever_order_the_legs_read_in() -> None:
    with _rig() as (bridges, clock):
        rig = _rig_of(bridges)
        before = {k: d.sync_count for k, d in rig.drives.items()}
        _periods(bridges, clock, 10)
        for k in ("left", "right"):
            bridges[1 if k == "left" else 0].read()  # right leg first this time
        after = {k: d.sync_count for k, d in rig.drives.items()}
        assert set(after) == {("left", "hip"), ("left", "knee"), ("right", "hip"),
                              ("right", "knee")}
        assert all(after[k] - before[k] == 11 for k in after), (before, after)
        assert all(d.nmt_state == "OPERATIONAL" for d in rig.drives.values())


def test_a_joints_torque_is_its_springs_deflection_from_the_two_encoders() -> None:
    with _rig(("left",)) as (bridges, clock):
        (bridge,) = bridges
        bridge.enable()
        readings = _periods(bridges, clock, 60, tau={(0, 0): 4.0, (0, 1): -2.0})
        plant = _rig_of(bridges).plants["left"]
        reading = readings[-1][0]
        x = plant.x
        true = spring_torques(np.ascontiguousarray(x), 0, 4, plant._p)
        count = 2.0 * math.pi / 4096  # [rad] one AMT20 count
        for j in range(2):
            k = PAPER_STIFFNESS[j]
            assert reading.q[j] == pytest.approx(x[j], abs=count)
            assert reading.q_redundant[j] == pytest.approx(x[4 + j], abs=count)
            # K (θ − q) from two 12-bit reads: within two counts of the spring's torque
            assert reading.tau[j] == pytest.approx(k * (reading.q_redundant[j] - reading.q[j]))
            assert reading.tau[j] == pytest.approx(true[j], abs=2.0 * k * count)
        assert math.isnan(reading.qd[0])  # no link velocity sensor: the loop observes it


def test_a_positive_torque_turns_only_its_own_joint_towards_plus_q() -> None:
    with _rig() as (bridges, clock):
        rig = _rig_of(bridges)
        bridges[1].enable()  # the right leg only
        start = {k: d.position for k, d in rig.drives.items()}
        _periods(bridges, clock, 40, tau={(1, 1): 3.0})
        moved = {k: d.position - start[k] for k, d in rig.drives.items()}
        assert rig.drives[("right", "knee")].state == o.OPERATION_ENABLED
        assert rig.drives[("left", "knee")].state == o.SWITCH_ON_DISABLED
        assert rig.drives[("right", "knee")].applied_torque == pytest.approx(3.0, abs=0.02)
        assert moved[("right", "knee")] > 0.02
        assert all(rig.drives[k].applied_torque == 0.0 for k in rig.drives
                   if k != ("right", "knee"))


def test_a_drive_emcy_stops_its_joint_naming_the_drive_and_the_code() -> None:
    with _rig() as (bridges, clock):
        for b in bridges:
            b.enable()
        _periods(bridges, clock, 12, tau={(0, 0): 2.0, (1, 0): 2.0})
        rig = _rig_of(bridges)
        rig.drives[("right", "hip")].inject_emcy(0x2310)
        with pytest.raises(BridgeError) as err:
            _periods(bridges, clock, 3)
        assert err.value.code == "hardware_error" and err.value.joint == "hip"
        assert "drive 3: EMCY 0x2310 (continuous over-current)" in str(err.value)
        assert rig.drives[("right", "hip")].applied_torque == 0.0


def test_a_silent_host_loses_every_drive_to_its_heartbeat_watchdog() -> None:
    with _rig() as (bridges, clock):
        for b in bridges:
            b.enable()
        _periods(bridges, clock, 12, tau={(0, 0): 2.0, (1, 1): 2.0})
        rig = _rig_of(bridges)
        assert rig.drives[("left", "hip")].applied_torque > 0.0
        clock.sleep(3.0 * RIG.heartbeat_timeout)  # the loop stalls: no heartbeats
        for drive in rig.drives.values():
            assert drive.heartbeat_lost and drive.applied_torque == 0.0
        with pytest.raises(BridgeError) as err:
            _periods(bridges, clock, 4)
        assert err.value.code == "hardware_error" and "0x8130" in str(err.value)


def test_the_tolerance_is_the_springs_winding_at_peak_torque_plus_the_encoders() -> None:
    with _rig(("right",)) as (bridges, _clock):
        joints = bridges[0].joints
        assert all(isinstance(j, Cia402SeaJoint) for j in joints)
        caps = bridges[0].capabilities
        assert caps.sensors == ("position", "torque") and caps.needs_homing
        assert caps.device_watchdog
        for j, k in enumerate(PAPER_STIFFNESS):
            # 28 N·m peak / K + 0.01 rad, + the joint's turn during one encoder read
            assert caps.redundancy_tolerance[j] == pytest.approx(28.0 / k + 0.01, abs=3e-3)


def test_closing_the_last_leg_stops_the_emulated_drives() -> None:
    with _rig() as (bridges, clock):
        rig = _rig_of(bridges)
        drives = list(rig.drives.values())
        _periods(bridges, clock, 3)
        bridges[0].close()
        assert rig.drives  # the right leg still runs on the bus
        _periods(bridges[1:], clock, 3)
    assert not rig.drives and all(d.applied_torque == 0.0 for d in drives)


@pytest.mark.parametrize(("document", "field"), [
    ({"left_knee": {"node_id": 1}}, "left_knee.node_id"),
    ({"host_id": 3}, "right_hip.node_id"),
    ({"right_knee": {"node_id": 4, "motor_encoder": {"spi_bus": 1, "spi_device": 2},
                     "link_encoder": {"spi_bus": 0, "spi_device": 1}}},
     "right_knee.link_encoder"),
    ({"bitrate": 300_000}, "bitrate"),
    ({"heartbeat_timeout": 0.005}, "heartbeat_timeout"),
    ({"left_hip": {"motor_sign": 0}}, "left_hip.motor_sign"),
    ({"left_hip": {"motor_encoder": {"sign": 2}}}, "left_hip.motor_encoder.sign"),
    ({"channel": ""}, "channel"),
])
def test_a_bad_gait_hardware_setting_is_refused_naming_the_field(document: dict, field: str
                                                                ) -> None:
    with pytest.raises(ConfigError) as err:
        from_dict(GaitHipKneeHardwareConfig, document)
    assert err.value.field == field, err.value


def test_the_gait_hardware_defaults_are_four_drives_and_eight_chip_selects() -> None:
    cfg = GaitHipKneeHardwareConfig()
    joints: list[SeaDriveConfig] = [cfg.joint(leg, j) for leg in ("left", "right")
                                    for j in ("hip", "knee")]
    assert [j.node_id for j in joints] == [1, 2, 3, 4]
    where = {(e.spi_bus, e.spi_device) for j in joints
             for e in (j.motor_encoder, j.link_encoder)}
    assert len(where) == 8
    # both legs at 1 Mbit/s: eight encoder reads (2.64 ms) hide the four drives' bus time
    # (1.41 ms), twice
    assert 1.0 / cfg.loop_period(("left", "right")) == pytest.approx(189.0, rel=0.05)
    assert 1.0 / cfg.loop_period(("left",)) == pytest.approx(379.0, rel=0.05)
    assert cfg.failsafe(("left",)) is not None and len(cfg.failsafe(("left",)).actions) == 2
    assert RIG.failsafe(("left",)) is None  # SLCAN: the drives' own watchdogs
    pickle.dumps(cfg.failsafe(("left", "right")))  # it crosses to the watchdog process
    assert SeaParams().stiffness == PAPER_STIFFNESS


def test_the_bus_io_time_per_period() -> None:
    # Printed for the hardware notes (docs/hardware.md): both legs' period, the bus's send
    # + wait for four drives' TPDOs, and the whole read with the eight encoders.
    with _rig() as (bridges, clock):
        for b in bridges:
            b.enable()
        bus = bridges[0].joints[0]._bus  # type: ignore[attr-defined]
        first = len(bus.io_times)
        reads = []
        period = bridges[0].capabilities.period
        for _ in range(300):
            start = clock.now()
            for b in bridges:
                b.read()
            reads.append(clock.now() - start)
            for b in bridges:
                for joint in b.joints:
                    joint.command_torque(0.5)
            clock.sleep(max(0.0, period - (clock.now() - start)))
        io = np.array(list(bus.io_times)[first:])
        assert io.size == 300 and np.isfinite(io).all()
        whole = np.array(reads)
        print(f"period {1e3 * period:.2f} ms; bus I/O p50 {1e3 * np.median(io):.2f} ms, p99 "
              f"{1e3 * np.percentile(io, 99):.2f} ms; both legs' read p50 "
              f"{1e3 * np.median(whole):.2f} ms, p99 {1e3 * np.percentile(whole, 99):.2f} ms")


def test_a_frozen_motor_side_encoder_is_caught_by_the_drives_own_motor_encoder() -> None:
    # One shaft, two encoders: the motor-side AMT20 and the drive's 0x6064 through the
    # gear. Frozen, the AMT20 parts from the drive's reading as the motor turns, and the
    # joint stops the leg once they differ by more than the shaft tolerance.
    with _rig(("left",)) as (bridges, clock):
        bridges[0].enable()
        _periods(bridges, clock, 20, tau={(0, 1): 3.0})
        rig = _rig_of(bridges)
        rig.encoder("left", "knee", "motor").freeze()
        frozen = rig.plants["left"].motor(1)
        with pytest.raises(BridgeError) as err:
            _periods(bridges, clock, 200, tau={(0, 1): 3.0})
        assert err.value.code == "hardware_error" and err.value.joint == "knee"
        assert "motor-side encoder and drive 2's motor encoder disagree" in str(err.value)
        knee = bridges[0].joints[1]
        period = bridges[0].capabilities.period
        moved = abs(rig.plants["left"].motor(1) - frozen)
        # caught within the shaft's tolerance at its present speed, one period's turn on
        assert moved <= knee.shaft_tolerance(  # type: ignore[attr-defined]
            rig.plants["left"].motor_speed(1), period) + abs(
            rig.plants["left"].motor_speed(1)) * period + 2 * 2 * math.pi / 4096
