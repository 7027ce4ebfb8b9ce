"""One series elastic joint of paper 001's hip–knee gait exoskeleton: a Harmonic Drive
FHA-14C-100 on a CiA 402 drive (one of several on a shared
:class:`~exocore.bridges.cia402.bus.Cia402Bus`), a torsional spring between the actuator's
output and the link, and two AMT20-series absolute encoders on SPI — one on the actuator's
output (motor side of the spring), one on the link.

The AMT20 series' SPI encoders (the AMT203 among them) share one protocol: 12 bits, ``rd_pos``
with busy polls; the host driver is :class:`~exocore.bridges.amt203.Amt203`, one per chip
select.

A period (:meth:`Cia402SeaJoint.read`): the joint syncs the bus (the first joint of a period
sends every drive's command and the SYNC), reads both encoders while the drives' TPDOs travel,
then takes its drive's reading of the period (its statusword: faults, the enable state). The
joint's reading is paper 001's (§2, §6.2):

* position q = the link encoder;
* torque τ_s = K (θ − q), the spring's deflection between the motor-side encoder θ and the
  link encoder, times the spring's stiffness K;
* the motor-side encoder θ is the joint's second position sensor (``redundant_position``):
  the supervisor stops the leg (``sensor_disagree``, category 0) when |θ − q| leaves what the
  spring can wind at the actuator's peak torque plus both encoders' accuracy
  (:func:`~exocore.bridges.base.series_elastic_tolerance`), so a frozen or slipping encoder
  on either side is caught within the spring's winding at any moment of the gait;
* no velocity: the loop's observer estimates it from q (the drive's own velocity is the
  motor's, not the link's).

The drive's own motor encoder (0x6064 through the gear) is not used for control: the
motor-side AMT20 is absolute and reads the same shaft after the gear. It is the motor-side
encoder's check instead (:meth:`Cia402SeaJoint.shaft_tolerance`): homed on the AMT20 at the
first reading, the two read one shaft, so they may differ only by the gear's wind-up and both
encoders' accuracy (:data:`SHAFT_ACCURACY`, the knee's figure for the same pair) plus how far
the shaft turns between the SYNC and the AMT20's read. Beyond that the joint stops the leg
(``hardware_error``, a category-0 cut): a frozen or slipping motor-side AMT20 is caught once
the motor has turned 15 mrad, at any moment of the gait, where the spring's tolerance would
wait for 30–50 mrad. A frozen *link* AMT20 is still caught across the spring only.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from exocore.bridges.amt203 import Amt203
from exocore.bridges.base import (
    ActuatorReading,
    BridgeError,
    JointActuator,
    series_elastic_tolerance,
)
from exocore.bridges.cia402.bus import Cia402Bus
from exocore.bridges.cia402.drive import (
    Cia402DriveConfig,
    Cia402Reading,
    EnableWatch,
    drive_fault,
)
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

#: [rad] the drive's motor encoder through the gear against the motor-side AMT20 (one
#: shaft): the harmonic gear's wind-up at peak torque and both encoders' accuracy — the
#: knee's ``redundancy_tolerance`` for the same pair of sensors
SHAFT_ACCURACY = 0.015
#: [rad/s²] the motor side's fastest acceleration, for the shaft's turn between the SYNC and
#: the AMT20's read: the FHA-14C-100's 28 N·m peak on the 0.1 kg·m² reflected motor inertia
#: of paper 001's actuators (exocore.models.sea.SeaParams), rounded up
SHAFT_ACCELERATION = 300.0


@dataclass(frozen=True, slots=True)
class SeaJointConfig:
    """The spring and how the joint sits on its drive."""

    stiffness: float  # [N·m/rad] the torsional spring's K (paper 001 §6.2)
    motor_sign: int = 1  # +1: positive drive torque turns the joint towards +q
    max_missed: int = 3  # [periods] in a row without the drive's TPDOs before a timeout
    #: [rad] both encoders' errors together (counts, eccentricity, the gear's backlash),
    #: added to the spring's winding at the actuator's peak torque for the tolerance
    accuracy: float = 0.01

    def __post_init__(self) -> None:
        check_range("stiffness", self.stiffness, 1.0, 1e6, "N·m/rad")
        if self.motor_sign not in (1, -1):
            raise ConfigError("motor_sign", f"motor_sign = {self.motor_sign!r} is not one of "
                                            "1, -1")
        check_range("max_missed", self.max_missed, 1, 1000)
        check_range("accuracy", self.accuracy, 0.0, 0.5, "rad")


class Cia402SeaJoint(JointActuator):
    """One joint on drive ``drive.node_id`` of ``bus``, its motor-side and link encoders."""

    def __init__(self, name: str, bus: Cia402Bus, drive: Cia402DriveConfig,
                 motor_encoder: Amt203, link_encoder: Amt203, config: SeaJointConfig,
                 assume_homed: bool = True,
                 failsafe: Callable[[], None] | None = None) -> None:
        if drive not in bus.configs:
            raise ConfigError("node_id", f"drive {drive.node_id} is not on the bus")
        self.name = name
        self._bus = bus
        self.drive_config = drive
        self._motor_enc = motor_encoder
        self._link_enc = link_encoder
        self._cfg = config
        self._homed = assume_homed
        self._failsafe = failsafe
        self._open = False
        self._enabled = False
        self._watch = EnableWatch(drive.node_id)
        self._missed = 0
        self._tau = 0.0  # [N·m] joint torque for the next period
        self._link = math.nan  # [rad]
        self._motor = math.nan  # [rad]
        # [rad] motor-side AMT20 − the drive's motor encoder, homed at the first reading
        self._drive_offset: float | None = None

    # --- declarations ---

    @property
    def rate_hz(self) -> float:
        """[Hz] 1 / the bus's SYNC period."""
        return 1.0 / self._bus.period

    @property
    def torque_limit(self) -> float:
        return self.drive_config.torque_limit

    @property
    def sensors(self) -> tuple[str, ...]:
        return ("position", "torque")

    @property
    def needs_homing(self) -> bool:
        return True

    @property
    def device_watchdog(self) -> bool:
        return True  # the drive's heartbeat consumer drops torque when the host goes quiet

    def is_homed(self) -> bool:
        return self._homed and not (self._motor_enc.needs_power_cycle
                                    or self._link_enc.needs_power_cycle)

    @property
    def stiffness(self) -> float:
        return self._cfg.stiffness

    @property
    def redundancy_tolerance(self) -> float:
        """[rad] motor-side against link encoder: the spring's winding at the actuator's peak
        torque (the motor's inertia winds it past the command for a few periods) plus both
        encoders' accuracy, plus how far the joint can turn between the two reads (one
        encoder transaction) at the actuator's top speed."""
        drive = self.drive_config.drive
        skew = drive.max_speed * self._link_enc.transaction_time()
        return series_elastic_tolerance(drive.peak_torque, self._cfg.stiffness,
                                        self._cfg.accuracy) + skew

    @property
    def link_angle(self) -> float:
        return self._link

    @property
    def motor_angle(self) -> float:
        return self._motor

    @property
    def enabled(self) -> bool:
        return self._enabled

    # --- helpers ---

    def _err(self, code: str, text: str) -> BridgeError:
        return BridgeError(code, text, joint=self.name)

    # --- lifecycle ---

    def open(self) -> None:
        """Check both encoders, open the shared bus (the first joint configures and starts
        every drive on it) and take a first reading."""
        node = self.drive_config.node_id
        try:
            self._motor_enc.check_link()
            self._link_enc.check_link()
            self._bus.open(node)
            self._open = True
            self._drive_offset = None
            self._cycle()
        except BridgeError as exc:
            self.close()
            raise exc if exc.joint else self._err(exc.code, str(exc)) from exc

    def close(self) -> None:
        self.disable_torque()
        if self._open:
            self._open = False
            self._bus.close(self.drive_config.node_id)
        for enc in (self._motor_enc, self._link_enc):
            try:
                enc.close()
            except BridgeError as exc:
                log.warning("%s: encoder close: %s", self.name, exc)

    def enable_torque(self) -> None:
        """Step the drive towards OPERATION ENABLED from the next period on, from zero
        torque."""
        if not self._open:
            raise self._err("not_open", "joint is not open")
        if not self.is_homed():
            raise self._err("not_homed", "home the encoders before enabling torque")
        drive = self._bus.drive(self.drive_config.node_id)
        if drive.fault is not None:
            raise self._err("hardware_error", f"drive fault: {drive.fault}")
        self._tau = 0.0
        self._bus.command(self.drive_config.node_id, 0.0)
        self._watch.arm(drive.periods)
        drive.enable()
        self._enabled = True

    def disable_torque(self) -> None:
        """Disable voltage with the next period's SYNC. Never raises, idempotent."""
        self._enabled = False
        self._watch.disarm()
        self._tau = 0.0
        if self._open:
            node = self.drive_config.node_id
            self._bus.command(node, 0.0)
            # the bus gone: the drive's heartbeat watchdog takes the torque off
            with contextlib.suppress(BridgeError):
                self._bus.drive(node).disable()

    # --- loop ---

    def _cycle(self) -> None:
        node = self.drive_config.node_id
        try:
            self._bus.sync(node)
            self._motor = self._motor_enc.read_position()
            skew = self._bus.since_sync()  # [s] the AMT20's read after the drive's sample
            self._link = self._link_enc.read_position()
            reading = self._bus.reading(node)
            drive = self._bus.drive(node)
        except BridgeError as exc:
            raise exc if exc.joint else self._err(exc.code, str(exc)) from exc
        fault = drive_fault(drive, reading)
        if fault is not None:
            raise self._err("hardware_error", f"drive fault: {fault}")
        if reading.complete:
            self._missed = 0
        else:
            self._missed += 1
            if self._missed >= self._cfg.max_missed:
                raise self._err("timeout", f"drive {node}: no TPDO for {self._missed} "
                                           "periods")
        wrong = self._watch.check(reading, drive.periods)
        if wrong is not None:
            raise self._err("hardware_error", wrong)
        self._check_shaft(reading, skew)

    def shaft_tolerance(self, speed: float, skew: float) -> float:
        """[rad] how far the motor-side AMT20 may read from the drive's motor encoder through
        the gear, ``skew`` [s] after the drive sampled the shaft turning at ``speed``
        [rad/s]: :data:`SHAFT_ACCURACY` + |speed| skew + ½ :data:`SHAFT_ACCELERATION`
        skew²."""
        return SHAFT_ACCURACY + abs(speed) * skew + 0.5 * SHAFT_ACCELERATION * skew * skew

    def _check_shaft(self, reading: Cia402Reading, skew: float) -> None:
        if not reading.complete or not (math.isfinite(reading.position)
                                        and math.isfinite(self._motor)):
            return
        drive_angle = self._cfg.motor_sign * reading.position
        if self._drive_offset is None:  # homing: the drive's encoder is incremental
            self._drive_offset = self._motor - drive_angle
            return
        apart = abs(math.remainder(self._motor - drive_angle - self._drive_offset,
                                   2.0 * math.pi))
        speed = reading.velocity if math.isfinite(reading.velocity) \
            else self.drive_config.drive.max_speed
        tol = self.shaft_tolerance(speed, skew)
        if apart > tol:
            raise self._err("hardware_error",
                            f"the motor-side encoder and drive {self.drive_config.node_id}'s "
                            f"motor encoder disagree by {1e3 * apart:.1f} mrad (allowed "
                            f"{1e3 * tol:.1f} mrad): an encoder frozen or slipping")

    def read(self) -> ActuatorReading:
        if not self._open:
            raise self._err("not_open", "joint is not open")
        self._cycle()
        return ActuatorReading(position=self._link,
                               torque=self._cfg.stiffness * (self._motor - self._link),
                               redundant_position=self._motor)

    def command_torque(self, tau: float) -> None:
        """[N·m] at the joint, sent with the next period's SYNC; refused beyond the limit;
        held at zero while torque is off."""
        limit = self.drive_config.torque_limit
        if not math.isfinite(tau) or abs(tau) > limit:
            raise self._err("out_of_range", f"torque {tau!r} N·m is outside ±{limit} N·m")
        if not self._open:
            raise self._err("not_open", "joint is not open")
        self._tau = float(tau) if self._enabled else 0.0
        self._bus.command(self.drive_config.node_id, self._cfg.motor_sign * self._tau)

    def failsafe(self) -> Callable[[], None] | None:
        return self._failsafe
