"""CUI AMT203(-V) 12-bit absolute encoder on SPI: the knee link angle of paper 000.

Paper 000 (§2, actuators): "An absolute encoder model AMT203-V of the company CUI INC … with a
resolution of 12 bits and an SPI interface was used to measure the angular position of the
link"; paper 001 puts AMT20-series encoders on the hip and knee links. This module is the host
side of that SPI link.

What is real here, and what is not
----------------------------------
* **Real (implemented from the datasheet, tested against** :mod:`exocore.emulators.amt203` **)**:
  the byte protocol of the AMT20 series (CUI AMT203 datasheet, "SPI Commands" and "Encoder
  Protocol Considerations"; the ``set_zero_point`` text quoted from the AMT20 datasheet):

  - every transfer is **one byte**, with chip select released between bytes (CUI's AMT20 sample
    code: "the AMT20 requires the release of the CS line after each byte"), and a gap of at
    least **20 µs** between bytes (datasheet: "It is recommended that the host leave a 20 us gap
    between reads"); the gap is timed on the :class:`~exocore.clock.Clock` handed in;
  - ``nop_a5`` (0x00): "the encoder responds with 0xA5 if there is nothing else to send";
  - ``rd_pos`` (0x10): send 0x10 (the reply is the idle character), then send NOPs: each reply
    is 0xA5 while the encoder is busy, until it echoes 0x10; the next two NOPs clock out the
    MSB (its low 4 bits are position bits 11–8) and the LSB: ``counts = (MSB & 0x0F)·256 + LSB``;
  - ``set_zero_point`` (0x70): send 0x70, send NOPs until the reply is 0x80 ("the zero set was
    successful and the new position offset is stored in EEPROM"); then "the encoder must be
    power cycled. If the encoder is not power cycled, the position values will not be calculated
    off the latest zero position." The driver cannot power-cycle the encoder itself: it sets
    :attr:`Amt203.needs_power_cycle` and :meth:`Amt203.confirm_power_cycle` checks, after the
    operator (or a switched supply) has cycled it, that the pose now reads ≈ 0 counts.

* **Needs hardware (untested here)**: :class:`SpidevTransport`, the Linux ``spidev`` link. It
  is a thin wrapper written from the ``spidev`` API; nothing in this repository has run it
  against a real encoder. SPI mode 0 at 500 kHz follows CUI's AMT20 sample code (one TI forum
  poster reads the timing diagram as CPHA = 1; mode is a parameter). The real unit's number of
  busy polls, the per-transfer overhead of the host and the EEPROM write time of a zero set are
  not in the datasheet text we found: :class:`Amt203Config` takes them as parameters with
  documented guesses, to be measured on the target.

Angles
------
The encoder reports ``c ∈ {0 … 4095}`` (one turn of the link, 2π/4096 rad ≈ 0.088° a count).
The model angle (see :mod:`exocore.models.device`) is

    q = wrap( sign · 2π·c/4096 + offset )        [rad]

where ``wrap`` maps into the window ``[wrap_center − π, wrap_center + π)``: the single-turn
count wraps 4095 → 0, and the window puts the wrap where the joint never goes (a knee's ROM is
well under a turn). Decision: the wrap is done here, not left to the controller, because a
jump of 2π between two reads would look like an enormous velocity to any observer.

Plausibility (each optional, off by default because a still joint legitimately reads the same
count forever): a second ``rd_pos`` per read that must agree within ``agree_counts``; a bound
on the count change between reads (``max_rate``); and a frozen-position detector (``frozen_reads``
identical reads in a row → ``hardware_error``), for callers that know the joint should be moving.

Errors are :class:`~exocore.bridges.base.BridgeError`: ``timeout`` (no echo within
``max_polls`` NOPs or ``timeout`` seconds on the clock; an encoder that is unpowered or
unplugged leaves MISO at 0x00/0xFF, which is treated as "not answering yet", hence also a
timeout), ``protocol`` (a reply that is neither 0xA5, the echo nor a bus-idle level; an MSB
with its high nibble set; implausible or disagreeing reads), ``link_lost`` (the transport
raised), ``not_homed`` (a zero set not yet made effective by a power cycle), ``not_open``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from exocore.bridges.base import BridgeError, SpiTransport
from exocore.clock import Clock
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

T = TypeVar("T")

# --- the AMT20-series SPI command set and replies (datasheet "SPI Commands") ---
NOP_A5 = 0x00  # no operation; encoder answers 0xA5 when it has nothing to send
RD_POS = 0x10  # read position; echoed when the position follows
SET_ZERO_POINT = 0x70  # store the current position as zero in EEPROM
IDLE = 0xA5  # "wait sequence" / idle character
ZERO_DONE = 0x80  # reply that ends a successful set_zero_point
BUS_IDLE = (0x00, 0xFF)  # MISO pulled low / high: nobody is driving the line

COUNTS_PER_REV = 4096  # 12 bit
RAD_PER_COUNT = 2.0 * math.pi / COUNTS_PER_REV  # [rad]
MIN_BYTE_GAP = 20e-6  # [s] datasheet's recommended gap between bytes
BITS_PER_TRANSFER = 8


def wrap_angle(q: float, center: float = 0.0) -> float:
    """``q`` [rad] mapped into ``[center − π, center + π)``."""
    return (q - center + math.pi) % (2.0 * math.pi) - math.pi + center


def count_delta(a: int, b: int) -> int:
    """Shortest signed count difference a − b on the 4096-count circle, in [−2048, 2047]."""
    return (a - b + COUNTS_PER_REV // 2) % COUNTS_PER_REV - COUNTS_PER_REV // 2


def _check_int(field: str, value: int, lo: int, hi: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ConfigError(field, f"{field} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(field, f"{field} = {value} is outside the allowed range {lo} to {hi}")


def _check_bool(field: str, value: bool) -> None:
    if not isinstance(value, bool):
        raise ConfigError(field, f"{field} must be True or False, got {value!r}")


@dataclass(frozen=True, slots=True)
class Amt203Config:
    """How one AMT203 is mounted and talked to. Defaults follow the datasheet / CUI sample code
    where they exist; the others are marked *assumption* and should be measured on the target."""

    sign: float = 1.0  # q = sign·2π·c/4096 + offset: +1 or −1 (encoder mounted reversed)
    offset: float = 0.0  # [rad] model angle at count 0 (homing changes it at run time)
    wrap_center: float = 0.0  # [rad] centre of the 2π window q is wrapped into
    spi_hz: float = 500e3  # [Hz] SCK; CUI's AMT20 sample code uses 500 kHz, SPI mode 0
    byte_gap: float = MIN_BYTE_GAP  # [s] idle time between bytes, ≥ 20 µs (datasheet)
    transfer_overhead: float = 30e-6  # [s] host cost per 1-byte transfer (assumption: ioctl+CS)
    expected_busy_polls: int = 1  # 0xA5 replies before the echo, for the rate (assumption)
    max_polls: int = 100  # NOPs after rd_pos before giving up (CUI sample's timeout limit)
    timeout: float = 2e-3  # [s] on the clock, for one rd_pos
    zero_max_polls: int = 2000  # NOPs after set_zero_point (EEPROM write time unknown)
    zero_timeout: float = 0.1  # [s] on the clock, for one set_zero_point (assumption)
    check_msb: bool = True  # refuse an MSB whose high nibble is set (not a 12-bit value)
    double_read: bool = False  # two rd_pos per read, which must agree
    agree_counts: int = 2  # [counts] allowed difference between the two reads
    max_rate: float = 0.0  # [rad/s] bound on |Δq|/Δt between reads; 0 disables the check
    jump_slack_counts: int = 2  # [counts] added to the max_rate bound (quantisation, jitter)
    frozen_reads: int = 0  # identical reads in a row that count as frozen; 0 disables
    zero_tolerance_counts: int = 4  # [counts] |c| allowed at the zero pose after power cycle

    def __post_init__(self) -> None:
        if self.sign not in (1.0, -1.0):
            raise ConfigError("sign", f"sign must be +1 or -1, got {self.sign!r}")
        check_range("offset", self.offset, -4.0 * math.pi, 4.0 * math.pi, "rad")
        check_range("wrap_center", self.wrap_center, -2.0 * math.pi, 2.0 * math.pi, "rad")
        # 2 MHz is the fastest clock we have seen used with an AMT203 (an mbed driver).
        check_range("spi_hz", self.spi_hz, 1e3, 2e6, "Hz")
        check_range("byte_gap", self.byte_gap, MIN_BYTE_GAP, 1e-3, "s")
        check_range("transfer_overhead", self.transfer_overhead, 0.0, 1e-3, "s")
        _check_int("expected_busy_polls", self.expected_busy_polls, 0, 100)
        _check_int("max_polls", self.max_polls, 1, 10000)
        check_range("timeout", self.timeout, 1e-4, 1.0, "s")
        _check_int("zero_max_polls", self.zero_max_polls, 1, 100000)
        check_range("zero_timeout", self.zero_timeout, 1e-3, 10.0, "s")
        _check_bool("check_msb", self.check_msb)
        _check_bool("double_read", self.double_read)
        _check_int("agree_counts", self.agree_counts, 0, 64)
        check_range("max_rate", self.max_rate, 0.0, 1000.0, "rad/s")
        _check_int("jump_slack_counts", self.jump_slack_counts, 0, 256)
        _check_int("frozen_reads", self.frozen_reads, 0, 1_000_000)
        _check_int("zero_tolerance_counts", self.zero_tolerance_counts, 0, 256)

    @property
    def byte_time(self) -> float:
        return BITS_PER_TRANSFER / self.spi_hz  # [s] one byte on the wire

    def transaction_time(self, busy_polls: int | None = None) -> float:
        """[s] one read: (command + busy polls + echo + MSB + LSB) transfers, each costing
        byte time + gap + host overhead; doubled with ``double_read``."""
        b = self.expected_busy_polls if busy_polls is None else busy_polls
        per_byte = self.byte_time + self.byte_gap + self.transfer_overhead
        return (4 + b) * per_byte * (2 if self.double_read else 1)


class Amt203:
    """Host driver for one AMT203 on its own :class:`SpiTransport` (chip select per transfer),
    timing its byte gaps and timeouts on ``clock``."""

    def __init__(self, spi: SpiTransport, clock: Clock,
                 config: Amt203Config | None = None) -> None:
        self._spi = spi
        self._clock = clock
        self._cfg = config if config is not None else Amt203Config()
        self._offset = self._cfg.offset  # [rad]
        self._last_end: float | None = None  # [s] clock time the previous byte ended
        self._dirty = False  # a transaction was cut short: resynchronise before the next
        self._closed = False
        self._needs_power_cycle = False
        self._last_counts: int | None = None
        self._last_time = 0.0  # [s]
        self._unchanged = 0
        self.last_busy_polls = 0  # 0xA5 replies seen in the last rd_pos (for diagnostics)

    # --- configuration and conversions ---

    @property
    def config(self) -> Amt203Config:
        return self._cfg

    @property
    def offset(self) -> float:
        """[rad] model angle at count 0 (the configured offset, or the homing result)."""
        return self._offset

    def set_offset(self, offset: float) -> None:
        check_range("offset", offset, -4.0 * math.pi, 4.0 * math.pi, "rad")
        self._offset = float(offset)

    def set_software_zero(self, counts: int, q_at_counts: float) -> None:
        """Software homing: choose the offset so that ``counts`` maps to ``q_at_counts`` [rad]."""
        check_range("q_at_counts", q_at_counts, -2.0 * math.pi, 2.0 * math.pi, "rad")
        raw = self._cfg.sign * RAD_PER_COUNT * (counts % COUNTS_PER_REV)
        self._offset = wrap_angle(q_at_counts - raw, 0.0)

    def counts_to_rad(self, counts: int) -> float:
        """q = wrap(sign·2π·c/4096 + offset) [rad] (module docstring)."""
        q = self._cfg.sign * RAD_PER_COUNT * (counts % COUNTS_PER_REV) + self._offset
        return wrap_angle(q, self._cfg.wrap_center)

    def transaction_time(self, busy_polls: int | None = None) -> float:
        return self._cfg.transaction_time(busy_polls)  # [s]

    @property
    def needs_power_cycle(self) -> bool:
        """True after a zero set until :meth:`confirm_power_cycle` has seen the new zero."""
        return self._needs_power_cycle

    @property
    def unchanged_reads(self) -> int:
        """Consecutive reads that returned exactly the previous count."""
        return self._unchanged

    @property
    def last_counts(self) -> int | None:
        return self._last_counts

    # --- the protocol ---

    def _xfer(self, byte: int) -> int:
        """One single-byte transfer (CS asserted for this byte only), after the inter-byte gap."""
        if self._closed:
            raise BridgeError("not_open", "AMT203: the SPI link is closed")
        if self._last_end is not None:
            wait = self._cfg.byte_gap - (self._clock.now() - self._last_end)
            if wait > 0.0:
                self._clock.sleep(wait)
        try:
            reply = self._spi.transfer(bytes((byte,)))
        except BridgeError:
            raise
        except Exception as exc:  # spidev raises OSError; any transport failure is a lost link
            raise BridgeError("link_lost", f"AMT203: SPI transfer failed: {exc}") from exc
        finally:
            self._last_end = self._clock.now()
        if len(reply) != 1:
            raise BridgeError("protocol", f"AMT203: transport returned {len(reply)} bytes for 1")
        return reply[0]

    def _poll_for(self, command: int, answer: int, max_polls: int, timeout: float) -> None:
        """Send ``command``, then NOPs until the reply is ``answer``; 0xA5 means busy."""
        t0 = self._clock.now()
        first = self._xfer(command)
        if first != IDLE and first not in BUS_IDLE:
            raise BridgeError("protocol", f"AMT203: reply 0x{first:02X} to command "
                              f"0x{command:02X}, expected the idle character 0xA5")
        heard = first == IDLE  # has the encoder driven MISO at all?
        busy = 0
        r = first
        for _ in range(max_polls):
            r = self._xfer(NOP_A5)
            if r == answer:
                self.last_busy_polls = busy
                return
            if r == IDLE:
                heard = True
                busy += 1
            elif r not in BUS_IDLE:
                raise BridgeError("protocol", f"AMT203: reply 0x{r:02X} while waiting for "
                                  f"0x{answer:02X} (only 0xA5 or the answer are valid)")
            elapsed = self._clock.now() - t0
            if elapsed > timeout:
                raise BridgeError("timeout", self._timeout_text(command, heard, r, elapsed))
        raise BridgeError("timeout", self._timeout_text(command, heard, r, None, max_polls))

    @staticmethod
    def _timeout_text(command: int, heard: bool, last: int, elapsed: float | None,
                      polls: int | None = None) -> str:
        what = f"{elapsed * 1e3:.3g} ms" if elapsed is not None else f"{polls} polls"
        if not heard:
            return (f"AMT203: no reply to 0x{command:02X} after {what} (MISO stays at "
                    f"0x{last:02X}: encoder unpowered, unplugged or wrong SPI mode)")
        return f"AMT203: still busy (0xA5) after {what} for command 0x{command:02X}"

    def _rd_pos(self) -> int:
        self._poll_for(RD_POS, RD_POS, self._cfg.max_polls, self._cfg.timeout)
        msb = self._xfer(NOP_A5)
        lsb = self._xfer(NOP_A5)
        if self._cfg.check_msb and msb & 0xF0:
            raise BridgeError("protocol", f"AMT203: MSB 0x{msb:02X} has its high nibble set "
                              "(not a 12-bit position)")
        return ((msb & 0x0F) << 8) | lsb

    def _flush(self) -> None:
        """After a cut-short transaction the encoder may still have bytes queued: clock NOPs
        until two idle characters in a row (best effort; bounded)."""
        idle = 0
        for _ in range(self._cfg.max_polls + 3):
            idle = idle + 1 if self._xfer(NOP_A5) == IDLE else 0
            if idle >= 2:
                self._dirty = False
                return
        log.debug("AMT203: no idle line after flushing; the next read will tell")

    def _guarded(self, op: Callable[[], T]) -> T:
        if self._dirty:
            self._flush()
        try:
            return op()
        except BridgeError:
            self._dirty = True
            raise

    def check_link(self) -> None:
        """A ``nop_a5`` must be answered 0xA5; used at open."""
        def op() -> None:
            replies = []
            for _ in range(4):  # up to 3 leftover bytes of an interrupted read
                r = self._xfer(NOP_A5)
                if r == IDLE:
                    return
                replies.append(r)
            if all(r in BUS_IDLE for r in replies):
                raise BridgeError("timeout", f"AMT203: no reply to nop_a5 (MISO at "
                                  f"0x{replies[-1]:02X}: encoder unpowered or unplugged)")
            raise BridgeError("protocol", "AMT203: nop_a5 answered "
                              + " ".join(f"0x{r:02X}" for r in replies) + ", expected 0xA5")
        self._guarded(op)

    def read_counts(self) -> int:
        """One position [counts, 0…4095] through ``rd_pos`` (twice with ``double_read``),
        checked for plausibility as configured."""
        def op() -> int:
            c = self._rd_pos()
            if self._cfg.double_read:
                c2 = self._rd_pos()
                if abs(count_delta(c2, c)) > self._cfg.agree_counts:
                    raise BridgeError("protocol", f"AMT203: two reads disagree ({c} and {c2} "
                                      f"counts; allowed {self._cfg.agree_counts})")
                c = c2
            return c
        c = self._guarded(op)
        self._check_plausible(c)
        return c

    def _check_plausible(self, c: int) -> None:
        now = self._clock.now()
        if self._last_counts is not None:
            d = count_delta(c, self._last_counts)
            if self._cfg.max_rate > 0.0:
                dt = max(now - self._last_time, 0.0)
                allowed = self._cfg.max_rate * dt / RAD_PER_COUNT + self._cfg.jump_slack_counts
                if abs(d) > allowed:
                    # keep the old reference: a glitch must not become the new truth
                    raise BridgeError("protocol", f"AMT203: implausible jump of {d} counts in "
                                      f"{dt * 1e3:.3g} ms (max_rate {self._cfg.max_rate} rad/s)")
            self._unchanged = self._unchanged + 1 if d == 0 else 0
        self._last_counts = c
        self._last_time = now
        if self._cfg.frozen_reads and self._unchanged >= self._cfg.frozen_reads:
            raise BridgeError("hardware_error", f"AMT203: position frozen at {c} counts for "
                              f"{self._unchanged} reads")

    def read_position(self) -> float:
        """[rad] model coordinates."""
        return self.counts_to_rad(self.read_counts())

    def set_zero_point(self) -> None:
        """Store the current pose as zero in the encoder's EEPROM (``set_zero_point``, 0x70,
        answered 0x80). It takes effect only after a power cycle: :attr:`needs_power_cycle`
        is set until :meth:`confirm_power_cycle` succeeds."""
        self._guarded(lambda: self._poll_for(SET_ZERO_POINT, ZERO_DONE,
                                             self._cfg.zero_max_polls, self._cfg.zero_timeout))
        self._needs_power_cycle = True
        log.warning("AMT203: zero point stored in EEPROM; power-cycle the encoder for it to "
                    "take effect, then confirm")

    def confirm_power_cycle(self) -> int:
        """After the encoder has been power-cycled (without moving the joint since the zero
        set), check that the pose reads ≈ 0 counts; clears :attr:`needs_power_cycle`. Returns
        the count read. Raises ``not_homed`` if the new zero is not in effect."""
        self._last_counts = None  # the zero moved: the old reference means nothing now
        self._unchanged = 0
        c = self.read_counts()
        if abs(count_delta(c, 0)) > self._cfg.zero_tolerance_counts:
            raise BridgeError("not_homed", f"AMT203: the zero pose reads {count_delta(c, 0)} "
                              "counts: the encoder has not been power-cycled since the zero "
                              "set (or the joint moved)")
        self._needs_power_cycle = False
        return c

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._spi.close()
            except Exception as exc:  # closing must not mask the reason we are closing
                log.warning("AMT203: closing the SPI link failed: %s", exc)


class SpidevTransport:
    """:class:`SpiTransport` over Linux ``spidev`` (``/dev/spidev<bus>.<device>``).

    **Untested here: no hardware in this repository's test environment.** ``spidev`` is
    imported inside the constructor, so this module imports without it. ``xfer2`` asserts CS
    for the whole call and releases it after; :class:`Amt203` always passes one byte, which
    gives the CS release between bytes that the AMT20 needs."""

    def __init__(self, bus: int = 0, device: int = 0, max_speed_hz: int = 500_000,
                 mode: int = 0) -> None:
        _check_int("bus", bus, 0, 255)
        _check_int("device", device, 0, 255)
        _check_int("max_speed_hz", max_speed_hz, 1_000, 2_000_000)
        _check_int("mode", mode, 0, 3)
        try:
            import spidev
        except ImportError as exc:
            raise BridgeError("not_open", "the 'spidev' package is not installed "
                              "(pip install spidev; Linux only)") from exc
        dev = spidev.SpiDev()
        try:
            dev.open(bus, device)
        except OSError as exc:
            raise BridgeError("not_open", f"cannot open /dev/spidev{bus}.{device}: {exc}") from exc
        dev.max_speed_hz = max_speed_hz
        dev.mode = mode
        dev.lsbfirst = False  # MSB first (datasheet: "the MSB is shifted in first")
        self._dev: Any = dev

    def transfer(self, data: bytes) -> bytes:
        return bytes(self._dev.xfer2(list(data)))

    def close(self) -> None:
        self._dev.close()
