"""The hip–knee gait exoskeleton of paper 001 as a hardware bridge.

Four series elastic joints (both legs' hips and knees), each a Harmonic Drive FHA-14C-100 on a
CiA 402 servo drive, a torsional spring, and two AMT20 encoders (motor side and link side;
:class:`~exocore.bridges.cia402.sea_joint.Cia402SeaJoint`). The four drives share one CAN bus
(:class:`~exocore.bridges.cia402.bus.Cia402Bus`: one SYNC a period for all of them); the eight
encoders sit on SPI, one chip select each. The runtime runs one bridge per leg
(:func:`gait_leg_bridges`); a one-leg session opens that leg's two drives only (the other
leg's stay pre-operational, no torque).

Each joint's torque is its spring's: K (θ − q) with the stiffness of the session's
:class:`~exocore.models.sea.SeaParams` (paper 001 §6.2 by default: 10 and 30 N·m/°), so the
model the controller and the simulator use and the figure the bridge multiplies by are one.
The motor-side encoder is the joint's second position sensor: the supervisor's
``sensor_disagree`` (category 0) when it parts from the link encoder by more than the spring
winds at the actuator's peak torque plus both encoders' accuracy.

Rate: 1 / (safety factor × the longer of the bus time of one period with the session's drives
and every joint's two encoder reads): a joint reads its encoders while the drives' TPDOs are
on the wire (:mod:`exocore.bridges.cia402.bus`) —
:meth:`GaitHipKneeHardwareConfig.loop_period`; every drive's 0x1006 is set to it.

What is real and what needs hardware: as for the knee–ankle bridge (docs/hardware.md). The
SPI links (Linux spidev) and a real bus are untested here; the rehearsal rig
(``bridge = "emulated_gait_rig"``, :mod:`exocore.emulators.gait_rig`) runs this module's code
against four emulated drives and eight emulated encoders. This module imports no emulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import can

from exocore.bridges.amt203 import Amt203, Amt203Config, SpidevTransport
from exocore.bridges.base import ActuatorBridge, CombinedFailsafe, SpiTransport
from exocore.bridges.cia402.bus import Cia402Bus, bus_period_time
from exocore.bridges.cia402.drive import Cia402DriveConfig
from exocore.bridges.cia402.joint import Cia402Failsafe, heartbeat_every, open_can_bus
from exocore.bridges.cia402.sea_joint import Cia402SeaJoint, SeaJointConfig
from exocore.bridges.knee_ankle import CAN_BITRATES
from exocore.clock import Clock
from exocore.config import Section, check_fields, param
from exocore.validation import ConfigError

#: the joints in the order the runtime's legs and the model have them
GAIT_JOINTS = ("hip", "knee")
GAIT_LEGS = ("left", "right")


@dataclass(frozen=True, slots=True)
class EncoderConfig:
    """One AMT20 on SPI."""

    spi_bus: int = param(0, 0, 255, "", "Linux spidev bus")
    spi_device: int = param(0, 0, 255, "", "Linux spidev chip select")
    sign: int = param(1, -1, 1, "", "model = sign · counts angle + offset (1 or -1)")
    offset: float = param(0.0, -6.283185307179586, 6.283185307179586, "rad",
                          "model angle at count 0 (from a calibration)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.sign not in (1, -1):
            raise ConfigError("sign", f"sign = {self.sign!r} is not one of 1, -1")

    @property
    def amt_config(self) -> Amt203Config:
        return Amt203Config(sign=float(self.sign), offset=self.offset)


def _enc(bus: int, device: int) -> Callable[[], EncoderConfig]:
    return lambda: EncoderConfig(spi_bus=bus, spi_device=device)


@dataclass(frozen=True, slots=True)
class SeaDriveConfig:
    """One series elastic joint: its drive's node-ID, its two encoders."""

    node_id: int = param(1, 1, 127, "", "the drive's CANopen node-ID")
    motor_sign: int = param(1, -1, 1, "", "1: positive drive torque turns the joint "
                                          "towards +q; -1 otherwise")
    motor_encoder: EncoderConfig = param(factory=EncoderConfig,
                                         doc="the AMT20 on the actuator's output")
    link_encoder: EncoderConfig = param(factory=_enc(0, 1), doc="the AMT20 on the link")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.motor_sign not in (1, -1):
            raise ConfigError("motor_sign", f"motor_sign = {self.motor_sign!r} is not one "
                                            "of 1, -1")


def _joint(node: int, bus: int, first: int) -> Callable[[], SeaDriveConfig]:
    return lambda: SeaDriveConfig(node_id=node, motor_encoder=EncoderConfig(bus, first),
                                  link_encoder=EncoderConfig(bus, first + 1))


@dataclass(frozen=True, slots=True)
class GaitHipKneeHardwareConfig(Section):
    """The gait exoskeleton's CAN bus, its four drives and eight encoders."""

    interface: Literal["socketcan", "slcan"] = param(
        "socketcan", doc="CAN adapter: socketcan (a Linux CAN interface) or slcan (a USB "
                         "serial adapter speaking Lawicel SLCAN)")
    channel: str = param("can0", doc="socketcan: the interface name (can0); slcan: the "
                                     "adapter's serial port (/dev/ttyACM0)")
    bitrate: int = param(1_000_000, 10_000, 1_000_000, "bit/s",
                         "CAN bit rate (socketcan: the interface's, set with ip link)")
    host_id: int = param(127, 1, 127, "", "the node-ID the host's heartbeat carries")
    heartbeat_timeout: float = param(0.1, 0.002, 65.0, "s",
                                     "the drives' watchdog on the host heartbeat (0x1016)")
    safety_factor: float = param(2.0, 1.0, 100.0, "", "on one period's bus time + encoder "
                                                      "reads, for the rate")
    left_hip: SeaDriveConfig = param(factory=_joint(1, 0, 0), doc="left hip")
    left_knee: SeaDriveConfig = param(factory=_joint(2, 0, 2), doc="left knee")
    right_hip: SeaDriveConfig = param(factory=_joint(3, 1, 0), doc="right hip")
    right_knee: SeaDriveConfig = param(factory=_joint(4, 1, 2), doc="right knee")
    encoder_accuracy: float = param(0.01, 0.0, 0.5, "rad",
                                    "both encoders' errors across a spring together (counts, "
                                    "eccentricity, backlash), for the sensor_disagree "
                                    "tolerance")
    assume_homed: bool = param(True, doc="the encoders' zeros come from an earlier "
                                         "calibration")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.bitrate not in CAN_BITRATES:
            raise ConfigError("bitrate", f"bitrate = {self.bitrate} bit/s is not one of "
                              f"{', '.join(str(b) for b in CAN_BITRATES)}")
        if not self.channel:
            raise ConfigError("channel", "channel must not be empty")
        seen: dict[int, str] = {}
        spi: dict[tuple[int, int], str] = {}
        for leg in GAIT_LEGS:
            for joint in GAIT_JOINTS:
                name = f"{leg}_{joint}"
                j = self.joint(leg, joint)
                if j.node_id == self.host_id or j.node_id in seen:
                    other = "host_id" if j.node_id == self.host_id else seen[j.node_id]
                    raise ConfigError(f"{name}.node_id", f"{name}.node_id = {j.node_id} is "
                                      f"{other}'s too; every drive and the host need their "
                                      "own node-ID from 1 to 127")
                seen[j.node_id] = f"{name}.node_id"
                for side, enc in (("motor_encoder", j.motor_encoder),
                                  ("link_encoder", j.link_encoder)):
                    where = (enc.spi_bus, enc.spi_device)
                    if where in spi:
                        raise ConfigError(f"{name}.{side}", f"{name}.{side} is on spidev"
                                          f"{where[0]}.{where[1]}, as {spi[where]} is")
                    spi[where] = f"{name}.{side}"
        period = self.loop_period(GAIT_LEGS)
        if self.heartbeat_timeout < 2.0 * period:
            raise ConfigError("heartbeat_timeout", f"heartbeat_timeout = "
                              f"{self.heartbeat_timeout} s is shorter than two loop periods; "
                              f"allowed: {2.0 * period:.4g} to 65 s")

    def joint(self, leg: str, joint: str) -> SeaDriveConfig:
        if leg not in GAIT_LEGS or joint not in GAIT_JOINTS:
            raise ConfigError("leg", f"no {leg} {joint} on the gait exoskeleton")
        cfg: SeaDriveConfig = getattr(self, f"{leg}_{joint}")
        return cfg

    def loop_period(self, legs: tuple[str, ...]) -> float:
        """[s] safety factor × the longer of the bus time of ``legs``' drives and their
        encoder reads, two a joint (they overlap: module docstring)."""
        drives = 2 * len(legs)
        reads = 2 * drives * Amt203Config().transaction_time()
        return self.safety_factor * max(bus_period_time(self.bitrate, drives), reads)

    def drive_config(self, node_id: int, period: float, torque_limit: float
                     ) -> Cia402DriveConfig:
        """One drive's configuration at the loop ``period`` [s]: SYNC = 0x1006 = period,
        heartbeats four per watchdog timeout, half the period for the TPDOs."""
        return Cia402DriveConfig(node_id=node_id, host_id=self.host_id, period=period,
                                 heartbeat_every=heartbeat_every(period,
                                                                 self.heartbeat_timeout),
                                 heartbeat_timeout=self.heartbeat_timeout,
                                 reply_window=0.5 * period, torque_limit=torque_limit)

    def failsafe(self, legs: tuple[str, ...]) -> CombinedFailsafe | None:
        """SocketCAN: every drive's disable over a socket of its own. SLCAN: none from the
        host — the drives' heartbeat consumers are the failsafe (docs/hardware.md)."""
        if self.interface != "socketcan":
            return None
        return CombinedFailsafe(tuple(
            Cia402Failsafe(self.interface, self.channel, self.bitrate,
                           self.joint(leg, j).node_id)
            for leg in legs for j in GAIT_JOINTS))


def gait_leg_bridges(config: GaitHipKneeHardwareConfig, legs: tuple[str, ...],
                     stiffness: tuple[float, float], torque_limits: tuple[float, float],
                     clock: Clock, open_bus: Callable[[], can.BusABC],
                     spi: Callable[[EncoderConfig], SpiTransport],
                     period: float | None = None, encoder_timeout: float | None = None
                     ) -> tuple[ActuatorBridge, ...]:
    """One bridge per leg of ``legs`` (hip, knee), every joint on one shared bus opened by
    ``open_bus`` when the loop opens the first joint; ``spi(encoder)`` is an encoder's
    transport; ``period`` [s] (default :meth:`~GaitHipKneeHardwareConfig.loop_period`) the
    loop's and every drive's; ``encoder_timeout`` [s] (default the AMT20's 2 ms) for one
    encoder read."""
    if not legs or any(leg not in GAIT_LEGS for leg in legs) or len(set(legs)) != len(legs):
        raise ConfigError("session.legs", f"legs {legs!r}: the gait exoskeleton has a left "
                                          "and a right leg")
    period = config.loop_period(legs) if period is None else period
    drives = {(leg, j): config.drive_config(config.joint(leg, j).node_id, period,
                                            torque_limits[i])
              for leg in legs for i, j in enumerate(GAIT_JOINTS)}
    bus = Cia402Bus(open_bus, clock, tuple(drives.values()))

    def encoder(enc: EncoderConfig) -> Amt203:
        cfg = enc.amt_config
        if encoder_timeout is not None:
            cfg = replace(cfg, timeout=encoder_timeout)
        return Amt203(spi(enc), clock, cfg)

    def joint(leg: str, i: int, name: str) -> Cia402SeaJoint:
        j = config.joint(leg, name)
        return Cia402SeaJoint(
            name, bus, drives[(leg, name)], encoder(j.motor_encoder), encoder(j.link_encoder),
            SeaJointConfig(stiffness=stiffness[i], motor_sign=j.motor_sign,
                           accuracy=config.encoder_accuracy),
            assume_homed=config.assume_homed)

    return tuple(ActuatorBridge([joint(leg, i, name) for i, name in enumerate(GAIT_JOINTS)])
                 for leg in legs)


def build_gait_hip_knee_bridges(config: GaitHipKneeHardwareConfig, legs: tuple[str, ...],
                                stiffness: tuple[float, float],
                                torque_limits: tuple[float, float],
                                clock: Clock) -> tuple[ActuatorBridge, ...]:
    """The hardware bridges: the drives on ``config.interface`` / ``config.channel``, each
    encoder on ``/dev/spidev<bus>.<device>``."""
    def open_bus() -> can.BusABC:
        return open_can_bus(config.interface, config.channel, config.bitrate)

    def spi(enc: EncoderConfig) -> SpiTransport:
        return SpidevTransport(enc.spi_bus, enc.spi_device)

    return gait_leg_bridges(config, legs, stiffness, torque_limits, clock, open_bus, spi)
