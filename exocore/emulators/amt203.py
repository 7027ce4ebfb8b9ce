"""An in-process AMT203 encoder, an emulated current-mode amplifier, and a 1-DOF joint that
couples them — enough to drive :class:`~exocore.bridges.harmonic_drive.HarmonicDriveJoint`
end to end with no hardware (tests now, a hardware-in-the-loop demo later).

SPI has no OS-level equivalent of a pty, so :class:`Amt203Emulator` *is* the
:class:`~exocore.bridges.base.SpiTransport`: the driver's ``transfer`` calls land directly in
a byte-level model of the encoder.

The model (per byte, full duplex: the reply to byte *k* is what the encoder had queued before
it received byte *k*), following the AMT20-series datasheet:

* idle: every reply is 0xA5; ``nop_a5`` (0x00) changes nothing;
* ``rd_pos`` (0x10): the reply to the command byte is 0xA5; then ``busy_polls`` more 0xA5;
  then the echo 0x10, the MSB (position bits 11–8) and the LSB. The position is latched when
  the echo is produced. A command sent on the byte that clocks out the LSB starts the next
  sequence (the datasheet allows overlapping commands); commands sent earlier are ignored;
* ``set_zero_point`` (0x70): ``zero_busy_polls`` replies of 0xA5, then 0x80; the current
  absolute count is written to "EEPROM" but the position keeps using the old zero until
  :meth:`Amt203Emulator.power_cycle`;
* unknown commands are ignored.

Timing: each byte takes 8/``spi_hz`` on the clock (``model_byte_time``), and a byte that
starts less than ``min_gap`` (20 µs) after the previous one ended — or any byte after the
first of a multi-byte transfer, where CS is not released — is a *gap violation*. Decision:
by default the emulator then answers garbage and ignores the byte (``gap_violation="garbage"``)
so a driver that skips the gap fails loudly in tests; the datasheet only says a short gap
"forces wait sequences", which ``gap_violation="wait"`` models (reply 0xA5, byte ignored).

Faults: :meth:`Amt203Emulator.set_fault` — ``"busy_forever"`` (0xA5 to everything),
``"miso_high"`` / ``"miso_low"`` (0xFF / 0x00: nobody drives MISO), ``"garbage"`` (random
bytes), ``"raise"`` (the transfer raises OSError, as a failing spidev ioctl does);
:meth:`~Amt203Emulator.freeze` (the position stops updating); :meth:`~Amt203Emulator.corrupt_next`
and ``corrupt_rate`` (bit errors on MISO, seeded).
"""

from __future__ import annotations

import errno
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from exocore.bridges.amt203 import (
    BITS_PER_TRANSFER,
    COUNTS_PER_REV,
    IDLE,
    MIN_BYTE_GAP,
    NOP_A5,
    RD_POS,
    SET_ZERO_POINT,
    ZERO_DONE,
    Amt203,
    Amt203Config,
)
from exocore.bridges.harmonic_drive import (
    FHA_14C_100,
    HarmonicDriveJoint,
    HarmonicDriveParams,
    HarmonicJointConfig,
)
from exocore.clock import Clock
from exocore.validation import ConfigError, check_choice, check_range

FAULTS = ("busy_forever", "miso_high", "miso_low", "garbage", "raise")
GAP_VIOLATION_MODES = ("garbage", "wait")
_MEANINGFUL = (IDLE, RD_POS, ZERO_DONE, 0x00, 0xFF)  # garbage avoids these bytes
_EPS = 1e-12  # [s] float slack on the gap check (ManualClock sums floats)


class Amt203Emulator:
    """A byte-level AMT203 that implements :class:`~exocore.bridges.base.SpiTransport`.

    ``angle`` is the encoder shaft's absolute angle [rad] (before the encoder's zero), a float
    or a callable of the clock time ``t`` [s]."""

    def __init__(self, clock: Clock, angle: float | Callable[[float], float] = 0.0, *,
                 busy_polls: int = 1, zero_busy_polls: int = 3, min_gap: float = MIN_BYTE_GAP,
                 spi_hz: float = 500e3, model_byte_time: bool = True,
                 gap_violation: str = "garbage", corrupt_rate: float = 0.0,
                 seed: int = 0, keep_log: bool = True) -> None:
        for field, value in (("busy_polls", busy_polls), ("zero_busy_polls", zero_busy_polls)):
            if not isinstance(value, int) or not 0 <= value <= 10000:
                raise ConfigError(field, f"{field} must be an integer 0 to 10000, got {value!r}")
        check_range("min_gap", min_gap, 0.0, 1e-2, "s")
        check_range("spi_hz", spi_hz, 1e3, 1e8, "Hz")
        check_choice("gap_violation", gap_violation, GAP_VIOLATION_MODES)
        check_range("corrupt_rate", corrupt_rate, 0.0, 1.0)
        self._clock = clock
        self._angle: float | Callable[[float], float] = angle
        self.busy_polls = busy_polls
        self.zero_busy_polls = zero_busy_polls
        self.min_gap = min_gap  # [s]
        self.byte_time = BITS_PER_TRANSFER / spi_hz  # [s]
        self.model_byte_time = model_byte_time
        self.gap_violation = gap_violation
        self.corrupt_rate = corrupt_rate
        self._rng = np.random.default_rng(seed)
        self._out: deque[int] = deque()
        self._busy = 0  # 0xA5 replies left before the pending operation completes
        self._op: int | None = None
        self._last_end = -math.inf  # [s]
        self._fault: str | None = None
        self._frozen: int | None = None  # latched absolute count while frozen
        self._corrupt_skip = 0
        self._corrupt_next = 0
        self._corrupt_mask = 0
        self.eeprom_zero = 0  # [counts] absolute count stored by set_zero_point
        self.active_zero = 0  # [counts] the zero in use (EEPROM value at the last power-up)
        self.closed = False
        # introspection for tests
        self.log: list[tuple[int, int]] = []  # (MOSI, MISO) per byte, with keep_log
        self.keep_log = keep_log  # False on a rig: a session's bytes would fill the memory
        self.gap_violations = 0
        self.min_gap_seen = math.inf  # [s] shortest gap the host left between bytes
        self.bytes_exchanged = 0

    # --- the shaft ---

    @property
    def angle(self) -> float:
        """[rad] the shaft angle now."""
        a = self._angle
        return float(a(self._clock.now())) if callable(a) else float(a)

    @angle.setter
    def angle(self, value: float) -> None:
        self._angle = float(value)

    def set_angle_source(self, source: Callable[[float], float]) -> None:
        self._angle = source

    def absolute_counts(self) -> int:
        """The shaft angle quantised to 12 bits (floor), before the encoder's zero."""
        if self._frozen is not None:
            return self._frozen
        return math.floor(self.angle / (2.0 * math.pi) * COUNTS_PER_REV) % COUNTS_PER_REV

    def counts(self) -> int:
        """What ``rd_pos`` would report now: absolute counts minus the active zero."""
        return (self.absolute_counts() - self.active_zero) % COUNTS_PER_REV

    # --- faults ---

    def set_fault(self, fault: str | None) -> None:
        if fault is not None:
            check_choice("fault", fault, FAULTS)
        self._fault = fault

    def freeze(self, frozen: bool = True) -> None:
        """Stuck position: keep reporting the count of this moment."""
        self._frozen = None  # so that absolute_counts() reads the live shaft
        self._frozen = self.absolute_counts() if frozen else None

    def corrupt_next(self, n: int = 1, mask: int = 0x40, skip: int = 0) -> None:
        """XOR ``mask`` into the MISO byte of the ``n`` bytes after the next ``skip`` ones."""
        self._corrupt_skip = skip
        self._corrupt_next = n
        self._corrupt_mask = mask & 0xFF

    def power_cycle(self) -> None:
        """Power off and on: the EEPROM zero becomes active; any sequence in progress is lost."""
        self.active_zero = self.eeprom_zero
        self._out.clear()
        self._busy = 0
        self._op = None

    # --- SpiTransport ---

    def transfer(self, data: bytes) -> bytes:
        if self.closed:
            raise OSError(errno.EBADF, "emulated spidev is closed")
        if self._fault == "raise":
            raise OSError(errno.EIO, "emulated SPI transfer failure")
        out = bytearray()
        for i, mosi in enumerate(data):
            start = self._clock.now()
            gap = start - self._last_end
            self.min_gap_seen = min(self.min_gap_seen, gap) if i == 0 else 0.0
            ok = i == 0 and gap >= self.min_gap - _EPS  # CS is held within one transfer
            if self._fault is not None:
                miso = self._fault_byte()
            elif not ok:
                self.gap_violations += 1
                miso = IDLE if self.gap_violation == "wait" else self._garbage()
            else:
                miso = self._exchange(mosi)
            miso = self._corrupt(miso)
            if self.model_byte_time:
                self._clock.sleep(self.byte_time)
            self._last_end = self._clock.now()
            if self.keep_log:
                self.log.append((mosi, miso))
            self.bytes_exchanged += 1
            out.append(miso)
        return bytes(out)

    def close(self) -> None:
        self.closed = True

    # --- the state machine ---

    def _exchange(self, mosi: int) -> int:
        if self._busy > 0:
            miso = IDLE
            self._busy -= 1
            if self._busy == 0:
                self._complete()
        elif self._out:
            miso = self._out.popleft()
        else:
            miso = IDLE
            if mosi == NOP_A5 and self._op is None:
                self._track_shaft()
        if mosi != NOP_A5 and self._busy == 0 and not self._out and self._op is None:
            self._start(mosi)
        return miso

    def _track_shaft(self) -> None:
        """Bring a lazily integrated shaft (:class:`JointPhysics`) up to now.

        Why, on an idle NOP: a real encoder samples its shaft continuously, so how long ago
        it was last read does not change how fast it answers. The emulated link is integrated
        lazily, at the next read, in 0.1 ms substeps; a rig built and then left while the
        loop started up (0.1 s on a slow start) integrated that whole backlog inside the first
        ``rd_pos``, whose 2 ms timeout it overran ("still busy (0xA5) after 2.1-3.5 ms" in
        CI). The driver's ``check_link`` at open is such a NOP: the backlog is integrated
        there, outside any timed read. Only idle NOPs do it, so the loop's reads (command,
        then NOPs inside the operation) integrate exactly as before."""
        if self._frozen is None and callable(self._angle):
            self._angle(self._clock.now())

    def _start(self, command: int) -> None:
        if command == RD_POS:
            self._op, self._busy = RD_POS, self.busy_polls
        elif command == SET_ZERO_POINT:
            self._op, self._busy = SET_ZERO_POINT, self.zero_busy_polls
        else:
            return  # unknown command: ignored
        if self._busy == 0:
            self._complete()

    def _complete(self) -> None:
        if self._op == RD_POS:
            c = self.counts()
            self._out.extend((RD_POS, (c >> 8) & 0x0F, c & 0xFF))
        elif self._op == SET_ZERO_POINT:
            self.eeprom_zero = self.absolute_counts()
            self._out.append(ZERO_DONE)
        self._op = None

    def _fault_byte(self) -> int:
        if self._fault == "busy_forever":
            return IDLE
        if self._fault == "miso_high":
            return 0xFF
        if self._fault == "miso_low":
            return 0x00
        return self._garbage()

    def _garbage(self) -> int:
        while True:
            b = int(self._rng.integers(0, 256))
            if b not in _MEANINGFUL:
                return b

    def _corrupt(self, miso: int) -> int:
        if self._corrupt_next > 0:
            if self._corrupt_skip > 0:
                self._corrupt_skip -= 1
            else:
                self._corrupt_next -= 1
                miso ^= self._corrupt_mask
        if self.corrupt_rate > 0.0 and self._rng.random() < self.corrupt_rate:
            miso ^= 1 << int(self._rng.integers(0, 8))
        return miso


class EmulatedTorquePath:
    """A current-mode servo amplifier (implements
    :class:`~exocore.bridges.harmonic_drive.TorqueCommandPath`). Like a real one, it clamps a
    command beyond its current limit (counting it in ``saturations``), outputs no current while
    disabled or faulted, and refuses to enable with a fault active."""

    def __init__(self, current_limit: float = FHA_14C_100.current_limit, *,
                 failsafe_action: Callable[[], None] | None = None) -> None:
        check_range("current_limit", current_limit, 0.01, 100.0, "A")
        self.current_limit = current_limit  # [A]
        self.enabled = False
        self.command = 0.0  # [A] last command, clamped
        self.commands: list[float] = []  # [A] every command received, as sent
        self.saturations = 0
        self.enable_count = 0
        self._fault: str | None = None
        self._failsafe_action = failsafe_action
        self.before_change: Callable[[], None] | None = None  # lets a joint model catch up

    def _changing(self) -> None:
        if self.before_change is not None:
            self.before_change()

    def enable(self) -> None:
        self._changing()
        if self._fault is None:
            self.enabled = True
            self.enable_count += 1

    def disable(self) -> None:
        self._changing()
        self.enabled = False

    def command_current(self, amps: float) -> None:
        if not math.isfinite(amps):
            raise ValueError(f"current command must be finite, got {amps!r}")
        self._changing()
        self.commands.append(amps)
        if abs(amps) > self.current_limit:
            self.saturations += 1
            amps = math.copysign(self.current_limit, amps)
        self.command = amps

    def fault(self) -> str | None:
        return self._fault

    def inject_fault(self, fault: str | None) -> None:
        """A fault latches the output off (e.g. "overcurrent", "encoder", "overtemperature")."""
        self._changing()
        self._fault = fault
        if fault is not None:
            self.enabled = False

    @property
    def output_current(self) -> float:
        """[A] what flows in the motor."""
        return self.command if self.enabled and self._fault is None else 0.0

    def failsafe(self) -> Callable[[], None] | None:
        return self._failsafe_action


@dataclass(frozen=True, slots=True)
class JointPhysicsParams:
    """The emulated link: J·φ̈ = K_t·N·η·i − b·φ̇ − m·g·l·sin(φ − φ_hang), with hard stops."""

    inertia: float = 0.25  # [kg·m²] at the output: FHA-14C-100 0.20 (datasheet) + a light link
    damping: float = 2.0  # [N·m·s/rad] gear + joint viscous friction (assumption)
    gravity_torque: float = 0.0  # [N·m] m·g·l of link + limb; 0 = horizontal-axis-free test
    hang_angle: float = 0.0  # [rad] shaft angle at which gravity exerts no torque
    stop_min: float = -math.inf  # [rad] mechanical stops (shaft angle)
    stop_max: float = math.inf  # [rad]
    max_step: float = 1e-4  # [s] integration substep

    def __post_init__(self) -> None:
        check_range("inertia", self.inertia, 1e-4, 100.0, "kg·m²")
        check_range("damping", self.damping, 0.0, 1000.0, "N·m·s/rad")
        check_range("gravity_torque", self.gravity_torque, 0.0, 1000.0, "N·m")
        check_range("hang_angle", self.hang_angle, -2 * math.pi, 2 * math.pi, "rad")
        if not self.stop_min < self.stop_max:
            raise ConfigError("stop_min", "stop_min must be below stop_max")
        check_range("max_step", self.max_step, 1e-6, 1e-2, "s")


class JointPhysics:
    """Integrates the link (semi-implicit Euler, substeps ≤ ``max_step``) lazily up to the
    clock time whenever the angle is asked for, with the amplifier's output current held
    constant in between; the amplifier calls :meth:`sync` before its output changes."""

    def __init__(self, clock: Clock, amplifier: EmulatedTorquePath,
                 drive: HarmonicDriveParams = FHA_14C_100,
                 params: JointPhysicsParams | None = None, phi0: float = 0.0) -> None:
        self._clock = clock
        self._amp = amplifier
        self._drive = drive
        self._p = params if params is not None else JointPhysicsParams()
        self.phi = float(phi0)  # [rad] shaft angle
        self.omega = 0.0  # [rad/s]
        self._t = clock.now()
        self.external_torque = 0.0  # [N·m] e.g. a patient pushing
        amplifier.before_change = self.sync

    def torque(self) -> float:
        """[N·m] the actuator's output torque now: K_t·N·η·i."""
        return self._drive.torque_per_amp * self._amp.output_current

    def sync(self) -> None:
        t = self._clock.now()
        p = self._p
        tau_m = self.torque() + self.external_torque
        while t - self._t > 0.0:
            h = min(p.max_step, t - self._t)
            acc = (tau_m - p.damping * self.omega
                   - p.gravity_torque * math.sin(self.phi - p.hang_angle)) / p.inertia
            self.omega += h * acc
            self.phi += h * self.omega
            if self.phi < p.stop_min or self.phi > p.stop_max:
                self.phi = min(max(self.phi, p.stop_min), p.stop_max)
                self.omega = 0.0
            self._t += h
        self._t = t

    def angle(self, t: float) -> float:
        """Angle source for :class:`Amt203Emulator` (``t`` is the clock's now)."""
        self.sync()
        return self.phi


@dataclass(slots=True)
class EmulatedHarmonicRig:
    """A whole emulated joint: the driver objects and the emulated hardware behind them."""

    joint: HarmonicDriveJoint
    encoder: Amt203Emulator
    amplifier: EmulatedTorquePath
    physics: JointPhysics


def emulated_harmonic_joint(clock: Clock, name: str = "knee", *,
                            encoder_config: Amt203Config | None = None,
                            joint_config: HarmonicJointConfig | None = None,
                            drive: HarmonicDriveParams = FHA_14C_100,
                            physics: JointPhysicsParams | None = None, phi0: float = 0.0,
                            busy_polls: int = 1,
                            failsafe_action: Callable[[], None] | None = None,
                            ) -> EmulatedHarmonicRig:
    """A :class:`HarmonicDriveJoint` wired to an emulated AMT203, amplifier and link."""
    enc_cfg = encoder_config if encoder_config is not None else Amt203Config()
    amp = EmulatedTorquePath(drive.current_limit, failsafe_action=failsafe_action)
    phys = JointPhysics(clock, amp, drive, physics, phi0)
    emu = Amt203Emulator(clock, phys.angle, busy_polls=busy_polls, spi_hz=enc_cfg.spi_hz)
    joint = HarmonicDriveJoint(name, Amt203(emu, clock, enc_cfg), amp, drive, joint_config)
    return EmulatedHarmonicRig(joint, emu, amp, phys)


def emulated_knee(clock: Clock, assume_homed: bool = True) -> HarmonicDriveJoint:
    """The knee–ankle device's emulated knee (the ``emulated_rig`` bridge,
    :func:`exocore.emulators.rig.build_emulated_rig`): the FHA-14C joint on an emulated
    AMT203, amplifier and 1-DOF link."""
    rig = emulated_harmonic_joint(clock, "knee",
                                  joint_config=HarmonicJointConfig(assume_homed=assume_homed))
    return rig.joint
