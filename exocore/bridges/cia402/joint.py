"""One joint on a CiA 402 drive: the FHA-14C-100 knee of paper 000 through its servo drive
over CANopen (:class:`~exocore.bridges.cia402.drive.Cia402Drive`), with the AMT203 absolute
encoder on the link (:class:`~exocore.bridges.amt203.Amt203`).

Angles. The controller's angle (:attr:`ActuatorReading.position`) is the **link** encoder's:
absolute, read fresh every period, and what the controllers were designed with. The drive's
motor encoder through the gear (0x6064 ÷ N, 7.9 µrad a count against the link's 1.5 mrad) is
incremental, so its zero is wherever the drive powered up: *homing* is the host-side offset
``link − sign · motor/N``, taken at :meth:`Cia402Joint.open` and again at every
:meth:`~Cia402Joint.enable_torque` (torque off, so no windup is folded into it). Both angles
are kept (:attr:`~Cia402Joint.link_angle`, :attr:`~Cia402Joint.motor_angle`) for a redundancy
check between them. Velocity and torque are the drive's (0x606C, 0x6077, through the gear);
NaN in a period whose TPDOs did not arrive in time.

One period is one :meth:`Cia402Drive.cycle` in :meth:`~Cia402Joint.read`: the torque of the
last :meth:`~Cia402Joint.command_torque` goes out in the RPDO and applies at this period's
SYNC, whose TPDOs are this period's reading. (The loop reads, computes, then writes: a command
reaches the drive at the next period's SYNC, one period after it was computed.)

Faults become :class:`~exocore.bridges.base.BridgeError`: an EMCY (even one the drive reset
within the period, such as a heartbeat loss that the next host heartbeat clears) or the
statusword's fault bit → ``hardware_error`` naming the drive's error code in words; a drive
that leaves OPERATION ENABLED while torque is on, or does not reach it → ``hardware_error``;
TPDOs missing for ``max_missed`` periods in a row → ``timeout``; the adapter gone →
``link_lost``. Torque off = the drive out of OPERATION ENABLED (disable voltage).

Rate. One period puts RPDO1 (4 data bytes), the SYNC (0), TPDO1 (8), TPDO2 (4) and the host
heartbeat (1, counted every period: the worst one) on the bus; a standard frame is
47 + 8·n bits plus at most 20 % stuffing, 445 bits in all — 0.45 ms at 1 Mbit/s.
:func:`can_period_time` is that; :attr:`Cia402Joint.rate_hz` = 1 / (safety factor × (bus
time + one link-encoder read)).

Failsafe. On SocketCAN, :class:`Cia402Failsafe` opens its own socket on the interface from the
watchdog's process (SocketCAN lets several sockets share one) and writes controlword 0 by SDO
(disable voltage: torque off at once), then sends NMT enter-pre-operational. On SLCAN the
serial port belongs to the loop process and a second opener would interleave bytes with it,
so there is no software failsafe: the drive's own heartbeat consumer (0x1016, configured at
open; reaction 0x6007 quick stop with 0x605A = 0, torque off at once) is the failsafe once the
loop process has stopped sending heartbeats — dead or stalled alike.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen

from exocore.bridges.amt203 import Amt203
from exocore.bridges.base import ActuatorReading, BridgeError, JointActuator
from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.bus import bus_period_time
from exocore.bridges.cia402.drive import (
    Cia402Drive,
    Cia402DriveConfig,
    Cia402Reading,
    EnableWatch,
    drive_fault,
)
from exocore.clock import Clock, MonotonicClock
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

def can_period_time(bitrate: int) -> float:
    """[s] bus time of one period's frames at ``bitrate``: RPDO1, SYNC, TPDO1, TPDO2 and the
    host heartbeat (:func:`~exocore.bridges.cia402.bus.bus_period_time` of one drive)."""
    return bus_period_time(bitrate, 1)


def joint_rate_hz(bitrate: int, safety_factor: float, encoder_time: float) -> float:
    """[Hz] 1 / (safety factor × (one period's bus time + one link-encoder read [s]))."""
    check_range("safety_factor", safety_factor, 1.0, 100.0)
    return min(10000.0, 1.0 / (safety_factor * (can_period_time(bitrate) + encoder_time)))


def heartbeat_every(period: float, heartbeat_timeout: float) -> int:
    """[periods] between host heartbeats: four per drive watchdog timeout (so one lost frame
    never trips it), at least every period."""
    return max(1, min(1000, math.floor(heartbeat_timeout / (4.0 * period))))


def open_can_bus(interface: str, channel: str, bitrate: int) -> can.BusABC:
    """A python-can bus. SocketCAN's bit rate is the interface's (``ip link set … bitrate``);
    an SLCAN adapter is told it at open (pass ``channel`` as ``/dev/ttyACM0``)."""
    if interface == "slcan":
        # a real adapter may need python-can's 2 s boot wait; an emulated one does not
        return can.Bus(interface="slcan", channel=channel, bitrate=bitrate,
                       sleep_after_open=0)
    return can.Bus(interface=interface, channel=channel)


@dataclass(frozen=True, slots=True)
class Cia402JointConfig:
    """How the joint sits on its drive."""

    motor_sign: int = 1  # +1: positive drive torque / counts turn the joint towards +q
    safety_factor: float = 2.0  # [-] period = factor × (bus time + link-encoder read)
    max_missed: int = 3  # [periods] in a row without this period's TPDOs before a timeout
    #: [rad] how far the motor encoder through the gear may disagree with the link encoder
    #: (the supervisor's sensor_disagree; see docs/hardware.md for the figure)
    redundancy_tolerance: float = 0.015

    def __post_init__(self) -> None:
        if self.motor_sign not in (1, -1):
            raise ConfigError("motor_sign", f"motor_sign = {self.motor_sign!r} is not one of "
                                            "1, -1")
        check_range("safety_factor", self.safety_factor, 1.0, 100.0)
        check_range("max_missed", self.max_missed, 1, 1000)
        check_range("redundancy_tolerance", self.redundancy_tolerance, 1e-4, 0.2, "rad")


@dataclass(frozen=True, slots=True)
class Cia402Failsafe:
    """Torque off from another process over a bus of its own (SocketCAN; module docstring):
    controlword 0 by SDO, then NMT pre-operational, ``attempts`` times until one SDO write
    is acknowledged. Never raises. Picklable (plain fields only)."""

    interface: str
    channel: str
    bitrate: int
    node_id: int
    attempts: int = 3
    sdo_timeout: float = 0.1  # [s]

    def __call__(self) -> None:
        clock = MonotonicClock()
        for attempt in range(1, self.attempts + 1):
            try:
                bus = open_can_bus(self.interface, self.channel, self.bitrate)
            except (can.CanError, OSError, ValueError) as exc:
                log.error("failsafe: cannot open %s %s: %s", self.interface, self.channel, exc)
                clock.sleep(0.01)
                continue
            network = canopen.Network(bus)
            try:
                network.connect()
                node = network.add_node(self.node_id, o.build_object_dictionary(self.node_id))
                node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
                node.sdo[o.CONTROLWORD].raw = o.CMD_DISABLE_VOLTAGE
                node.nmt.state = "PRE-OPERATIONAL"
                log.warning("failsafe: drive %d disabled on %s", self.node_id, self.channel)
                return
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError, can.CanError,
                    OSError) as exc:
                log.error("failsafe: drive %d, try %d: %s", self.node_id, attempt, exc)
            finally:
                network.disconnect()


class Cia402Joint(JointActuator):
    """One joint: a CiA 402 drive on the bus ``open_bus()`` returns, and the link encoder."""

    def __init__(self, name: str, open_bus: Callable[[], can.BusABC], encoder: Amt203,
                 clock: Clock, drive: Cia402DriveConfig, config: Cia402JointConfig | None = None,
                 assume_homed: bool = True,
                 failsafe: Callable[[], None] | None = None) -> None:
        self.name = name
        self._open_bus = open_bus
        self._enc = encoder
        self._clock = clock
        self.drive_config = drive
        self._cfg = config or Cia402JointConfig()
        self._homed = assume_homed
        self._failsafe = failsafe
        self._network: canopen.Network | None = None
        self._drive: Cia402Drive | None = None
        self._enabled = False
        self._watch = EnableWatch(drive.node_id)
        self._tau = 0.0  # [N·m] model torque for the next period
        self._missed = 0
        self._offset = 0.0  # [rad] link − sign · motor through the gear
        self._link = math.nan
        self._motor = math.nan  # [rad] sign · motor through the gear, without the offset
        self.io_times: list[float] = []  # [s] the drive's I/O time of every period

    # --- declarations ---

    @property
    def rate_hz(self) -> float:
        """[Hz] 1 / the drive's period (0x1006), which the builder chose from
        :func:`joint_rate_hz` and the other joint's rate: the two must agree, since the
        drive integrates and times out on it."""
        return 1.0 / self.drive_config.period

    @property
    def torque_limit(self) -> float:
        return self.drive_config.torque_limit

    @property
    def sensors(self) -> tuple[str, ...]:
        return ("position", "velocity", "torque")

    @property
    def needs_homing(self) -> bool:
        return True

    @property
    def device_watchdog(self) -> bool:
        return True  # the drive's heartbeat consumer drops torque when the host goes quiet

    def is_homed(self) -> bool:
        return self._homed and not self._enc.needs_power_cycle

    @property
    def link_angle(self) -> float:
        """[rad] model angle from the link encoder, at the last read."""
        return self._link

    @property
    def motor_angle(self) -> float:
        """[rad] model angle from the drive's motor encoder through the gear, homed on the
        link encoder (NaN before the first complete reading)."""
        return self._motor + self._offset

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def drive(self) -> Cia402Drive | None:
        return self._drive

    # --- helpers ---

    def _err(self, code: str, text: str) -> BridgeError:
        return BridgeError(code, text, joint=self.name)

    def _named(self, exc: BridgeError) -> BridgeError:
        return exc if exc.joint else self._err(exc.code, str(exc))

    def _require(self) -> Cia402Drive:
        if self._drive is None:
            raise self._err("not_open", "joint is not open")
        return self._drive

    # --- lifecycle ---

    def open(self) -> None:
        """Open the bus, configure the drive by SDO (read back), start it, check the link
        encoder and take a first reading (which homes the motor angle on the link)."""
        try:
            self._enc.check_link()
            self._network = canopen.Network(self._open_bus())
            self._network.connect()
            self._drive = Cia402Drive(self._network, self._clock, self.drive_config)
            self._drive.configure()
            self._drive.start()
        except BridgeError as exc:
            self._shut()
            raise self._named(exc) from exc
        except (can.CanError, OSError, ValueError) as exc:
            self._shut()
            raise self._err("link_lost", f"CAN adapter: {exc}") from exc
        try:
            for _ in range(self._cfg.max_missed + 1):
                if self._cycle().complete:
                    self._offset = self._link - self._motor
                    return
            raise self._err("timeout", f"drive {self.drive_config.node_id}: no TPDO after open")
        except BridgeError:
            self._shut()
            raise

    def _shut(self) -> None:
        if self._network is not None:
            try:
                self._network.disconnect()
            except Exception as exc:  # closing a dead adapter; nothing more to do with it
                log.debug("%s: bus shutdown: %s", self.name, exc)
        self._network = None
        self._drive = None

    def close(self) -> None:
        self.disable_torque()
        if self._drive is not None and self._network is not None:
            try:  # one more period so the disable reaches the drive
                self._drive.cycle(0.0)
            except BridgeError as exc:
                log.warning("%s: last period at close: %s", self.name, exc)
        self._shut()
        self._enc.close()

    def enable_torque(self) -> None:
        """Home the motor angle on the link (torque is off), then step the drive towards
        OPERATION ENABLED from the next period on, from zero torque."""
        drive = self._require()
        if not self.is_homed():
            raise self._err("not_homed", "home the link encoder before enabling torque")
        fault = drive.fault
        if fault is not None:
            raise self._err("hardware_error", f"drive fault: {fault}")
        if math.isfinite(self._motor) and math.isfinite(self._link):
            self._offset = self._link - self._motor
        self._tau = 0.0
        self._watch.arm(drive.periods)
        drive.enable()
        self._enabled = True

    def disable_torque(self) -> None:
        """Disable voltage, sent with the next period's SYNC (within a period; :meth:`close`
        sends one last period). Never raises, idempotent."""
        self._enabled = False
        self._watch.disarm()
        self._tau = 0.0
        if self._drive is not None:
            self._drive.disable()

    # --- loop ---

    def _cycle(self) -> Cia402Reading:
        drive = self._require()
        sign = self._cfg.motor_sign
        try:
            reading = drive.cycle(sign * self._tau)
            self._link = self._enc.read_position()
        except BridgeError as exc:
            raise self._named(exc) from exc
        self.io_times.append(reading.io_time)
        fault = drive_fault(drive, reading)
        if fault is not None:
            raise self._err("hardware_error", f"drive fault: {fault}")
        if reading.complete:
            self._missed = 0
            self._motor = sign * reading.position
        else:
            self._missed += 1
            if self._missed >= self._cfg.max_missed:
                raise self._err("timeout", f"drive {self.drive_config.node_id}: no TPDO for "
                                f"{self._missed} periods")
        return reading

    def read(self) -> ActuatorReading:
        drive = self._require()
        reading = self._cycle()
        wrong = self._watch.check(reading, drive.periods)
        if wrong is not None:
            raise self._err("hardware_error", wrong)
        if not reading.complete:
            return ActuatorReading(position=self._link)
        sign = self._cfg.motor_sign
        return ActuatorReading(position=self._link, velocity=sign * reading.velocity,
                               torque=sign * reading.torque,
                               redundant_position=self.motor_angle)

    @property
    def redundancy_tolerance(self) -> float:
        """[rad] the motor encoder through the gear against the link encoder: the gear's
        windup at the torque limit plus both encoders' accuracy (configured), plus how far
        the joint can turn between the two samples — the motor's at the SYNC, the link's
        read after it, within one period — at the actuator's top speed (6.1 rad/s: 6 mrad
        at 1 kHz)."""
        drive = self.drive_config
        return self._cfg.redundancy_tolerance + drive.period * drive.drive.max_speed

    def command_torque(self, tau: float) -> None:
        """[N·m] at the joint, sent with the next period's SYNC; refused beyond the limit;
        held at zero while torque is off."""
        limit = self.drive_config.torque_limit
        if not math.isfinite(tau) or abs(tau) > limit:
            raise self._err("out_of_range", f"torque {tau!r} N·m is outside ±{limit} N·m")
        self._require()
        self._tau = float(tau) if self._enabled else 0.0

    def failsafe(self) -> Callable[[], None] | None:
        return self._failsafe

