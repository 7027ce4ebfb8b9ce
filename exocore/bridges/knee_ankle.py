"""The knee–ankle exoskeleton of paper 000 as a hardware bridge.

Knee: a Harmonic Drive FHA-14C-100 with an AMT203 12-bit encoder on SPI
(:class:`~exocore.bridges.harmonic_drive.HarmonicDriveJoint`). Ankle: a Dynamixel MX-106T in
torque mode on a serial bus (:class:`~exocore.bridges.dynamixel.Mx106`). Together they are an
:class:`~exocore.bridges.base.ActuatorBridge` (:func:`knee_ankle_bridge`); the loop runs at the
slower joint's rate.

What is real and what still needs hardware:

* real: the Dynamixel protocols (1.0 and 2.0) over a real serial port (pyserial), tested
  against an emulated MX-106 on a pseudo-terminal; the AMT203 SPI protocol, tested against
  an emulated encoder; the failsafe that switches the MX-106's torque off from another
  process;
* needs hardware: the knee's SPI link (Linux spidev, ``knee.spi_bus`` / ``knee.spi_device``,
  untested here) and the knee's motor amplifier — there is no amplifier integration yet, so
  the hardware bridge (``bridge = "knee_ankle"``) is refused with that reason
  (:func:`build_knee_ankle_bridge`).

The rehearsal rig is its own bridge kind, chosen explicitly: ``bridge = "emulated_rig"``
(:func:`exocore.emulators.rig.build_emulated_rig`) runs this bridge's knee protocol against
an emulated encoder, amplifier and 1-DOF link in the loop process, with a real (or emulated)
MX-106 at the ankle. This module, like every hardware bridge, imports no emulator.
"""

from __future__ import annotations

from dataclasses import dataclass

from exocore.bridges.base import ActuatorBridge, CombinedFailsafe, JointActuator
from exocore.bridges.dynamixel import Mx106Config, Mx106Failsafe, mx106_on_port
from exocore.clock import Clock
from exocore.config import Section, check_fields, param
from exocore.validation import ConfigError


@dataclass(frozen=True, slots=True)
class KneeConfig:
    spi_bus: int = param(0, 0, 255, "", "Linux spidev bus")
    spi_device: int = param(0, 0, 255, "", "Linux spidev chip select")
    assume_homed: bool = param(True, doc="the encoder zero comes from an earlier calibration")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, slots=True)
class KneeAnkleHardwareConfig(Section):
    knee: KneeConfig = param(factory=KneeConfig, doc="the FHA-14C knee and its AMT203")
    ankle: Mx106Config = param(factory=lambda: Mx106Config(zero_offset=0.0),
                               doc="the MX-106T ankle")

    def __post_init__(self) -> None:
        check_fields(self)

    def failsafe(self) -> CombinedFailsafe:
        """What the watchdog runs from outside the loop process: the MX-106's torque off over
        its own connection. (The knee's failsafe is its amplifier's enable line.)"""
        a = self.ankle
        return CombinedFailsafe((Mx106Failsafe(a.port, a.baud, a.servo_id, a.protocol,
                                               a.reply_timeout),))


def knee_ankle_bridge(knee: JointActuator, config: KneeAnkleHardwareConfig,
                      clock: Clock) -> ActuatorBridge:
    """The knee–ankle bridge around ``knee`` with the MX-106 ankle on ``config.ankle``'s port.
    Opens nothing yet: the loop opens the bridge (and so each transport) itself."""
    return ActuatorBridge((knee, mx106_on_port(config.ankle, clock)))


def build_knee_ankle_bridge(config: KneeAnkleHardwareConfig, clock: Clock) -> ActuatorBridge:
    """The hardware bridge: refused until a motor amplifier for the FHA-14C knee is
    integrated (the knee's torque path does not exist yet)."""
    raise ConfigError("bridge", "bridge = 'knee_ankle': no motor-amplifier integration exists "
                                "yet for the FHA-14C knee; rehearse on bridge = "
                                "'emulated_rig' (emulated knee, the MX-106 on "
                                "hardware.ankle.port) until one is written")
