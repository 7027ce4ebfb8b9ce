"""The knee–ankle exoskeleton of paper 000 as a hardware bridge.

Knee: a Harmonic Drive FHA-14C-100 on a CiA 402 servo drive over CANopen, with an AMT203
12-bit encoder on the link over SPI (:class:`~exocore.bridges.cia402.joint.Cia402Joint`).
Ankle: a Dynamixel MX-106T in torque mode on a serial bus
(:class:`~exocore.bridges.dynamixel.Mx106`). Together they are an
:class:`~exocore.bridges.base.ActuatorBridge` (:func:`build_knee_ankle_bridge`); the loop runs
at the slower joint's rate: the MX-106's (its bus bytes per cycle) or the knee's (the CAN
frames of one SYNC period at ``knee.bitrate`` plus one link-encoder read, times
``knee.safety_factor``), and the drive's cycle period 0x1006 is set to that loop period.

What is real and what still needs hardware:

* real: the Dynamixel protocols (1.0 and 2.0) over a real serial port (pyserial), tested
  against an emulated MX-106 on a pseudo-terminal; CANopen / CiA 402 through python-can's
  SLCAN interface, tested against an emulated drive behind an emulated SLCAN adapter on a
  pseudo-terminal; the AMT203 SPI protocol, tested against an emulated encoder; the failsafe
  that switches the MX-106's torque off from another process, and the drive's (SocketCAN)
  one, tested on an in-process bus;
* needs hardware: the knee's SPI link (Linux spidev, ``knee.spi_bus`` / ``knee.spi_device``),
  a SocketCAN interface (``knee.interface = "socketcan"``) and a real drive — none is tested
  here (docs/hardware.md: wiring and configuration).

The rehearsal rig is its own bridge kind, chosen explicitly: ``bridge = "emulated_rig"``
(:func:`exocore.emulators.rig.build_emulated_rig`) runs this module's knee code against an
emulated drive behind an emulated SLCAN adapter, with a real (or emulated) MX-106 at the
ankle. This module, like every hardware bridge, imports no emulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import can

from exocore.bridges.amt203 import Amt203, Amt203Config, SpidevTransport
from exocore.bridges.base import ActuatorBridge, CombinedFailsafe, JointActuator, SpiTransport
from exocore.bridges.cia402.drive import Cia402DriveConfig
from exocore.bridges.cia402.joint import (
    Cia402Failsafe,
    Cia402Joint,
    Cia402JointConfig,
    heartbeat_every,
    joint_rate_hz,
    open_can_bus,
)
from exocore.bridges.dynamixel import Mx106Config, Mx106Failsafe, mx106_on_port
from exocore.bridges.serial_spi import SerialSpiTransport
from exocore.clock import Clock
from exocore.config import Section, check_fields, param
from exocore.validation import ConfigError

#: CAN bit rates a CiA 402 drive and an SLCAN adapter both offer (SLCAN codes S0–S8)
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 750_000,
                1_000_000)


#: [s] one byte's round trip through a USB–serial SPI bridge (``KneeConfig.spi_port``)
SERIAL_SPI_BYTE_TIME = 1e-3
#: [s] one AMT203 read's time-out behind such a bridge (five bytes and their busy polls)
SERIAL_SPI_READ_TIMEOUT = 0.05


@dataclass(frozen=True, slots=True)
class KneeConfig:
    """The FHA-14C knee: its CiA 402 drive on a CAN bus and the AMT203 on the link."""

    interface: Literal["socketcan", "slcan"] = param(
        "socketcan", doc="CAN adapter: socketcan (a Linux CAN interface) or slcan (a USB "
                         "serial adapter speaking Lawicel SLCAN)")
    channel: str = param("can0", doc="socketcan: the interface name (can0); slcan: the "
                                     "adapter's serial port (/dev/ttyACM0)")
    bitrate: int = param(1_000_000, 10_000, 1_000_000, "bit/s",
                         "CAN bit rate (socketcan: the interface's, set with ip link)")
    node_id: int = param(1, 1, 127, "", "the drive's CANopen node-ID")
    host_id: int = param(127, 1, 127, "", "the node-ID the host's heartbeat carries")
    heartbeat_timeout: float = param(0.1, 0.002, 65.0, "s",
                                     "the drive's watchdog on the host heartbeat (0x1016)")
    motor_sign: int = param(1, -1, 1, "", "1: positive drive torque turns the knee towards "
                                          "+q; -1 otherwise")
    safety_factor: float = param(2.0, 1.0, 100.0, "", "on one period's bus time + link "
                                                      "encoder read, for the rate")
    link_sign: int = param(1, -1, 1, "", "link encoder: model = sign · counts angle + "
                                         "offset (1 or -1)")
    link_offset: float = param(0.0, -6.283185307179586, 6.283185307179586, "rad",
                               "link encoder: model angle at count 0 (from a calibration)")
    spi_bus: int = param(0, 0, 255, "", "Linux spidev bus")
    spi_device: int = param(0, 0, 255, "", "Linux spidev chip select")
    spi_port: str = param("", doc="the link encoder behind a USB–serial SPI bridge on this "
                                  "serial port instead of spidev (a bench without an SPI "
                                  "controller; empty: spidev spi_bus / spi_device)")
    assume_homed: bool = param(True, doc="the encoder zero comes from an earlier calibration")
    redundancy_tolerance: float = param(0.015, 1e-4, 0.2, "rad",
                                        "how far the motor encoder through the gear may "
                                        "disagree with the link encoder (sensor_disagree)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.bitrate not in CAN_BITRATES:
            raise ConfigError("bitrate", f"bitrate = {self.bitrate} bit/s is not one of "
                              f"{', '.join(str(b) for b in CAN_BITRATES)}")
        for name in ("motor_sign", "link_sign"):
            if getattr(self, name) not in (1, -1):
                raise ConfigError(name, f"{name} = {getattr(self, name)!r} is not one of 1, -1")
        if self.host_id == self.node_id:
            raise ConfigError("host_id", f"host_id = {self.host_id} is the drive's node_id; "
                                         "use another node-ID from 1 to 127")
        if not self.channel:
            raise ConfigError("channel", "channel must not be empty")

    @property
    def encoder_config(self) -> Amt203Config:
        if self.spi_port:
            # Behind a USB–serial SPI bridge every byte waits out the USB latency (about
            # 1 ms with a low-latency timer), and the rate and the read's time-out say so.
            return Amt203Config(sign=float(self.link_sign), offset=self.link_offset,
                                transfer_overhead=SERIAL_SPI_BYTE_TIME,
                                timeout=SERIAL_SPI_READ_TIMEOUT)
        return Amt203Config(sign=float(self.link_sign), offset=self.link_offset)

    def rate_hz(self) -> float:
        """[Hz] the knee's own rate (:func:`~exocore.bridges.cia402.joint.joint_rate_hz`)."""
        return joint_rate_hz(self.bitrate, self.safety_factor,
                             self.encoder_config.transaction_time())

    def drive_config(self, period: float) -> Cia402DriveConfig:
        """The drive's configuration for a loop ``period`` [s]: SYNC = 0x1006 = period,
        heartbeats four per watchdog timeout, half the period to wait for the TPDOs."""
        return Cia402DriveConfig(node_id=self.node_id, host_id=self.host_id, period=period,
                                 heartbeat_every=heartbeat_every(period,
                                                                 self.heartbeat_timeout),
                                 heartbeat_timeout=self.heartbeat_timeout,
                                 reply_window=0.5 * period)

    def failsafe(self) -> Callable[[], None] | None:
        """SocketCAN: :class:`~exocore.bridges.cia402.joint.Cia402Failsafe` on a socket of
        its own. SLCAN: None — the drive's heartbeat consumer is the failsafe once the loop
        process is gone (the adapter's port is the loop's)."""
        if self.interface != "socketcan":
            return None
        return Cia402Failsafe(self.interface, self.channel, self.bitrate, self.node_id)


@dataclass(frozen=True, slots=True)
class KneeAnkleHardwareConfig(Section):
    knee: KneeConfig = param(factory=KneeConfig, doc="the FHA-14C knee and its AMT203")
    ankle: Mx106Config = param(factory=lambda: Mx106Config(zero_offset=0.0),
                               doc="the MX-106T ankle")

    def __post_init__(self) -> None:
        check_fields(self)
        period = self.loop_period()
        if self.knee.heartbeat_timeout < 2.0 * period:
            raise ConfigError("knee.heartbeat_timeout", f"knee.heartbeat_timeout = "
                              f"{self.knee.heartbeat_timeout} s is shorter than two loop "
                              f"periods; allowed: {2.0 * period:.4g} to 65 s")

    def failsafe(self, with_knee: bool = True) -> CombinedFailsafe:
        """What the watchdog runs from outside the loop process: the knee drive's disable
        over a socket of its own (SocketCAN only; on SLCAN the drive's heartbeat watchdog;
        ``with_knee`` False: the emulated rig's knee, whose drive dies with the loop) and
        the MX-106's torque off over its own connection."""
        a = self.ankle
        knee = self.knee.failsafe() if with_knee else None
        return CombinedFailsafe((() if knee is None else (knee,)) + (
            Mx106Failsafe(a.port, a.baud, a.servo_id, a.protocol, a.reply_timeout),))

    def loop_period(self) -> float:
        """[s] the slower joint's period: the MX-106's or the knee's."""
        return 1.0 / min(self.ankle.rate_hz, self.knee.rate_hz())


def knee_ankle_bridge(knee: JointActuator, config: KneeAnkleHardwareConfig,
                      clock: Clock) -> ActuatorBridge:
    """The knee–ankle bridge around ``knee`` with the MX-106 ankle on ``config.ankle``'s port.
    Opens nothing of the knee's yet: the loop opens the bridge (and so each transport)."""
    return ActuatorBridge((knee, mx106_on_port(config.ankle, clock)))


def cia402_knee(config: KneeAnkleHardwareConfig, clock: Clock, spi: SpiTransport,
                open_bus: Callable[[], can.BusABC] | None = None) -> Cia402Joint:
    """The knee joint of ``config.knee`` on the link encoder behind ``spi``, at the bridge's
    loop period; ``open_bus`` (default: the configured interface and channel) opens the CAN
    bus when the loop opens the joint."""
    k = config.knee
    period = config.loop_period()

    def default_bus() -> can.BusABC:
        return open_can_bus(k.interface, k.channel, k.bitrate)

    return Cia402Joint("knee", open_bus or default_bus,
                       Amt203(spi, clock, k.encoder_config), clock, k.drive_config(period),
                       Cia402JointConfig(motor_sign=k.motor_sign,
                                         safety_factor=k.safety_factor,
                                         redundancy_tolerance=k.redundancy_tolerance),
                       assume_homed=k.assume_homed, failsafe=k.failsafe())


def build_knee_ankle_bridge(config: KneeAnkleHardwareConfig, clock: Clock) -> ActuatorBridge:
    """The hardware bridge: the CiA 402 knee (its AMT203 on ``/dev/spidev<bus>.<device>``,
    or behind the USB–serial SPI bridge on ``knee.spi_port``; its drive on
    ``knee.interface`` / ``knee.channel``) and the MX-106 ankle."""
    k = config.knee
    spi: SpiTransport = (SerialSpiTransport(k.spi_port, reply_timeout=SERIAL_SPI_READ_TIMEOUT)
                         if k.spi_port else SpidevTransport(k.spi_bus, k.spi_device))
    return knee_ankle_bridge(cia402_knee(config, clock, spi), config, clock)
