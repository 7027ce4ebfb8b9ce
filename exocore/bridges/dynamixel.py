"""ROBOTIS Dynamixel MX-106T driver (Protocol 1.0 and 2.0), torque-controlled, one servo.

Paper 000 (Alvarez Salcido et al. 2023, §3.2) drives the ankle with an MX-106T "which
generates up to 5.6 N·m", reading position and speed from the servo's own sensors over its
half-duplex UART. This module is that actuator as a :class:`~exocore.bridges.base.JointActuator`:

* **Packet codecs** (pure functions, tested byte-exact against the e-Manual examples and
  ROBOTIS's ``dynamixel_sdk``):

  - Protocol 1.0: ``FF FF ID LEN INST P1..Pn CHK`` with ``LEN = n + 2`` and
    ``CHK = ~(ID + LEN + INST + ΣP) & 0xFF``; a status packet carries an *error byte* in
    place of INST (bit 0 input voltage, 1 angle limit, 2 overheating, 3 range, 4 checksum,
    5 overload, 6 instruction).
  - Protocol 2.0: ``FF FF FD 00 ID LEN_L LEN_H INST P1..Pn CRC_L CRC_H`` with
    ``LEN = n + 3`` after byte stuffing (``FF FF FD`` inside INST..Pn becomes ``FF FF FD FD``),
    CRC-16 with polynomial x¹⁶ + x¹⁵ + x² + 1 (0x8005), initial value 0, MSB first, over every
    byte before the CRC. A status packet has INST = 0x55 followed by an error byte: bit 7 is
    the *alert* flag (look in Hardware Error Status(70)), bits 0–6 an error number (1 result
    fail, 2 instruction, 3 CRC, 4 data range, 5 data length, 6 data limit, 7 access).

* :class:`DynamixelLink`: one instruction → one status packet over a ``SerialTransport``,
  timing out on a :class:`~exocore.clock.Clock` (the driver never reads the time
  itself) and turning every failure into a :class:`BridgeError` with a stable code.

* :class:`Mx106`: the joint. Raw counts ↔ model coordinates are

      q   = s · wrap(θ_raw − θ₀),     θ_raw = counts · 2π/4096          [rad]
      q̇   = s · ω_raw                                                   [rad/s]
      τ   = s · K_t · i                                                 [N·m]

  with ``s = ±1`` the joint sign, ``θ₀`` the raw angle at model zero (the *Dynamixel offset*,
  set by :meth:`Mx106.home`) and ``wrap`` onto [−π, π): the MX-106's encoder is absolute over
  one turn, so a joint whose range is under one turn (the ankle's is 65°, paper Table 1) reads
  the same after a power cycle, and crossing the encoder's 4095 → 0 seam is harmless.

Torque constant. The servo is torque-controlled through its current loop, so joint torque is
converted to motor current with ``K_t = 8.4 N·m / 5.2 A = 1.615 N·m/A``: the MX-106 stall torque
and stall current at the recommended 12 V (e-Manual "MX-106T/R" and "MX-106(2.0)"
specifications, which list 1.615 N·m/A themselves; 1.667 at 11.1 V, 1.587 at 14.8 V). It is a
stall figure at the output shaft, so it includes the 225:1 gear train but not its friction
under motion; it is a configuration field for a joint calibrated on a torque sensor. The
paper's 5.6 N·m limit is then 3.47 A: 770 units of 4.5 mA (Protocol 1.0 Goal Torque(71),
0–1023 magnitude) or 1032 units of 3.36 mA (Protocol 2.0 Goal Current(102), ≤ Current
Limit(38) = 2047 by default).

Control tables (e-Manual, ROBOTIS-GIT/emanual ``docs/en/dxl/mx/mx-106.md`` and
``mx-106-2.md``):

=========================  ==========================  ==================================
item                       Protocol 1.0 (MX-106T)       Protocol 2.0 (MX-106(2.0) firmware)
=========================  ==========================  ==================================
model number               0 → **320**                  0 → **321** (not 320: the MX(2.0)
                                                        firmware reports its own number)
return delay (2 µs units)  5                            9
status return level        16                           68
torque enable              24                           64
torque / current mode      70 = 1 (torque ctrl mode)    11 = 0 (operating mode: current)
goal                       71 Goal Torque: 4.5 mA/unit, 102 Goal Current: 3.36 mA/unit,
                           0–1023 + bit 10 = CW         signed 16 bit
present position           36 (0–4095, 0.088°/unit)     132 (signed 32 bit)
present speed/velocity     38 (0.114 rpm, bit 10 = CW)  128 (0.229 rpm, signed 32 bit)
present load / current     40 load; 68 current =        126 current, 3.36 mA/unit
                           4.5 mA·(value − 2048)
temperature                43 [°C]                      146 [°C]
errors                     status error byte            70 Hardware Error Status
bus watchdog               none                         98 (20 ms units, 1–127; −1 tripped)
=========================  ==========================  ==================================

Raw direction: the e-Manual's CCW is positive (position counts up, bit 10 clear); Current(68)
"positive current flows" is taken to be CCW as well (the manual does not say; the Protocol 2.0
Present Current has the sign of Goal Current).

Reads. Protocol 1.0 reads with Bulk Read (0x92; 1.0 has no Sync Read). A Bulk Read names one
block per servo, so the single block 36…69 (34 bytes) returns position, speed, load, voltage,
temperature and Current(68) in one transaction; the torque reading comes from Current(68)
rather than Present Load(40), which the e-Manual calls "an inferred value … may be inaccurate".
The e-Manual also says Bulk Read "cannot be used to read a single module"; if a servo does not
answer it, set ``p1_read="read"`` for a plain READ of the same block (same bytes on the wire
minus two). Protocol 2.0 reads 126…146 (21 bytes: current, velocity, position, voltage,
temperature) with a plain READ: with one servo per bus a Sync Read buys nothing.

Rate. One control cycle is one read transaction and one goal write, each an instruction, the
servo's Return Delay Time and a status packet; at 10 bits per byte (8N1)

    T_cycle = k · (10 · B / baud + 2 · t_rd),      rate_hz = 1 / T_cycle

with ``B`` = 65 bytes (P1 Bulk Read) / 63 (P1 READ) / 71 (P2 READ, before any byte stuffing)
and the safety factor ``k`` = 2 by default: it covers the servo's instruction processing
(not in the e-Manual), the host's scheduling and USB-adapter latency (≥ 1 ms per transfer on
full-speed USB even with the FTDI latency timer at 1 ms; raise ``k`` for a slow adapter) and
the occasional stuffed byte. At 1 Mbit/s and zero return delay that is 704 Hz (P2) or 769 Hz
(P1); at the factory 57 142 bit/s it is ≈ 44 Hz (40 Hz with the factory 500 µs return
delay). :meth:`Mx106.open` writes the configured Return
Delay Time so the figure is true.

Safety.
* :meth:`Mx106.command_torque` refuses ``|τ| > torque_limit`` (5.6 N·m, the paper's figure) and
  non-finite values with ``BridgeError('out_of_range')`` before anything is written.
* Protocol 2.0 arms the **bus watchdog** (98, ``bus_watchdog`` seconds, default 0.1 s = 5 units)
  when torque is enabled, so the servo stops by itself if the host goes quiet
  (``device_watchdog`` True). While tripped it refuses goal writes with a data-range error, which
  the driver reports as ``BridgeError('link_lost')``; :meth:`Mx106.enable_torque` clears it.
* Protocol 1.0 has no watchdog and keeps applying its last goal torque for ever, hence
  :meth:`Mx106.failsafe`: a picklable :class:`Mx106Failsafe` that a watchdog in another process
  runs when the loop process dies; it opens its own port and writes Torque Enable = 0.

Error mapping (decisions where the brief and the manual leave it open):
* timeout → ``timeout``; bad checksum/CRC on a reply → ``checksum``; a malformed or unexpected
  reply (wrong length, wrong model) → ``protocol``; transport failure → ``link_lost``.
* Protocol 1.0 error byte: any *device* bit (input voltage, angle limit, overheating, overload)
  → ``hardware_error`` naming every bit set; otherwise the *packet* bits map to ``checksum``
  (the servo saw a corrupt instruction), ``out_of_range`` (range) and ``protocol`` (instruction).
* Protocol 2.0: alert bit → ``hardware_error`` naming the bits of Hardware Error Status(70)
  (input voltage, overheating, motor encoder, electrical shock, overload); error numbers 3 →
  ``checksum``, 4 and 6 → ``out_of_range``, the rest → ``protocol``.
* :meth:`Mx106.disable_torque` ignores status error bits (the write was still executed: an
  overheating servo must still be switched off) and never raises.
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from exocore.bridges.base import ActuatorReading, BridgeError, JointActuator, SerialTransport
from exocore.clock import Clock, MonotonicClock
from exocore.config import check_fields, param
from exocore.validation import ConfigError, check_choice, check_range

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- constants

TAU = 2.0 * math.pi
COUNTS_PER_REV = 4096
POSITION_UNIT = TAU / COUNTS_PER_REV  # [rad/count] 0.088°
P1_SPEED_UNIT = 0.114 * TAU / 60.0  # [rad/s per unit] Present Speed(38), 0.114 rpm
P2_VELOCITY_UNIT = 0.229 * TAU / 60.0  # [rad/s per unit] Present Velocity(128), 0.229 rpm
P1_CURRENT_UNIT = 4.5e-3  # [A/unit] Goal Torque(71) and Current(68)
P2_CURRENT_UNIT = 3.36e-3  # [A/unit] Goal Current(102), Present Current(126)
P1_CURRENT_ZERO = 2048  # Current(68) reads 2048 at zero current
P1_GOAL_TORQUE_MAX = 1023  # magnitude bits 0–9; bit 10 is the direction (1 = CW)
P1_DIRECTION_BIT = 0x400
P2_CURRENT_LIMIT_DEFAULT = 2047  # Current Limit(38) factory value

STALL_TORQUE_12V = 8.4  # [N·m] e-Manual MX-106 stall torque at 12 V
STALL_CURRENT_12V = 5.2  # [A] e-Manual MX-106 stall current at 12 V
TORQUE_CONSTANT = STALL_TORQUE_12V / STALL_CURRENT_12V  # [N·m/A] 1.615 at the output shaft
PAPER_TORQUE_LIMIT = 5.6  # [N·m] paper 000 §3.2: the MX-106T at the ankle

MODEL_NUMBER = {1: 320, 2: 321}  # MX-106 (Protocol 1.0) / MX-106(2.0)
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop
RETURN_DELAY_UNIT = 2e-6  # [s] Return Delay Time units
P2_WATCHDOG_UNIT = 0.02  # [s] Bus Watchdog(98) units
P2_WATCHDOG_TRIPPED = 0xFF  # Bus Watchdog(98) reads −1 after it fired
P2_CURRENT_MODE = 0  # Operating Mode(11): current control

BROADCAST_ID = 0xFE
INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_STATUS = 0x55  # Protocol 2.0 status packets
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_BULK_READ = 0x92

P1_HEADER = b"\xff\xff"
P2_HEADER = b"\xff\xff\xfd\x00"
P1_MIN_PACKET = 6  # FF FF ID LEN INST/ERR CHK
P2_MIN_PACKET = 10  # FF FF FD 00 ID LEN LEN INST CRC CRC (a status packet is ≥ 11)


class P1Table:
    """MX-106T control table, Protocol 1.0 firmware (e-Manual "MX-106T/R")."""

    MODEL_NUMBER = 0  # 2 bytes
    FIRMWARE_VERSION = 2
    ID = 3
    BAUD_RATE = 4
    RETURN_DELAY = 5
    CW_ANGLE_LIMIT = 6  # 2 bytes
    CCW_ANGLE_LIMIT = 8  # 2 bytes
    TEMPERATURE_LIMIT = 11
    MIN_VOLTAGE = 12
    MAX_VOLTAGE = 13
    MAX_TORQUE = 14  # 2 bytes
    STATUS_RETURN_LEVEL = 16
    ALARM_LED = 17
    SHUTDOWN = 18
    TORQUE_ENABLE = 24
    TORQUE_LIMIT = 34  # 2 bytes
    PRESENT_POSITION = 36  # 2 bytes
    PRESENT_SPEED = 38  # 2 bytes
    PRESENT_LOAD = 40  # 2 bytes
    PRESENT_VOLTAGE = 42  # [0.1 V]
    PRESENT_TEMPERATURE = 43  # [°C]
    MOVING = 46
    REALTIME_TICK = 50  # 2 bytes [ms]
    CURRENT = 68  # 2 bytes
    TORQUE_CONTROL_MODE = 70
    GOAL_TORQUE = 71  # 2 bytes
    SIZE = 74
    READ_START = PRESENT_POSITION  # one block 36…69 for every cycle
    READ_LENGTH = CURRENT + 2 - PRESENT_POSITION  # 34 bytes


class P2Table:
    """MX-106 control table, MX(2.0) firmware (e-Manual "MX-106(2.0)")."""

    MODEL_NUMBER = 0  # 2 bytes
    FIRMWARE_VERSION = 6
    ID = 7
    BAUD_RATE = 8
    RETURN_DELAY = 9
    OPERATING_MODE = 11
    PROTOCOL_VERSION = 13
    CURRENT_LIMIT = 38  # 2 bytes
    SHUTDOWN = 63
    TORQUE_ENABLE = 64  # first RAM address; 0–63 is EEPROM (written only with torque off)
    STATUS_RETURN_LEVEL = 68
    HARDWARE_ERROR_STATUS = 70
    BUS_WATCHDOG = 98
    GOAL_PWM = 100  # 2 bytes
    GOAL_CURRENT = 102  # 2 bytes, signed
    GOAL_VELOCITY = 104  # 4 bytes
    GOAL_POSITION = 116  # 4 bytes
    REALTIME_TICK = 120  # 2 bytes
    MOVING = 122
    PRESENT_CURRENT = 126  # 2 bytes, signed
    PRESENT_VELOCITY = 128  # 4 bytes, signed
    PRESENT_POSITION = 132  # 4 bytes, signed
    PRESENT_INPUT_VOLTAGE = 144  # 2 bytes [0.1 V]
    PRESENT_TEMPERATURE = 146  # [°C]
    SIZE = 256  # up to Indirect Data 28 (251); the 578+ indirect block is not used
    READ_START = PRESENT_CURRENT  # one block 126…146 for every cycle
    READ_LENGTH = PRESENT_TEMPERATURE + 1 - PRESENT_CURRENT  # 21 bytes


#: Protocol 1.0 status error byte, bit → name (e-Manual Protocol 1.0, "Error").
P1_ERROR_BITS: dict[int, str] = {
    0x01: "input_voltage", 0x02: "angle_limit", 0x04: "overheating", 0x08: "range",
    0x10: "checksum", 0x20: "overload", 0x40: "instruction",
}
#: The P1 bits that describe the device rather than the packet.
P1_DEVICE_BITS = 0x01 | 0x02 | 0x04 | 0x20
#: Protocol 2.0 error numbers (status error byte, bits 0–6).
P2_ERROR_NUMBERS: dict[int, str] = {
    1: "result_fail", 2: "instruction", 3: "crc", 4: "data_range", 5: "data_length",
    6: "data_limit", 7: "access",
}
P2_ALERT = 0x80
#: MX(2.0) Hardware Error Status(70) / Shutdown(63) bits.
P2_HARDWARE_ERROR_BITS: dict[int, str] = {
    0x01: "input_voltage", 0x04: "overheating", 0x08: "motor_encoder",
    0x10: "electrical_shock", 0x20: "overload",
}


def error_names(bits: int, table: dict[int, str]) -> tuple[str, ...]:
    """Names of the bits set in ``bits`` (unknown bits as ``bit<n>``), lowest bit first."""
    out = []
    for n in range(8):
        b = 1 << n
        if bits & b:
            out.append(table.get(b, f"bit{n}"))
    return tuple(out)


# --------------------------------------------------------------------------- codecs


class PacketError(ValueError):
    """A received frame that is not a valid packet; ``code`` is a BridgeError code."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


def p1_checksum(body: bytes | bytearray) -> int:
    """``~(ID + LEN + INST/ERR + ΣP) & 0xFF`` over ``body`` = the bytes between header and
    checksum."""
    return (~sum(body)) & 0xFF


def p1_packet(servo_id: int, code: int, params: bytes = b"") -> bytes:
    """A Protocol 1.0 packet: ``code`` is the instruction (instruction packet) or the error
    byte (status packet)."""
    if not 0 <= servo_id <= 0xFE:
        raise ValueError(f"servo id {servo_id} outside 0–254")
    if len(params) > 253 - 2:
        raise ValueError("Protocol 1.0 packets carry at most 251 parameter bytes")
    body = bytes((servo_id, len(params) + 2, code)) + bytes(params)
    return P1_HEADER + body + bytes((p1_checksum(body),))


def p1_find(buf: bytes | bytearray) -> tuple[int, int]:
    """``(start, end)`` of the first frame in ``buf``: ``start`` is the header's index (−1 when
    there is none yet) and ``end`` the index one past the frame, which exceeds ``len(buf)``
    while the frame is incomplete."""
    i, n = 0, len(buf)
    while True:
        i = buf.find(P1_HEADER, i)
        if i < 0:
            return -1, -1
        if i + 4 > n:
            return i, i + P1_MIN_PACKET
        if buf[i + 2] == 0xFF:  # FF FF FF …: the header starts one byte later
            i += 1
            continue
        length = buf[i + 3]
        if length < 2:  # no room for INST/ERR + CHK: not a header
            i += 1
            continue
        return i, i + 4 + length


def p1_decode(frame: bytes | bytearray) -> tuple[int, int, bytes]:
    """``(id, instruction-or-error, params)`` of one complete frame; raises
    :class:`PacketError` (``checksum`` or ``protocol``)."""
    if len(frame) < P1_MIN_PACKET or frame[:2] != P1_HEADER:
        raise PacketError("protocol", f"not a Protocol 1.0 packet: {bytes(frame).hex(' ')}")
    if len(frame) != frame[3] + 4:
        raise PacketError("protocol", "Protocol 1.0 length field does not match the frame")
    if p1_checksum(frame[2:-1]) != frame[-1]:
        raise PacketError("checksum", f"bad Protocol 1.0 checksum: {bytes(frame).hex(' ')}")
    return frame[2], frame[4], bytes(frame[5:-1])


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | Sequence[int], crc: int = 0) -> int:
    """Protocol 2.0 CRC-16: polynomial 0x8005, MSB first, no reflection, no final XOR,
    starting from ``crc`` (0 for a packet)."""
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def p2_stuff(data: bytes | bytearray) -> bytes:
    """Byte stuffing of the INST…params field: ``FF FF FD`` → ``FF FF FD FD``."""
    out = bytearray()
    for k, b in enumerate(data):
        out.append(b)
        if b == 0xFD and k >= 2 and data[k - 1] == 0xFF and data[k - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def p2_unstuff(data: bytes | bytearray) -> bytes:
    """Inverse of :func:`p2_stuff`: drop the ``FD`` that follows ``FF FF FD``."""
    out = bytearray()
    for k, b in enumerate(data):
        if (b == 0xFD and k >= 3 and data[k - 1] == 0xFD and data[k - 2] == 0xFF
                and data[k - 3] == 0xFF):
            continue
        out.append(b)
    return bytes(out)


def p2_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A Protocol 2.0 packet (stuffed, with its CRC)."""
    if not 0 <= servo_id <= 0xFE or servo_id == 0xFD:
        raise ValueError(f"servo id {servo_id} outside 0–252 / 254")
    payload = p2_stuff(bytes((instruction,)) + bytes(params))
    length = len(payload) + 2
    if length > 0xFFFF:
        raise ValueError("Protocol 2.0 packet too long")
    head = P2_HEADER + bytes((servo_id, length & 0xFF, length >> 8))
    crc = crc16(head + payload)
    return head + payload + bytes((crc & 0xFF, crc >> 8))


def p2_status_packet(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A Protocol 2.0 status packet: instruction 0x55, then the error byte."""
    return p2_packet(servo_id, INST_STATUS, bytes((error,)) + bytes(params))


def p2_find(buf: bytes | bytearray) -> tuple[int, int]:
    """As :func:`p1_find`, for Protocol 2.0 frames."""
    i, n = 0, len(buf)
    while True:
        i = buf.find(P2_HEADER, i)
        if i < 0:
            return -1, -1
        if i + 7 > n:
            return i, i + P2_MIN_PACKET
        length = buf[i + 5] | (buf[i + 6] << 8)
        if length < 3:
            i += 1
            continue
        return i, i + 7 + length


def p2_decode(frame: bytes | bytearray) -> tuple[int, int, bytes]:
    """``(id, instruction, params)`` of one complete frame, params unstuffed (for a status
    packet the first parameter is the error byte); raises :class:`PacketError`."""
    if len(frame) < P2_MIN_PACKET or frame[:4] != P2_HEADER:
        raise PacketError("protocol", f"not a Protocol 2.0 packet: {bytes(frame).hex(' ')}")
    if len(frame) != (frame[5] | (frame[6] << 8)) + 7:
        raise PacketError("protocol", "Protocol 2.0 length field does not match the frame")
    if crc16(frame[:-2]) != (frame[-2] | (frame[-1] << 8)):
        raise PacketError("checksum", f"bad Protocol 2.0 CRC: {bytes(frame).hex(' ')}")
    payload = p2_unstuff(frame[7:-2])
    return frame[4], payload[0], payload[1:]


def packet(protocol: int, servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet in ``protocol`` (1 or 2)."""
    if protocol == 1:
        return p1_packet(servo_id, instruction, params)
    return p2_packet(servo_id, instruction, params)


def find_frame(protocol: int, buf: bytes | bytearray) -> tuple[int, int]:
    return p1_find(buf) if protocol == 1 else p2_find(buf)


def decode_frame(protocol: int, frame: bytes | bytearray) -> tuple[int, int, bytes]:
    return p1_decode(frame) if protocol == 1 else p2_decode(frame)


def read_params(protocol: int, address: int, length: int) -> bytes:
    """Parameters of a READ instruction."""
    if protocol == 1:
        return bytes((address, length))
    return struct.pack("<HH", address, length)


def write_params(protocol: int, address: int, data: bytes) -> bytes:
    """Parameters of a WRITE instruction."""
    if protocol == 1:
        return bytes((address,)) + data
    return struct.pack("<H", address) + data


def p1_bulk_read_params(entries: Sequence[tuple[int, int, int]]) -> bytes:
    """Protocol 1.0 Bulk Read parameters for ``(id, address, length)`` entries:
    ``00 (LEN ID ADDR)…``."""
    out = bytearray((0x00,))
    for sid, addr, n in entries:
        out += bytes((n, sid, addr))
    return bytes(out)


def status_length(protocol: int, n_params: int) -> int:
    """Bytes of a status packet with ``n_params`` data bytes (before any stuffing)."""
    return P1_MIN_PACKET + n_params if protocol == 1 else P2_MIN_PACKET + 1 + n_params


def instruction_length(protocol: int, n_params: int) -> int:
    """Bytes of an instruction packet with ``n_params`` parameter bytes (unstuffed)."""
    return P1_MIN_PACKET + n_params if protocol == 1 else P2_MIN_PACKET + n_params


# --------------------------------------------------------------------------- link


@dataclass(frozen=True, slots=True)
class Status:
    """A decoded status packet."""

    servo_id: int
    error: int
    params: bytes


class DynamixelLink:
    """Request–reply transactions with one servo (``servo_id``) on a serial bus.

    Every transaction drops stale input, writes the instruction and reads until a status
    packet from ``servo_id`` is complete or ``reply_timeout`` [s] has passed on ``clock``.
    Bytes before a header, other servos' packets and (Protocol 1.0 on an echoing half-duplex
    adapter) the echo of our own instruction are skipped.
    """

    def __init__(self, transport: SerialTransport, clock: Clock, protocol: int, servo_id: int,
                 reply_timeout: float, name: str | None = None) -> None:
        self.transport = transport
        self.clock = clock
        self.protocol = protocol
        self.servo_id = servo_id
        self.reply_timeout = reply_timeout
        self.name = name

    def _error(self, code: str, message: str) -> BridgeError:
        return BridgeError(code, message, joint=self.name)

    # -- raw exchange

    def send(self, data: bytes) -> None:
        try:
            self.transport.reset_input()
            self.transport.write(data)
        except BridgeError:
            raise
        except OSError as exc:
            raise self._error("link_lost", f"serial write failed: {exc}") from exc

    def _drop_input(self) -> None:
        with contextlib.suppress(BridgeError, OSError):  # the error being reported matters more
            self.transport.reset_input()

    def receive(self, sent: bytes) -> Status:
        """The next status packet from our servo; raises ``timeout``, ``checksum``,
        ``protocol`` or ``link_lost``."""
        p = self.protocol
        deadline = self.clock.now() + self.reply_timeout
        min_len = status_length(p, 0)
        buf = bytearray()
        while True:
            start, end = find_frame(p, buf)
            if start < 0:
                # keep a possible partial header (FF / FF FF / FF FF FD) at the end
                keep = len(P1_HEADER if p == 1 else P2_HEADER) - 1
                del buf[: max(0, len(buf) - keep)]
                need = min_len - len(buf)
            elif start > 0:
                del buf[:start]
                continue
            elif end <= len(buf):
                frame = bytes(buf[:end])
                del buf[:end]
                status = self._accept(frame, sent)
                if status is not None:
                    return status
                continue
            else:
                need = end - len(buf)
            remaining = deadline - self.clock.now()
            if remaining <= 0.0:
                self._drop_input()
                got = f" ({len(buf)} bytes of a partial packet)" if buf else ""
                raise self._error(
                    "timeout", f"no status packet from id {self.servo_id} within "
                    f"{self.reply_timeout * 1e3:.1f} ms{got}")
            try:
                chunk = self.transport.read(max(1, need), remaining)
            except BridgeError:
                raise
            except OSError as exc:
                raise self._error("link_lost", f"serial read failed: {exc}") from exc
            buf += chunk

    def _accept(self, frame: bytes, sent: bytes) -> Status | None:
        if frame == sent:  # our own instruction echoed by the half-duplex adapter
            return None
        try:
            sid, code, params = decode_frame(self.protocol, frame)
        except PacketError as exc:
            self._drop_input()
            raise self._error(exc.code, str(exc)) from exc
        if sid != self.servo_id:
            return None  # another servo's packet (or an instruction to it)
        if self.protocol == 1:
            return Status(sid, code, params)
        if code != INST_STATUS:
            return None  # an instruction packet, not a reply
        if not params:
            raise self._error("protocol", "Protocol 2.0 status packet without error byte")
        return Status(sid, params[0], params[1:])

    def transact(self, instruction: int, params: bytes = b"", *, servo_id: int | None = None,
                 check: bool = True) -> Status:
        data = packet(self.protocol, self.servo_id if servo_id is None else servo_id,
                      instruction, params)
        self.send(data)
        status = self.receive(data)
        if check:
            self.check(status)
        return status

    # -- status errors

    def check(self, status: Status) -> None:
        """Raise the BridgeError a status packet's error byte stands for."""
        e = status.error
        if e == 0:
            return
        if self.protocol == 1:
            names = error_names(e, P1_ERROR_BITS)
            text = ", ".join(names)
            if e & P1_DEVICE_BITS:
                raise self._error("hardware_error", f"servo reports {text}")
            if e & 0x10:
                raise self._error("checksum", f"servo reports {text} (our packet was corrupted)")
            if e & 0x08:
                raise self._error("out_of_range", f"servo reports {text}")
            raise self._error("protocol", f"servo reports {text}")
        number = e & 0x7F
        if e & P2_ALERT:
            raise self._error("hardware_error", f"servo alert: {self._hardware_errors()}")
        name = P2_ERROR_NUMBERS.get(number, f"error {number}")
        if number == 3:
            raise self._error("checksum", "servo reports crc error (our packet was corrupted)")
        if number in (4, 6):
            raise self._error("out_of_range", f"servo reports {name}")
        raise self._error("protocol", f"servo reports {name}")

    def _hardware_errors(self) -> str:
        """Names of the Hardware Error Status(70) bits (Protocol 2.0), best effort."""
        try:
            st = self.transact(INST_READ, read_params(2, P2Table.HARDWARE_ERROR_STATUS, 1),
                               check=False)
        except BridgeError as exc:
            return f"hardware error status unreadable ({exc})"
        if len(st.params) != 1:
            return "hardware error status unreadable"
        names = error_names(st.params[0], P2_HARDWARE_ERROR_BITS)
        return ", ".join(names) if names else "hardware error status 0"

    # -- instructions

    def ping(self) -> tuple[int, int]:
        """``(model number, firmware version)``."""
        if self.protocol == 2:
            st = self.transact(INST_PING)
            if len(st.params) != 3:
                raise self._error("protocol", f"ping reply with {len(st.params)} params")
            return st.params[0] | (st.params[1] << 8), st.params[2]
        self.transact(INST_PING)  # Protocol 1.0 ping returns no data: read it
        data = self.read(P1Table.MODEL_NUMBER, 3)
        return data[0] | (data[1] << 8), data[2]

    def read(self, address: int, length: int, *, check: bool = True) -> bytes:
        st = self.transact(INST_READ, read_params(self.protocol, address, length), check=check)
        return self._data(st, length)

    def bulk_read(self, address: int, length: int, *, check: bool = True) -> bytes:
        """Protocol 1.0 Bulk Read of one block from our servo."""
        params = p1_bulk_read_params([(self.servo_id, address, length)])
        st = self.transact(INST_BULK_READ, params, servo_id=BROADCAST_ID, check=check)
        return self._data(st, length)

    def _data(self, st: Status, length: int) -> bytes:
        if len(st.params) != length:
            if st.error:  # an error reply carries no data; report the error
                self.check(st)
            raise self._error("protocol",
                              f"asked for {length} bytes, status packet has {len(st.params)}")
        return st.params

    def write(self, address: int, data: bytes, *, check: bool = True) -> None:
        st = self.transact(INST_WRITE, write_params(self.protocol, address, data), check=check)
        if check and st.params:
            raise self._error("protocol", "write acknowledged with data")


# --------------------------------------------------------------------------- driver

_P1_BAUDS = (*(2_000_000 / (n + 1) for n in range(250)), 2_250_000, 2_500_000, 3_000_000)
_P2_BAUDS = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)
_BAUD_TOLERANCE = 0.03  # the e-Manual's baud table accepts up to 3 % error


def cycle_bytes(protocol: int, p1_read: str = "bulk") -> int:
    """Bytes on the bus per control cycle: the read transaction + the goal write."""
    if protocol == 1:
        n_read = P1Table.READ_LENGTH
        read_inst = instruction_length(1, 4 if p1_read == "bulk" else 2)
        write = instruction_length(1, 1 + 2) + status_length(1, 0)
    else:
        n_read = P2Table.READ_LENGTH
        read_inst = instruction_length(2, 4)
        write = instruction_length(2, 2 + 2) + status_length(2, 0)
    return read_inst + status_length(protocol, n_read) + write


@dataclass(frozen=True, slots=True)
class Mx106Config:
    """One MX-106T joint.

    ``zero_offset`` is the raw angle [rad, 0…2π] the encoder reads at model zero, from an
    earlier :meth:`Mx106.home` (``Mx106.zero_offset``); None means the joint must be homed.
    ``port`` is only used by the failsafe, which opens its own port in another process.
    """

    # The ranges here are the outer bounds; the checks below narrow them by protocol.
    name: str = param("ankle", doc="joint name")
    port: str = param("/dev/ttyUSB0", doc="serial port (the failsafe opens its own)")
    baud: int = param(1_000_000, 7_800, 4_500_000, "bit/s", "bus baud rate")
    servo_id: int = param(1, 0, 253, "", "servo ID (protocol 2: at most 252)")
    protocol: int = param(2, 1, 2, "", "1 = MX-106T firmware 1.0, 2 = MX(2.0) firmware")
    sign: int = param(1, -1, 1, "", "model = sign · raw (1 or -1)")
    zero_offset: float | None = param(None, -TAU, TAU, "rad", "raw angle at model zero; "
                                                           "null: the joint must be homed")
    reply_timeout: float = param(0.02, 1e-3, 1.0, "s", "instruction written → status packet "
                                                       "complete")
    return_delay: float = param(0.0, 0.0, 254 * RETURN_DELAY_UNIT, "s",
                                "Return Delay Time written at open (factory: 500 µs)")
    bus_watchdog: float = param(0.1, 0.0, 127 * P2_WATCHDOG_UNIT, "s",
                                "Protocol 2.0 Bus Watchdog(98); 0 = off")
    torque_limit: float = param(PAPER_TORQUE_LIMIT, 0.0, STALL_TORQUE_12V, "N·m",
                                "commands beyond are refused")
    torque_constant: float = param(TORQUE_CONSTANT, 0.5, 3.0, "N·m/A",
                                   "joint torque per motor current")
    safety_factor: float = param(2.0, 1.0, 10.0, "", "on the byte-time of one cycle, for "
                                                    "rate_hz")
    p1_read: Literal["bulk", "read"] = param(
        "bulk", doc="Protocol 1.0 read instruction: bulk (0x92) or read (0x02)")

    def __post_init__(self) -> None:
        check_fields(self)
        if not self.name:
            raise ConfigError("name", "name must not be empty")
        if self.protocol not in (1, 2):
            raise ConfigError("protocol", f"protocol = {self.protocol!r} is not one of 1, 2")
        check_range("servo_id", self.servo_id, 0, 253 if self.protocol == 1 else 252)
        if self.sign not in (1, -1):
            raise ConfigError("sign", f"sign = {self.sign!r} is not one of 1, -1")
        check_range("baud", self.baud, 7_800, 4_500_000, "bit/s")
        table = _P1_BAUDS if self.protocol == 1 else _P2_BAUDS
        if min(abs(self.baud - b) / b for b in table) > _BAUD_TOLERANCE:
            raise ConfigError(
                "baud", f"baud = {self.baud} bit/s is not an MX-106 Protocol "
                f"{self.protocol}.0 baud rate" + (
                    " (2 000 000/(n+1), 2.25M, 2.5M, 3M)" if self.protocol == 1
                    else f" ({', '.join(str(b) for b in _P2_BAUDS)})"))
        if self.zero_offset is not None:
            check_range("zero_offset", self.zero_offset, -TAU, TAU, "rad")
        check_range("return_delay", self.return_delay, 0.0, 254 * RETURN_DELAY_UNIT, "s")
        if self.bus_watchdog != 0.0:
            check_range("bus_watchdog", self.bus_watchdog, P2_WATCHDOG_UNIT,
                        127 * P2_WATCHDOG_UNIT, "s")
        check_range("torque_constant", self.torque_constant, 0.5, 3.0, "N·m/A")
        max_units = P1_GOAL_TORQUE_MAX if self.protocol == 1 else P2_CURRENT_LIMIT_DEFAULT
        unit = P1_CURRENT_UNIT if self.protocol == 1 else P2_CURRENT_UNIT
        ceiling = min(STALL_TORQUE_12V, max_units * unit * self.torque_constant)
        check_range("torque_limit", self.torque_limit, 0.0, ceiling, "N·m")
        check_range("safety_factor", self.safety_factor, 1.0, 10.0)
        check_choice("p1_read", self.p1_read, ("bulk", "read"))
        n = P1Table.READ_LENGTH if self.protocol == 1 else P2Table.READ_LENGTH
        longest = (BITS_PER_BYTE * status_length(self.protocol, n) / self.baud
                   + self.return_delay)
        check_range("reply_timeout", self.reply_timeout, max(1e-3, 1.5 * longest), 1.0, "s")

    @property
    def return_delay_units(self) -> int:
        return round(self.return_delay / RETURN_DELAY_UNIT)

    @property
    def bus_watchdog_units(self) -> int:
        return round(self.bus_watchdog / P2_WATCHDOG_UNIT)

    @property
    def rate_hz(self) -> float:
        """[Hz] ``1 / (k · (10·B/baud + 2·t_rd))`` (module docstring)."""
        t = (BITS_PER_BYTE * cycle_bytes(self.protocol, self.p1_read) / self.baud
             + 2.0 * self.return_delay_units * RETURN_DELAY_UNIT)
        return 1.0 / (self.safety_factor * t)


@dataclass(frozen=True, slots=True)
class RawState:
    """One read of the servo in its own coordinates (CCW positive)."""

    counts: int  # encoder counts (P1: 0…4095; P2: signed multi-turn)
    velocity: float  # [rad/s]
    current: float  # [A]
    voltage: float  # [V]
    temperature: float  # [°C]

    @property
    def angle(self) -> float:
        return self.counts * POSITION_UNIT  # [rad]


def _wrap(angle: float) -> float:
    """Onto [−π, π)."""
    return (angle + math.pi) % TAU - math.pi


def decode_p1_block(data: bytes) -> RawState:
    """The 34-byte block 36…69 of the Protocol 1.0 table."""
    def u16(addr: int) -> int:
        k = addr - P1Table.READ_START
        return data[k] | (data[k + 1] << 8)

    speed = u16(P1Table.PRESENT_SPEED)
    mag = speed & 0x3FF
    return RawState(
        counts=u16(P1Table.PRESENT_POSITION) & 0xFFF,
        velocity=(-mag if speed & P1_DIRECTION_BIT else mag) * P1_SPEED_UNIT,
        current=(u16(P1Table.CURRENT) - P1_CURRENT_ZERO) * P1_CURRENT_UNIT,
        voltage=0.1 * data[P1Table.PRESENT_VOLTAGE - P1Table.READ_START],
        temperature=float(data[P1Table.PRESENT_TEMPERATURE - P1Table.READ_START]),
    )


def decode_p2_block(data: bytes) -> RawState:
    """The 21-byte block 126…146 of the Protocol 2.0 table."""
    current, velocity, position, voltage = struct.unpack_from("<hiiH", _p2_fields(data))
    return RawState(
        counts=position,
        velocity=velocity * P2_VELOCITY_UNIT,
        current=current * P2_CURRENT_UNIT,
        voltage=0.1 * voltage,
        temperature=float(data[P2Table.PRESENT_TEMPERATURE - P2Table.READ_START]),
    )


def _p2_fields(data: bytes) -> bytes:
    s = P2Table.READ_START
    return (data[P2Table.PRESENT_CURRENT - s:P2Table.PRESENT_POSITION + 4 - s]
            + data[P2Table.PRESENT_INPUT_VOLTAGE - s:P2Table.PRESENT_INPUT_VOLTAGE + 2 - s])


class Mx106(JointActuator):
    """A torque-controlled MX-106T joint (see the module docstring for the maths and units)."""

    def __init__(self, transport: SerialTransport, clock: Clock, config: Mx106Config) -> None:
        self.config = config
        self.name = config.name
        self._link = DynamixelLink(transport, clock, config.protocol, config.servo_id,
                                   config.reply_timeout, name=config.name)
        self._zero = config.zero_offset
        self._open = False
        self._closed = False
        self._max_goal_units = (P1_GOAL_TORQUE_MAX if config.protocol == 1
                                else P2_CURRENT_LIMIT_DEFAULT)
        self.model_number: int | None = None
        self.firmware_version: int | None = None

    # -- capabilities

    @property
    def rate_hz(self) -> float:
        return self.config.rate_hz

    @property
    def torque_limit(self) -> float:
        return self.config.torque_limit

    @property
    def sensors(self) -> tuple[str, ...]:
        return ("position", "velocity", "torque", "temperature")

    @property
    def needs_homing(self) -> bool:
        return True

    @property
    def device_watchdog(self) -> bool:
        return self.config.protocol == 2 and self.config.bus_watchdog > 0.0

    def is_homed(self) -> bool:
        return self._zero is not None

    @property
    def zero_offset(self) -> float | None:
        """[rad] raw angle at model zero (store it in the configuration to skip homing)."""
        return self._zero

    @property
    def is_open(self) -> bool:
        return self._open

    # -- lifecycle

    def open(self) -> None:
        """Ping, check the model, switch torque off and set current (torque) control."""
        if self._open:
            return
        if self._closed:
            raise BridgeError("not_open", "actuator was closed; make a new one", self.name)
        cfg, link = self.config, self._link
        model, firmware = link.ping()
        if model != MODEL_NUMBER[cfg.protocol]:
            raise BridgeError(
                "protocol", f"id {cfg.servo_id} is model {model}, expected "
                f"{MODEL_NUMBER[cfg.protocol]} (MX-106, Protocol {cfg.protocol}.0)", self.name)
        self.model_number, self.firmware_version = model, firmware
        t = P1Table if cfg.protocol == 1 else P2Table
        self._ensure_status_return_level(t.STATUS_RETURN_LEVEL)
        link.write(t.TORQUE_ENABLE, b"\x00")  # off before anything else (and before EEPROM)
        if link.read(t.RETURN_DELAY, 1)[0] != cfg.return_delay_units:
            link.write(t.RETURN_DELAY, bytes((cfg.return_delay_units,)))  # EEPROM: only if new
        if cfg.protocol == 1:
            link.write(P1Table.GOAL_TORQUE, b"\x00\x00")
            link.write(P1Table.TORQUE_CONTROL_MODE, b"\x01")
        else:
            if link.read(P2Table.OPERATING_MODE, 1)[0] != P2_CURRENT_MODE:
                link.write(P2Table.OPERATING_MODE, bytes((P2_CURRENT_MODE,)))
            limit = struct.unpack("<H", link.read(P2Table.CURRENT_LIMIT, 2))[0]
            self._max_goal_units = limit
            if limit * P2_CURRENT_UNIT * cfg.torque_constant < cfg.torque_limit:
                log.warning("%s: Current Limit(38) = %d allows %.2f N·m < torque limit %.2f N·m;"
                            " larger commands will be refused", self.name, limit,
                            limit * P2_CURRENT_UNIT * cfg.torque_constant, cfg.torque_limit)
            link.write(P2Table.BUS_WATCHDOG, b"\x00")  # clears a previous watchdog error
            link.write(P2Table.GOAL_CURRENT, b"\x00\x00")
        self._open = True
        log.info("%s: MX-106 id %d (model %d, firmware %d), Protocol %d.0, %d bit/s, %.0f Hz",
                 self.name, cfg.servo_id, model, firmware, cfg.protocol, cfg.baud, self.rate_hz)

    def _ensure_status_return_level(self, address: int) -> None:
        """Every instruction must be answered (level 2), or writes would look like timeouts.
        The write that changes the level may or may not be answered itself (the e-Manual does
        not say which level applies to it), so its reply is awaited but not required."""
        level = self._link.read(address, 1)[0]
        if level == 2:
            return
        log.warning("%s: status return level %d; setting 2", self.name, level)
        try:
            self._link.write(address, b"\x02", check=False)
        except BridgeError as exc:
            if exc.code != "timeout":
                raise
        if self._link.read(address, 1)[0] != 2:
            raise BridgeError("protocol", "cannot set status return level 2", self.name)

    def close(self) -> None:
        """Torque off, close the transport. Idempotent; never raises."""
        if self._closed:
            return
        self.disable_torque()
        self._closed = True
        self._open = False
        try:
            self._link.transport.close()
        except Exception as exc:  # closing must not fail the shutdown path
            log.warning("%s: closing the transport failed: %s", self.name, exc)

    def _require_open(self) -> None:
        if not self._open:
            raise BridgeError("not_open", "actuator is not open", self.name)

    # -- torque

    def enable_torque(self) -> None:
        """Goal 0, torque on; Protocol 2.0 then (re)arms the bus watchdog."""
        self._require_open()
        cfg, link = self.config, self._link
        if cfg.protocol == 1:
            link.write(P1Table.GOAL_TORQUE, b"\x00\x00")
            link.write(P1Table.TORQUE_ENABLE, b"\x01")
            return
        link.write(P2Table.BUS_WATCHDOG, b"\x00")  # clears a tripped watchdog
        link.write(P2Table.GOAL_CURRENT, b"\x00\x00")
        link.write(P2Table.TORQUE_ENABLE, b"\x01")
        if cfg.bus_watchdog_units > 0:
            link.write(P2Table.BUS_WATCHDOG, bytes((cfg.bus_watchdog_units,)))

    def disable_torque(self) -> None:
        """Torque Enable = 0 (two tries), then goal 0. Never raises; status error bits are
        ignored because the servo executes the write regardless."""
        if self._closed:
            return
        t = P1Table if self.config.protocol == 1 else P2Table
        goal = P1Table.GOAL_TORQUE if self.config.protocol == 1 else P2Table.GOAL_CURRENT
        for attempt in (1, 2):
            try:
                self._link.write(t.TORQUE_ENABLE, b"\x00", check=False)
                break
            except Exception as exc:  # must not raise: log and retry once
                log.warning("%s: torque off failed (try %d): %s", self.name, attempt, exc)
        try:
            self._link.write(goal, b"\x00\x00", check=False)
        except Exception as exc:
            log.debug("%s: goal reset after torque off failed: %s", self.name, exc)

    def command_torque(self, tau: float) -> None:
        """[N·m] at the joint → goal current ``i = s·τ / K_t``."""
        self._require_open()
        cfg = self.config
        if not math.isfinite(tau) or abs(tau) > cfg.torque_limit:
            raise BridgeError("out_of_range", f"torque {tau!r} N·m beyond the "
                              f"±{cfg.torque_limit:g} N·m limit", self.name)
        current = cfg.sign * tau / cfg.torque_constant  # [A], raw (CCW) sense
        if cfg.protocol == 1:
            units = round(abs(current) / P1_CURRENT_UNIT)
            value = units | (P1_DIRECTION_BIT if current < 0.0 and units else 0)
            self._check_units(units, tau)
            self._link.write(P1Table.GOAL_TORQUE, struct.pack("<H", value))
            return
        units = round(current / P2_CURRENT_UNIT)
        self._check_units(abs(units), tau)
        try:
            self._link.write(P2Table.GOAL_CURRENT, struct.pack("<h", units))
        except BridgeError as exc:
            if exc.code == "out_of_range" and self._watchdog_tripped():
                raise BridgeError("link_lost", "bus watchdog expired: the servo stopped itself "
                                  "(host too slow or link interrupted)", self.name) from exc
            raise

    def _check_units(self, units: int, tau: float) -> None:
        if units > self._max_goal_units:
            raise BridgeError("out_of_range", f"torque {tau:g} N·m needs {units} current units,"
                              f" the servo accepts {self._max_goal_units}", self.name)

    def _watchdog_tripped(self) -> bool:
        try:
            return self._link.read(P2Table.BUS_WATCHDOG, 1, check=False)[0] == P2_WATCHDOG_TRIPPED
        except BridgeError:
            return False

    # -- sensing

    def read_raw(self) -> RawState:
        """One read in servo coordinates (no homing needed)."""
        self._require_open()
        cfg, link = self.config, self._link
        if cfg.protocol == 1:
            get = link.bulk_read if cfg.p1_read == "bulk" else link.read
            return decode_p1_block(get(P1Table.READ_START, P1Table.READ_LENGTH))
        return decode_p2_block(link.read(P2Table.READ_START, P2Table.READ_LENGTH))

    def read(self) -> ActuatorReading:
        if self._zero is None:
            self._require_open()
            raise BridgeError("not_homed", "home the joint first (Mx106.home)", self.name)
        raw = self.read_raw()
        return self._to_model(raw, self._zero)

    def _to_model(self, raw: RawState, zero: float) -> ActuatorReading:
        s = self.config.sign
        return ActuatorReading(
            position=s * _wrap(raw.angle - zero),
            velocity=s * raw.velocity,
            torque=s * self.config.torque_constant * raw.current,
            temperature=raw.temperature,
        )

    def home(self, offset: float = 0.0) -> None:
        """The joint is now at the known model angle ``offset`` [rad]: set the zero so that
        ``q = offset`` here, i.e. ``θ₀ = θ_raw − s·offset`` (wrapped onto [0, 2π))."""
        check_range("offset", offset, -math.pi, math.pi, "rad")
        raw = self.read_raw()
        self._zero = (raw.angle - self.config.sign * offset) % TAU
        log.info("%s: homed, raw %.4f rad is %.4f rad (zero offset %.4f rad)", self.name,
                 raw.angle, offset, self._zero)

    def failsafe(self) -> Callable[[], None]:
        c = self.config
        return Mx106Failsafe(port=c.port, baud=c.baud, servo_id=c.servo_id,
                             protocol=c.protocol, reply_timeout=c.reply_timeout)


@dataclass(frozen=True, slots=True)
class Mx106Failsafe:
    """Torque off from another process: open ``port`` afresh, write Torque Enable = 0 (up to
    ``attempts`` times until acknowledged), then goal 0. Never raises, so a combined failsafe
    still reaches the other joints. Picklable (plain fields only)."""

    port: str
    baud: int
    servo_id: int
    protocol: int
    reply_timeout: float = 0.02  # [s]
    attempts: int = 10

    def __call__(self) -> None:
        # imported here: the failsafe runs in a fresh process that has only unpickled this
        from exocore.bridges.serial_port import PySerialTransport

        t = P1Table if self.protocol == 1 else P2Table
        goal = P1Table.GOAL_TORQUE if self.protocol == 1 else P2Table.GOAL_CURRENT
        clock = MonotonicClock()
        for attempt in range(1, self.attempts + 1):
            # A fresh connection each try, input flushed first: the dead loop may have left
            # half a packet or a stale reply on the bus.
            try:
                transport = PySerialTransport(self.port, self.baud)
            except BridgeError as exc:
                log.error("failsafe: cannot open %s: %s", self.port, exc)
                clock.sleep(0.01)
                continue
            link = DynamixelLink(transport, clock, self.protocol, self.servo_id,
                                 self.reply_timeout, name=f"failsafe id {self.servo_id}")
            try:
                transport.reset_input()
                link.write(t.TORQUE_ENABLE, b"\x00", check=False)
                log.warning("failsafe: torque off on %s id %d", self.port, self.servo_id)
                try:
                    link.write(goal, b"\x00\x00", check=False)
                except BridgeError as exc:
                    log.debug("failsafe: goal reset failed: %s", exc)
                return
            except BridgeError as exc:
                log.error("failsafe: torque off try %d failed: %s", attempt, exc)
                clock.sleep(0.01)
            finally:
                transport.close()


def mx106_on_port(config: Mx106Config, clock: Clock) -> Mx106:
    """An :class:`Mx106` on a real serial port (``config.port`` at ``config.baud``)."""
    from exocore.bridges.serial_port import PySerialTransport

    return Mx106(PySerialTransport(config.port, config.baud), clock, config)
