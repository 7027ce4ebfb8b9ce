"""The host side of one CiA 402 drive: configure it once by SDO (with read-back), then step it
one control period at a time without blocking.

:meth:`Cia402Drive.configure` runs with canopen's receive thread (the network's notifier)
running, because SDO waits on it: cycle period 0x1006, heartbeat watchdog 0x1016, quick-stop
and abort-connection options, the mode (read back from 0x6061), the PDO layout (written with
canopen's ``pdo.save`` and read back), and checks of the drive's gear ratio 0x6091 and rated
torque 0x6076 against :class:`~exocore.bridges.cia402.objects.Fha14cDrive`. :meth:`start`
stops the notifier and sets the node OPERATIONAL; from then on :meth:`cycle` is the only
thing touching the bus, single-threaded:

1. RPDO1 (controlword, target torque) — applied by the drive at the SYNC that follows;
2. every ``heartbeat_every`` periods the host heartbeat (the drive's watchdog);
3. SYNC;
4. read frames (``bus.recv``) and feed them to ``network.notify`` until TPDO1 and TPDO2 of
   this SYNC have arrived (counted: late ones of an earlier SYNC are consumed first) or
   ``reply_window`` has passed on the clock (a receive that times out also ends the wait, so
   a stopped clock cannot hang the loop).

The state machine is stepped one transition per period (shutdown → switch on → enable
operation), never waiting; :meth:`disable` sends disable voltage (torque off at once), a
fault needs :meth:`reset_fault` (0 then the bit-7 edge). No canopen ``BaseNode402`` here: its
helpers block for up to 0.8 s per transition. A fault is the statusword's fault bit or an EMCY,
reported as text naming the node, code and error register.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field

import can
import canopen

from exocore.bridges.base import BridgeError
from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.objects import FHA_14C_100_DRIVE, Fha14cDrive
from exocore.clock import Clock
from exocore.validation import check_range

log = logging.getLogger(__name__)

_HEARTBEAT_OPERATIONAL = 0x05
_SYNC = 0x080


@dataclass(frozen=True, slots=True)
class Cia402DriveConfig:
    """One drive on the bus and how the host runs it."""

    node_id: int = 1
    host_id: int = 0x7F  # [-] the node-ID the host's heartbeat carries
    period: float = 0.001  # [s] control period = SYNC period (0x1006)
    heartbeat_every: int = 10  # [periods] between host heartbeats
    heartbeat_timeout: float = 0.05  # [s] the drive's watchdog on the host (0x1016)
    mode: int = o.MODE_CYCLIC_SYNC_TORQUE
    reply_window: float = 0.0005  # [s] longest wait for this SYNC's TPDOs
    torque_limit: float = 20.0  # [N·m] output; refused beyond
    drive: Fha14cDrive = field(default=FHA_14C_100_DRIVE)

    def __post_init__(self) -> None:
        check_range("node_id", self.node_id, 1, 127)
        check_range("host_id", self.host_id, 1, 127)
        check_range("period", self.period, 1e-4, 0.1, "s")
        check_range("heartbeat_every", self.heartbeat_every, 1, 1000)
        heartbeat_period = self.heartbeat_every * self.period
        check_range("heartbeat_timeout", self.heartbeat_timeout, 2.0 * heartbeat_period, 65.0,
                    "s")
        if self.mode not in o.TORQUE_MODES:
            raise BridgeError("out_of_range", f"mode = {self.mode} is not one of 4, 10")
        check_range("reply_window", self.reply_window, 0.0, self.period, "s")
        check_range("torque_limit", self.torque_limit, 0.0, self.drive.peak_torque, "N·m")


@dataclass(frozen=True, slots=True)
class Cia402Reading:
    """What one period brought back."""

    state: str  # CiA 402 state from the statusword
    position: float  # [rad] output angle (0x6064)
    velocity: float  # [rad/s] output speed (0x606C)
    torque: float  # [N·m] output torque the drive applies (0x6077)
    statusword: int
    complete: bool  # TPDO1 and TPDO2 of this SYNC both arrived
    fault: str | None  # the drive's fault, or None
    io_time: float  # [s] send + wait, on the clock


def send_host_heartbeat(network: canopen.Network, host_id: int) -> None:
    """The host's heartbeat (NMT operational), which every drive's 0x1016 watches."""
    network.send_message(0x700 + host_id, bytes([_HEARTBEAT_OPERATIONAL]))


def send_sync(network: canopen.Network) -> None:
    """One SYNC: every drive on the bus applies its RPDOs and sends its TPDOs."""
    network.send_message(_SYNC, b"")


def collect(network: canopen.Network, clock: Clock, drives: tuple[Cia402Drive, ...],
            deadline: float) -> None:
    """Read frames (``bus.recv``) into ``network.notify`` until no drive of ``drives`` owes
    a TPDO or ``deadline`` [s, on the clock] has passed (a receive that times out also ends
    the wait, so a stopped clock cannot hang the loop)."""
    bus = network.bus
    assert bus is not None
    while any(d.owes for d in drives):
        remaining = deadline - clock.now()
        msg = bus.recv(max(remaining, 0.0))
        if msg is None:
            return  # the window passed (or, on a stopped clock, one empty wait)
        if not msg.is_error_frame and not msg.is_remote_frame:
            network.notify(msg.arbitration_id, msg.data, msg.timestamp)


#: [periods] a drive has to reach OPERATION ENABLED after an enable
ENABLE_PERIODS = 10


def drive_fault(drive: Cia402Drive, reading: Cia402Reading) -> str | None:
    """The drive's fault after a period, as text: an EMCY received since the last call (even
    one the drive reset again within the period, such as a heartbeat loss the next host
    heartbeat clears), else the reading's (the active EMCY or the statusword's fault bit)."""
    emcys = drive.take_emcys()
    return emcys[0] if emcys else reading.fault


class EnableWatch:
    """After an enable, the drive must show OPERATION ENABLED within :data:`ENABLE_PERIODS`
    periods, and, once it has, never leave it while torque is meant to be on."""

    def __init__(self, node_id: int) -> None:
        self._node = node_id
        self._armed = False
        self._reached = False
        self._deadline = 0  # drive period by which OPERATION ENABLED must show

    def arm(self, periods: int) -> None:
        """Torque on from drive period ``periods``."""
        self._armed, self._reached = True, False
        self._deadline = periods + ENABLE_PERIODS

    def disarm(self) -> None:
        self._armed = False

    def check(self, reading: Cia402Reading, periods: int) -> str | None:
        """What is wrong with the drive's state in this period's complete ``reading``, or
        None."""
        if not self._armed or not reading.complete:
            return None
        if reading.state == o.OPERATION_ENABLED:
            self._reached = True
            return None
        if self._reached:
            return f"drive {self._node} left OPERATION ENABLED: {reading.state}"
        if periods > self._deadline:
            return f"drive {self._node} did not enable: {reading.state}"
        return None


class Cia402Drive:
    """One CiA 402 drive, stepped by :meth:`cycle` (module docstring), or by a
    :class:`~exocore.bridges.cia402.bus.Cia402Bus` with others on the same bus."""

    def __init__(self, network: canopen.Network, clock: Clock,
                 config: Cia402DriveConfig | None = None) -> None:
        self.config = config or Cia402DriveConfig()
        self._network = network
        self._clock = clock
        cfg = self.config
        self._node = network.add_node(cfg.node_id, o.build_object_dictionary(cfg.node_id,
                                                                              cfg.drive))
        self._want_enabled = False
        self._want_reset = False
        self._last_cw = o.CMD_DISABLE_VOLTAGE
        self._periods = 0
        self._statusword = 0
        self._counts = 0
        self._velocity = 0
        self._torque = 0
        self._owed = {1: 0, 2: 0}  # TPDO number -> frames still due for SYNCs sent
        self._emcy: str | None = None  # the active EMCY, until the drive's error reset
        self._emcys_seen: list[str] = []  # every EMCY since take_emcys(), even if reset since
        self._started = False
        network.subscribe(0x180 + cfg.node_id, self._on_tpdo1)
        network.subscribe(0x280 + cfg.node_id, self._on_tpdo2)
        network.subscribe(0x080 + cfg.node_id, self._on_emcy)

    # ------------------------------------------------------------------ configuration

    def _write(self, index: int, value: int, subindex: int | None = None) -> None:
        var = self._node.sdo[index] if subindex is None else self._node.sdo[index][subindex]
        var.raw = value
        back = var.raw
        if back != value:
            raise BridgeError("protocol", f"drive {self.config.node_id}: 0x{index:04X} reads "
                              f"back {back}, written {value}")

    def _read(self, index: int, subindex: int | None = None) -> int:
        var = self._node.sdo[index] if subindex is None else self._node.sdo[index][subindex]
        return int(var.raw)

    def configure(self) -> None:
        """SDO configuration with read-back (the network's notifier must be running)."""
        cfg = self.config
        node = cfg.node_id
        try:
            supported = self._read(o.SUPPORTED_DRIVE_MODES)
            if not supported & o.SUPPORTED_MODE_BITS[cfg.mode]:
                raise BridgeError("hardware_error", f"drive {node}: mode {cfg.mode} is not "
                                  f"supported (0x6502 = 0x{supported:08X})")
            gear = (self._read(o.GEAR_RATIO, 1), self._read(o.GEAR_RATIO, 2))
            if gear[0] != cfg.drive.gear_ratio * gear[1]:
                raise BridgeError("hardware_error", f"drive {node}: gear ratio 0x6091 is "
                                  f"{gear[0]}/{gear[1]}, the actuator's is "
                                  f"{cfg.drive.gear_ratio}/1")
            rated = self._read(o.MOTOR_RATED_TORQUE)
            if rated != cfg.drive.rated_torque_mnm:
                raise BridgeError("hardware_error", f"drive {node}: motor rated torque 0x6076 "
                                  f"is {rated} mN·m, expected {cfg.drive.rated_torque_mnm}")
            self._write(o.CONTROLWORD, o.CMD_DISABLE_VOLTAGE)
            self._write(o.CYCLE_PERIOD, round(cfg.period * 1e6))
            self._write(o.QUICK_STOP_OPTION, 0)  # torque off at once (docs/hardware.md)
            self._write(o.ABORT_CONNECTION_OPTION, o.ABORT_QUICK_STOP)
            self._write(o.CONSUMER_HEARTBEAT, o.heartbeat_consumer_value(
                cfg.host_id, round(cfg.heartbeat_timeout * 1000)), 1)
            self._write(o.MODES_OF_OPERATION, cfg.mode)
            if self._read(o.MODES_OF_OPERATION_DISPLAY) != cfg.mode:
                raise BridgeError("protocol", f"drive {node}: 0x6061 does not show mode "
                                  f"{cfg.mode}")
            self._configure_pdos()
            self._statusword = self._read(o.STATUSWORD)  # the first period starts from it
        except canopen.SdoAbortedError as e:
            raise BridgeError("protocol", f"drive {node}: SDO refused ({e})") from e
        except canopen.SdoCommunicationError as e:
            raise BridgeError("timeout", f"drive {node}: no SDO answer ({e})") from e

    def _configure_pdos(self) -> None:
        self._node.pdo.read()  # every map's present COB-ID, so save() rewrites them all
        layout = ((self._node.rpdo[1], o.RPDO1_MAPPING), (self._node.tpdo[1], o.TPDO1_MAPPING),
                  (self._node.tpdo[2], o.TPDO2_MAPPING))
        for pdo, mapping in layout:
            pdo.clear()
            for index, _ in mapping:
                pdo.add_variable(index)
            pdo.trans_type = o.SYNCHRONOUS
            pdo.enabled = True
        for pdo in (self._node.tpdo[3], self._node.tpdo[4], self._node.rpdo[2],
                    self._node.rpdo[3], self._node.rpdo[4]):
            pdo.clear()
            pdo.enabled = False
        self._node.pdo.save()
        for pdo, mapping in layout:
            pdo.read()
            got = tuple((var.index, var.length) for var in pdo)
            if got != mapping or pdo.trans_type != o.SYNCHRONOUS:
                raise BridgeError("protocol", f"drive {self.config.node_id}: {pdo.name} "
                                  f"reads back as {got}, type {pdo.trans_type}")

    def start(self) -> None:
        """Stop canopen's receive thread (from now on :meth:`cycle` reads the bus) and set
        the node OPERATIONAL."""
        if self._network.notifier is not None:
            self._network.notifier.stop()
        self._node.nmt.state = "OPERATIONAL"
        self._started = True

    # ------------------------------------------------------------------ commands

    def enable(self) -> None:
        """Step towards OPERATION ENABLED (one transition per period)."""
        self._want_enabled = True

    def disable(self) -> None:
        """Torque off: disable voltage from the next period on."""
        self._want_enabled = False

    def reset_fault(self) -> None:
        """Clear a fault (0, then the bit-7 edge); the drive then starts from SWITCH ON
        DISABLED."""
        self._want_reset = True

    @property
    def periods(self) -> int:
        """SYNCs sent so far."""
        return self._periods

    def take_emcys(self) -> list[str]:
        """The EMCYs (other than error resets) received since the last call, as text: one
        the drive has reset again within the same period (a heartbeat loss the next host
        heartbeat clears) still counts."""
        seen, self._emcys_seen = self._emcys_seen, []
        return seen

    @property
    def fault(self) -> str | None:
        """The drive's fault: the active EMCY, else the statusword's fault bit; or None."""
        if self._emcy is not None:
            return self._emcy
        if self._statusword & o.SW_FAULT:
            return f"drive {self.config.node_id}: FAULT (statusword 0x{self._statusword:04X})"
        return None

    # ------------------------------------------------------------------ the period

    def _next_controlword(self, state: str) -> int:
        if state == o.FAULT:
            if self._want_reset and self._last_cw & o.CW_FAULT_RESET == 0:
                return o.CMD_FAULT_RESET
            return o.CMD_DISABLE_VOLTAGE
        self._want_reset = False
        if not self._want_enabled:
            return o.CMD_DISABLE_VOLTAGE
        return {o.SWITCH_ON_DISABLED: o.CMD_SHUTDOWN, o.READY_TO_SWITCH_ON: o.CMD_SWITCH_ON,
                o.SWITCHED_ON: o.CMD_ENABLE_OPERATION,
                o.OPERATION_ENABLED: o.CMD_ENABLE_OPERATION}.get(state, o.CMD_DISABLE_VOLTAGE)

    def cycle(self, torque: float) -> Cia402Reading:
        """One period: command ``torque`` [N·m] at the output (applied from this SYNC on if
        the drive is enabled), SYNC, and collect this SYNC's TPDOs."""
        t0 = self._clock.now()
        heartbeat = self._periods % self.config.heartbeat_every == 0
        try:
            self.send_command(torque)
            if heartbeat:
                send_host_heartbeat(self._network, self.config.host_id)
            send_sync(self._network)
            collect(self._network, self._clock, (self,), t0 + self.config.reply_window)
        except can.CanError as e:
            raise BridgeError("link_lost", f"drive {self.config.node_id}: {e}") from e
        return self.reading(self._clock.now() - t0)

    def send_command(self, torque: float) -> None:
        """This period's RPDO1 (controlword, ``torque`` [N·m] at the output), for the SYNC
        the caller sends next; from then on the drive owes that SYNC's TPDOs. Raises
        ``can.CanError`` when the bus is gone."""
        if not self._started:
            raise BridgeError("not_open", f"drive {self.config.node_id}: not started")
        cfg = self.config
        if not math.isfinite(torque) or abs(torque) > cfg.torque_limit:
            raise BridgeError("out_of_range", f"torque = {torque} N·m is outside ±"
                              f"{cfg.torque_limit} N·m")
        state = o.decode_statusword(self._statusword)
        cw = self._next_controlword(state)
        self._last_cw = cw
        # sent whatever the state: the drive applies no torque outside OPERATION ENABLED, and
        # the host's idea of the state may be a period old
        permille = cfg.drive.permille_for(torque)
        self._network.send_message(0x200 + cfg.node_id, struct.pack("<Hh", cw, permille))
        self._periods += 1
        # TPDOs still owed by earlier SYNCs come first; a late pair must not pass for
        # this SYNC's (at most two periods of debt: a silent drive owes nothing forever)
        self._owed = {k: min(n, 2) + 1 for k, n in self._owed.items()}

    @property
    def owes(self) -> bool:
        """TPDOs of a SYNC sent are still due."""
        return any(self._owed.values())

    def reading(self, io_time: float) -> Cia402Reading:
        """What the TPDOs received so far say (complete: this SYNC's have all come)."""
        drive = self.config.drive
        return Cia402Reading(
            state=o.decode_statusword(self._statusword), position=drive.position_for(self._counts),
            velocity=drive.velocity_for(self._velocity), torque=drive.torque_for(self._torque),
            statusword=self._statusword, complete=not self.owes, fault=self.fault,
            io_time=io_time)

    # ------------------------------------------------------------------ receive

    def _on_tpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) >= 8:
            self._statusword, self._counts, self._torque = struct.unpack_from("<Hih", data)
            self._owed[1] = max(0, self._owed[1] - 1)

    def _on_tpdo2(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) >= 4:
            (self._velocity,) = struct.unpack_from("<i", data)
            self._owed[2] = max(0, self._owed[2] - 1)

    def _on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 3:
            return
        code, register = struct.unpack_from("<HB", data)
        if code & 0xFF00 == 0:
            self._emcy = None  # error reset
            return
        self._emcy = (f"drive {self.config.node_id}: EMCY 0x{code:04X} ({o.emcy_text(code)}), "
                      f"register 0x{register:02X}")
        self._emcys_seen.append(self._emcy)
        log.warning("%s", self._emcy)
