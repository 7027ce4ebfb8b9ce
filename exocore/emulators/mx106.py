"""An emulated Dynamixel MX-106 on a pseudo-terminal, speaking Protocol 1.0 or 2.0.

The emulator owns the *master* side of ``os.openpty()``; a driver (ours, or ROBOTIS's
``dynamixel_sdk``) opens the *slave* path :attr:`Mx106Emulator.port` as if it were a USB serial
adapter, with pyserial. A background thread (:meth:`start` / :meth:`stop`, or ``with``) parses
instruction packets, answers them from a control-table byte array laid out as the real one
(:class:`~exocore.bridges.dynamixel.P1Table` / :class:`~exocore.bridges.dynamixel.P2Table`),
and runs a 1-DOF servo model:

    J ω̇ = K_t · i − b · ω,     θ̇ = ω

with ``i`` the applied current: the goal (P1 Goal Torque(71) × 4.5 mA with its direction bit,
capped at Torque Limit(34); P2 Goal Current(102) × 3.36 mA) when torque is enabled *and* the
servo is in torque/current mode, else 0 (position and wheel modes are not emulated: the
servo then applies nothing). Between two updates ``i`` is constant, so the model is integrated
exactly:

    ω(t+Δ) = ω∞ + (ω − ω∞) e^(−Δ/τ),
    θ(t+Δ) = θ + ω∞ Δ + (ω − ω∞) τ (1 − e^(−Δ/τ)),    ω∞ = K_t i / b,  τ = J / b,

which makes the motion independent of how often the model is updated. Time comes from the
clock passed in: a :class:`~exocore.clock.ManualClock` makes motion and the bus
watchdog deterministic (they advance only when the test advances the clock), a
:class:`~exocore.clock.MonotonicClock` makes a real-time servo. :meth:`step` brings
the model to ``clock.now()``; the thread calls it on every packet and every poll interval.

Protocol behaviour emulated: Ping, Read, Write, Sync Write, Bulk Read (P1 and P2) and Sync
Read (P2); broadcast id; Status Return Level; Return Delay Time (as a real wait); checksum /
CRC checked on every instruction (a bad one is answered with the checksum error bit / CRC
error number); P2 EEPROM (0–63) writable only with torque off (access error); P2 read-only
items (access error); P2 Goal Current beyond Current Limit(38) (data limit error); the P2
**bus watchdog** (98): with torque on and the watchdog armed, no instruction packet for its
time stops the output, sets 98 to −1 and turns the goal items read-only (data range error)
until 98 is written 0. Faults on demand: :attr:`silent` (stop answering: instructions are
still executed, no status packet is sent, as with a broken return line),
:attr:`corrupt_replies` (bad checksum/CRC on every reply), :attr:`reply_delay` [s], and
:meth:`set_error_bits` (P1: status error byte; P2: Hardware Error Status(70) + alert bit; a bit
that is also in Shutdown(18/63) stops the output, as the real servo does).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import select
import struct
import threading
import tty
from dataclasses import dataclass
from types import TracebackType

from exocore.bridges.dynamixel import (
    BROADCAST_ID,
    INST_BULK_READ,
    INST_PING,
    INST_READ,
    INST_SYNC_READ,
    INST_SYNC_WRITE,
    INST_WRITE,
    MODEL_NUMBER,
    P1_CURRENT_UNIT,
    P1_CURRENT_ZERO,
    P1_DIRECTION_BIT,
    P1_SPEED_UNIT,
    P2_ALERT,
    P2_CURRENT_MODE,
    P2_CURRENT_UNIT,
    P2_VELOCITY_UNIT,
    P2_WATCHDOG_TRIPPED,
    P2_WATCHDOG_UNIT,
    POSITION_UNIT,
    RETURN_DELAY_UNIT,
    STALL_TORQUE_12V,
    TAU,
    TORQUE_CONSTANT,
    P1Table,
    P2Table,
    PacketError,
    decode_frame,
    find_frame,
    p1_packet,
    p2_status_packet,
)
from exocore.clock import Clock
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

# Protocol 1.0 status error bits the emulator raises itself
_P1_RANGE = 0x08
_P1_CHECKSUM = 0x10
_P1_INSTRUCTION = 0x40
# Protocol 2.0 error numbers
_P2_RESULT_FAIL = 1
_P2_INSTRUCTION = 2
_P2_CRC = 3
_P2_DATA_RANGE = 4
_P2_DATA_LIMIT = 6
_P2_ACCESS = 7

_P1_READ_ONLY = frozenset((0, 1, 2, *range(36, 47), 50, 51))
_P2_READ_ONLY = frozenset((*range(0, 7), 69, 70, *range(120, 148)))
_P2_GOALS = frozenset((*range(100, 108), *range(116, 120)))  # read-only after a watchdog trip


@dataclass(frozen=True, slots=True)
class ServoParams:
    """The emulated joint: motor and load, at the output shaft."""

    inertia: float = 0.01  # [kg·m²] horn + foot plate
    damping: float = 0.5  # [N·m·s/rad] viscous friction of gears and load
    torque_constant: float = TORQUE_CONSTANT  # [N·m/A]
    initial_position: float = math.pi  # [rad] raw angle at power-up (2048 counts)
    temperature: int = 35  # [°C]
    voltage: float = 12.0  # [V]
    firmware_version: int = 45
    moving_threshold: float = 0.02  # [rad/s] Moving flag above this speed

    def __post_init__(self) -> None:
        check_range("inertia", self.inertia, 1e-6, 10.0, "kg·m²")
        check_range("damping", self.damping, 1e-4, 100.0, "N·m·s/rad")
        check_range("torque_constant", self.torque_constant, 0.1, 10.0, "N·m/A")
        check_range("initial_position", self.initial_position, 0.0, TAU, "rad")
        check_range("temperature", self.temperature, -5, 100, "°C")
        check_range("voltage", self.voltage, 0.0, 25.5, "V")
        check_range("firmware_version", self.firmware_version, 0, 255)
        check_range("moving_threshold", self.moving_threshold, 0.0, 10.0, "rad/s")


class Mx106Emulator:
    """One emulated MX-106 on a pty (see the module docstring)."""

    def __init__(self, protocol: int, clock: Clock, servo_id: int = 1,
                 params: ServoParams | None = None, poll_interval: float = 0.002) -> None:
        if protocol not in (1, 2):
            raise ConfigError("protocol", f"protocol = {protocol!r} is not one of 1, 2")
        check_range("servo_id", servo_id, 0, 252)
        check_range("poll_interval", poll_interval, 1e-4, 0.1, "s")
        self.protocol = protocol
        self.servo_id = servo_id
        self.params = params or ServoParams()
        self._clock = clock
        self._poll = poll_interval
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: a byte pipe like a UART
        self._port = os.ttyname(self._slave)
        self._closed = False
        # servo state, raw (CCW-positive) coordinates
        self._theta = self.params.initial_position  # [rad]
        self._omega = 0.0  # [rad/s]
        self._t = clock.now()  # [s] model time
        self._t0 = self._t
        self._last_packet = self._t  # [s] for the bus watchdog
        self._tripped = False
        self._error_bits = 0
        self.packets_received = 0  # instruction packets addressed to us (or broadcast)
        # faults
        self.silent = False
        self.corrupt_replies = False
        self.reply_delay = 0.0  # [s] extra wait before every reply
        self._table = bytearray(P1Table.SIZE if protocol == 1 else P2Table.SIZE)
        self._factory_defaults()
        self._update_present()

    # ------------------------------------------------------------------ setup

    def _factory_defaults(self) -> None:
        p = self.params
        if self.protocol == 1:
            t = P1Table
            self._put(t.MODEL_NUMBER, MODEL_NUMBER[1], 2)
            self._put(t.FIRMWARE_VERSION, p.firmware_version, 1)
            self._put(t.ID, self.servo_id, 1)
            self._put(t.BAUD_RATE, 1, 1)  # 1 Mbit/s
            self._put(t.RETURN_DELAY, 250, 1)
            self._put(t.CCW_ANGLE_LIMIT, 4095, 2)
            self._put(t.TEMPERATURE_LIMIT, 80, 1)
            self._put(t.MIN_VOLTAGE, 60, 1)
            self._put(t.MAX_VOLTAGE, 160, 1)
            self._put(t.MAX_TORQUE, 1023, 2)
            self._put(t.STATUS_RETURN_LEVEL, 2, 1)
            self._put(t.ALARM_LED, 36, 1)
            self._put(t.SHUTDOWN, 36, 1)  # overheating | overload
            self._put(t.TORQUE_LIMIT, 1023, 2)
            self._put(t.CURRENT, P1_CURRENT_ZERO, 2)
        else:
            t2 = P2Table
            self._put(t2.MODEL_NUMBER, MODEL_NUMBER[2], 2)
            self._put(t2.FIRMWARE_VERSION, p.firmware_version, 1)
            self._put(t2.ID, self.servo_id, 1)
            self._put(t2.BAUD_RATE, 3, 1)  # 1 Mbit/s
            self._put(t2.RETURN_DELAY, 250, 1)
            self._put(t2.OPERATING_MODE, 3, 1)  # position control
            self._put(t2.PROTOCOL_VERSION, 2, 1)
            self._put(t2.CURRENT_LIMIT, 2047, 2)
            self._put(t2.SHUTDOWN, 52, 1)  # overload | electrical shock | overheating
            self._put(t2.STATUS_RETURN_LEVEL, 2, 1)

    # ------------------------------------------------------------------ registers

    def _put(self, addr: int, value: int, size: int) -> None:
        self._table[addr:addr + size] = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    def _get(self, addr: int, size: int, signed: bool = False) -> int:
        return int.from_bytes(self._table[addr:addr + size], "little", signed=signed)

    def register(self, address: int, size: int = 1, signed: bool = False) -> int:
        """A control-table item as the servo holds it now."""
        with self._lock:
            self.step()
            return self._get(address, size, signed)

    def set_register(self, address: int, value: int, size: int = 1) -> None:
        """Change a control-table item directly (test set-up: no packet, no checks)."""
        with self._lock:
            self._put(address, value, size)

    # ------------------------------------------------------------------ state for tests

    @property
    def port(self) -> str:
        """The pty slave path to open as a serial port."""
        return self._port

    @property
    def torque_enabled(self) -> bool:
        with self._lock:
            t = P1Table.TORQUE_ENABLE if self.protocol == 1 else P2Table.TORQUE_ENABLE
            return self._table[t] == 1

    @property
    def goal_current(self) -> float:
        """[A] the goal as written (CCW positive), whether or not it is applied."""
        with self._lock:
            if self.protocol == 1:
                v = self._get(P1Table.GOAL_TORQUE, 2)
                mag = (v & 0x3FF) * P1_CURRENT_UNIT
                return -mag if v & P1_DIRECTION_BIT else mag
            return self._get(P2Table.GOAL_CURRENT, 2, signed=True) * P2_CURRENT_UNIT

    @property
    def goal_torque(self) -> float:
        """[N·m] raw-axis torque the goal asks for."""
        return self.params.torque_constant * self.goal_current

    @property
    def applied_current(self) -> float:
        """[A] what the motor gets now (0 with torque off, after a watchdog trip or shutdown)."""
        with self._lock:
            self.step()
            return self._applied_current()

    @property
    def position(self) -> float:
        """[rad] raw shaft angle, continuous (not wrapped)."""
        with self._lock:
            self.step()
            return self._theta

    @property
    def velocity(self) -> float:
        """[rad/s] raw shaft speed."""
        with self._lock:
            self.step()
            return self._omega

    @property
    def watchdog_tripped(self) -> bool:
        with self._lock:
            self.step()
            return self._tripped

    def set_position(self, theta: float, omega: float = 0.0) -> None:
        """Move the shaft (test set-up, e.g. a known homing pose)."""
        with self._lock:
            self.step()
            self._theta, self._omega = float(theta), float(omega)
            self._update_present()

    def set_error_bits(self, bits: int) -> None:
        """Raise (or, with 0, clear) device errors: Protocol 1.0 status error bits (e.g. 0x20
        overload, 0x04 overheating), Protocol 2.0 Hardware Error Status(70) bits (same two
        values). Bits also in Shutdown stop the output like the real servo: P1 Torque
        Limit(34) := 0, P2 Torque Enable(64) := 0."""
        with self._lock:
            self.step()
            self._error_bits = bits & 0xFF
            if self.protocol == 1:
                if bits & self._table[P1Table.SHUTDOWN]:
                    self._put(P1Table.TORQUE_LIMIT, 0, 2)
            else:
                self._table[P2Table.HARDWARE_ERROR_STATUS] = bits & 0xFF
                if bits & self._table[P2Table.SHUTDOWN]:
                    self._table[P2Table.TORQUE_ENABLE] = 0

    # ------------------------------------------------------------------ dynamics

    def _applied_current(self) -> float:
        if self.protocol == 1:
            t = P1Table
            if self._table[t.TORQUE_ENABLE] != 1 or self._table[t.TORQUE_CONTROL_MODE] != 1:
                return 0.0
            v = self._get(t.GOAL_TORQUE, 2)
            mag = min(v & 0x3FF, self._get(t.TORQUE_LIMIT, 2)) * P1_CURRENT_UNIT
            return -mag if v & P1_DIRECTION_BIT else mag
        t2 = P2Table
        if (self._table[t2.TORQUE_ENABLE] != 1 or self._table[t2.OPERATING_MODE] != P2_CURRENT_MODE
                or self._tripped):
            return 0.0
        return self._get(t2.GOAL_CURRENT, 2, signed=True) * P2_CURRENT_UNIT

    def _integrate(self, dt: float) -> None:
        if dt <= 0.0:
            return
        p = self.params
        w_inf = p.torque_constant * self._applied_current() / p.damping
        tc = p.inertia / p.damping
        e = math.exp(-dt / tc)
        self._theta += w_inf * dt + (self._omega - w_inf) * tc * (1.0 - e)
        self._omega = w_inf + (self._omega - w_inf) * e

    def _watchdog_deadline(self) -> float | None:
        if self.protocol != 2 or self._tripped:
            return None
        wd = self._table[P2Table.BUS_WATCHDOG]
        if not 1 <= wd <= 127 or self._table[P2Table.TORQUE_ENABLE] != 1:
            return None
        return self._last_packet + wd * P2_WATCHDOG_UNIT

    def step(self) -> None:
        """Bring the model to ``clock.now()``; trip the bus watchdog at its exact time."""
        with self._lock:
            now = self._clock.now()
            if now <= self._t:
                return
            deadline = self._watchdog_deadline()
            if deadline is not None and deadline < now:
                self._integrate(max(0.0, deadline - self._t))
                self._t = max(self._t, deadline)
                self._tripped = True
                self._table[P2Table.BUS_WATCHDOG] = P2_WATCHDOG_TRIPPED
                log.info("emulated MX-106 id %d: bus watchdog expired", self.servo_id)
            self._integrate(now - self._t)
            self._t = now
            self._update_present()

    def _update_present(self) -> None:
        p = self.params
        i = self._applied_current()
        counts = round(self._theta / POSITION_UNIT)
        tick = round((self._t - self._t0) * 1e3) % 32768  # [ms]
        moving = 1 if abs(self._omega) > p.moving_threshold else 0
        if self.protocol == 1:
            t = P1Table
            self._put(t.PRESENT_POSITION, counts % 4096, 2)
            mag = min(round(abs(self._omega) / P1_SPEED_UNIT), 1023)
            self._put(t.PRESENT_SPEED, mag | (P1_DIRECTION_BIT if self._omega < 0 and mag else 0),
                      2)
            tau = p.torque_constant * i
            load = min(round(abs(tau) / STALL_TORQUE_12V * 1000), 1023)  # 0.1 % of max
            self._put(t.PRESENT_LOAD, load | (P1_DIRECTION_BIT if tau < 0 and load else 0), 2)
            self._table[t.PRESENT_VOLTAGE] = round(p.voltage * 10)
            self._table[t.PRESENT_TEMPERATURE] = p.temperature
            self._table[t.MOVING] = moving
            self._put(t.REALTIME_TICK, tick, 2)
            self._put(t.CURRENT, P1_CURRENT_ZERO + round(i / P1_CURRENT_UNIT), 2)
        else:
            t2 = P2Table
            self._put(t2.PRESENT_CURRENT, round(i / P2_CURRENT_UNIT), 2)
            self._put(t2.PRESENT_VELOCITY, round(self._omega / P2_VELOCITY_UNIT), 4)
            self._put(t2.PRESENT_POSITION, counts, 4)
            self._put(t2.PRESENT_INPUT_VOLTAGE, round(p.voltage * 10), 2)
            self._table[t2.PRESENT_TEMPERATURE] = p.temperature
            self._table[t2.MOVING] = moving
            self._put(t2.REALTIME_TICK, tick, 2)

    # ------------------------------------------------------------------ thread

    def start(self) -> Mx106Emulator:
        if self._closed:
            raise RuntimeError("emulator was stopped; make a new one")
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"mx106-emu-{self.servo_id}",
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the pty. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if not self._closed:
            self._closed = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def __enter__(self) -> Mx106Emulator:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _run(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], self._poll)
            except (OSError, ValueError):  # fd closed under us: stopping
                return
            self.step()
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            buf += data
            self._drain(buf)

    def _drain(self, buf: bytearray) -> None:
        header_len = 2 if self.protocol == 1 else 4
        while True:
            start, end = find_frame(self.protocol, buf)
            if start < 0:
                del buf[: max(0, len(buf) - (header_len - 1))]
                return
            if start > 0:
                del buf[:start]
                continue
            if end > len(buf):
                return
            frame = bytes(buf[:end])
            del buf[:end]
            self._handle(frame)

    # ------------------------------------------------------------------ packets

    def _handle(self, frame: bytes) -> None:
        sid = frame[2] if self.protocol == 1 else frame[4]
        try:
            _, inst, params = decode_frame(self.protocol, frame)
        except PacketError:
            if sid == self.servo_id:
                self._reply(_P1_CHECKSUM if self.protocol == 1 else _P2_CRC, b"", force=True)
            return
        with self._lock:
            self.step()
            self._last_packet = self._clock.now()  # any instruction feeds the watchdog
            if sid not in (self.servo_id, BROADCAST_ID):
                return
            self.packets_received += 1
            # the level in force when the packet arrived decides its reply
            level = self._table[P1Table.STATUS_RETURN_LEVEL if self.protocol == 1
                                else P2Table.STATUS_RETURN_LEVEL]
            if self.protocol == 1:
                reply = self._dispatch_p1(sid, inst, params)
            else:
                reply = self._dispatch_p2(sid, inst, params)
            self._update_present()
        if reply is not None:
            error, data, is_ping_or_read = reply
            if inst == INST_PING or level == 2 or (level == 1 and is_ping_or_read):
                self._reply(error, data)

    def _read_range_ok(self, addr: int, n: int) -> bool:
        return n >= 1 and addr + n <= len(self._table)

    # Each dispatcher returns (error, data, is_read) for a reply, or None for no reply.

    def _dispatch_p1(self, sid: int, inst: int, params: bytes
                     ) -> tuple[int, bytes, bool] | None:
        bcast = sid == BROADCAST_ID
        if inst == INST_PING:
            return None if bcast else (0, b"", True)
        if inst == INST_READ and len(params) == 2 and not bcast:
            addr, n = params
            if not self._read_range_ok(addr, n):
                return (_P1_RANGE, b"", True)
            return (0, bytes(self._table[addr:addr + n]), True)
        if inst == INST_WRITE and len(params) >= 2:
            err = self._write_p1(params[0], params[1:])
            return None if bcast else (err, b"", False)
        if inst == INST_SYNC_WRITE and len(params) >= 2:
            addr, n = params[0], params[1]
            body = params[2:]
            for k in range(0, len(body) - n, n + 1):
                if body[k] == self.servo_id:
                    self._write_p1(addr, body[k + 1:k + 1 + n])
            return None
        if inst == INST_BULK_READ and len(params) >= 4 and params[0] == 0x00:
            # first entry for our id only (e-Manual); with one servo on the bus there is no
            # preceding status packet to wait for
            for k in range(1, len(params) - 2, 3):
                n, entry_id, addr = params[k], params[k + 1], params[k + 2]
                if entry_id == self.servo_id:
                    if not self._read_range_ok(addr, n):
                        return (_P1_RANGE, b"", True)
                    return (0, bytes(self._table[addr:addr + n]), True)
            return None
        return None if bcast else (_P1_INSTRUCTION, b"", False)

    def _write_p1(self, addr: int, data: bytes) -> int:
        t = P1Table
        if addr + len(data) > t.SIZE or any(a in _P1_READ_ONLY
                                            for a in range(addr, addr + len(data))):
            return _P1_RANGE
        if addr <= t.GOAL_TORQUE < addr + len(data) and addr + len(data) >= t.GOAL_TORQUE + 2:
            k = t.GOAL_TORQUE - addr
            if (data[k] | (data[k + 1] << 8)) > 2047:
                return _P1_RANGE
        if addr <= t.TORQUE_ENABLE < addr + len(data) and data[t.TORQUE_ENABLE - addr] > 1:
            return _P1_RANGE
        self._table[addr:addr + len(data)] = data
        return 0

    def _dispatch_p2(self, sid: int, inst: int, params: bytes
                     ) -> tuple[int, bytes, bool] | None:
        bcast = sid == BROADCAST_ID
        if inst == INST_PING:
            model = self._get(P2Table.MODEL_NUMBER, 2)
            return (0, struct.pack("<HB", model, self._table[P2Table.FIRMWARE_VERSION]), True)
        if inst == INST_READ and len(params) == 4 and not bcast:
            addr, n = struct.unpack("<HH", params)
            if not self._read_range_ok(addr, n):
                return (_P2_ACCESS, b"", True)
            return (0, bytes(self._table[addr:addr + n]), True)
        if inst == INST_WRITE and len(params) >= 3:
            addr = params[0] | (params[1] << 8)
            err = self._write_p2(addr, params[2:])
            return None if bcast else (err, b"", False)
        if inst == INST_SYNC_READ and len(params) >= 5 and bcast:
            addr, n = struct.unpack("<HH", params[:4])
            if self.servo_id not in params[4:]:
                return None
            if not self._read_range_ok(addr, n):
                return (_P2_ACCESS, b"", True)
            return (0, bytes(self._table[addr:addr + n]), True)
        if inst == INST_SYNC_WRITE and len(params) >= 5:
            addr, n = struct.unpack("<HH", params[:4])
            body = params[4:]
            for k in range(0, len(body) - n, n + 1):
                if body[k] == self.servo_id:
                    self._write_p2(addr, body[k + 1:k + 1 + n])
            return None
        if inst == INST_BULK_READ and len(params) >= 5 and bcast:
            for k in range(0, len(params) - 4, 5):
                entry_id = params[k]
                addr, n = struct.unpack("<HH", params[k + 1:k + 5])
                if entry_id == self.servo_id:
                    if not self._read_range_ok(addr, n):
                        return (_P2_ACCESS, b"", True)
                    return (0, bytes(self._table[addr:addr + n]), True)
            return None
        return None if bcast else (_P2_INSTRUCTION, b"", False)

    def _write_p2(self, addr: int, data: bytes) -> int:
        t = P2Table
        span = range(addr, addr + len(data))
        if addr + len(data) > t.SIZE or any(a in _P2_READ_ONLY for a in span):
            return _P2_ACCESS
        if self._table[t.TORQUE_ENABLE] == 1 and addr < t.TORQUE_ENABLE:
            return _P2_ACCESS  # EEPROM is locked while torque is on
        if self._tripped and any(a in _P2_GOALS for a in span):
            return _P2_DATA_RANGE  # goal items are read-only after a watchdog trip
        if t.TORQUE_ENABLE in span:
            v = data[t.TORQUE_ENABLE - addr]
            if v > 1:
                return _P2_DATA_RANGE
            if v == 1 and self._table[t.HARDWARE_ERROR_STATUS] & self._table[t.SHUTDOWN]:
                return _P2_RESULT_FAIL  # only a reboot re-enables torque after a shutdown
        if t.GOAL_CURRENT in span and t.GOAL_CURRENT + 1 in span:
            k = t.GOAL_CURRENT - addr
            goal = struct.unpack("<h", data[k:k + 2])[0]
            if abs(goal) > self._get(t.CURRENT_LIMIT, 2):
                return _P2_DATA_LIMIT
        if t.BUS_WATCHDOG in span:
            v = data[t.BUS_WATCHDOG - addr]
            if v == 0:
                self._tripped = False
            elif v > 127:
                return _P2_DATA_RANGE
        self._table[addr:addr + len(data)] = data
        return 0

    def _reply(self, error: int, data: bytes, force: bool = False) -> None:
        if self.silent:
            return
        if self.protocol == 1:
            err = error | (self._error_bits if not force else 0)
            out = bytearray(p1_packet(self.servo_id, err & 0x7F, data))
            delay_units = self._table[P1Table.RETURN_DELAY]
        else:
            err = error | (P2_ALERT if self._table[P2Table.HARDWARE_ERROR_STATUS] else 0)
            out = bytearray(p2_status_packet(self.servo_id, err, data))
            delay_units = self._table[P2Table.RETURN_DELAY]
        if self.corrupt_replies:
            out[-1] ^= 0xFF
        delay = delay_units * RETURN_DELAY_UNIT + self.reply_delay
        if delay > 0.0 and self._stop.wait(delay):
            return  # stopping
        view = memoryview(bytes(out))
        while view:
            try:
                n = os.write(self._master, view)
            except OSError:
                return
            view = view[n:]
