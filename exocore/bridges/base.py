"""One interface between the session runtime and whatever moves the joints.

A *bridge* is a two-joint device (a leg of the knee–ankle or the hip–knee exoskeleton) as the
control loop sees it: read the joints, command torques, switch torque off. The simulator
bridge and the hardware bridges have the same interface and the same code path in the loop,
so a controller cannot tell them apart.

A hardware bridge is made of one :class:`JointActuator` per joint (a Dynamixel MX-106T, a
harmonic-drive joint with an AMT203 encoder, …) and optionally an :class:`EstopInput`; see
:class:`ActuatorBridge`. Each actuator talks over a transport handed to it (a
:class:`SerialTransport` or an :class:`SpiTransport`) and times out on a clock handed to it
(:class:`exocore.clock.Clock`), so tests drive real protocol code against emulated devices.

Units: SI, in the *model* coordinates of :mod:`exocore.models.device` (the controller's
angles); each actuator maps its raw counts to them with its own sign and zero offset.

Redundant position sensing: a joint with two position sensors (the FHA-14C knee's motor
encoder through its 100:1 gear against its AMT203 link encoder; a series elastic joint's
motor-side and link-side encoders across its spring) reports the second one as
:attr:`BridgeReading.q_redundant` and declares, in
:attr:`BridgeCapabilities.redundancy_tolerance`, how far the two may disagree; the safety
supervisor latches ``sensor_disagree`` (category 0) beyond it. For a series elastic joint
the tolerance is :func:`series_elastic_tolerance`: the spring's deflection at the torque
limit plus both sensors' accuracy.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from exocore.validation import ConfigError, check_range

#: Sensor names a capability list may hold.
SENSORS = ("position", "velocity", "torque", "current", "interaction_force", "temperature")


class BridgeError(Exception):
    """A bridge or actuator could not do what it was asked. ``code`` is stable, for logs,
    the safety supervisor and the session record: ``timeout``, ``checksum``, ``protocol``,
    ``hardware_error``, ``link_lost``, ``not_homed``, ``not_open``, ``out_of_range``."""

    def __init__(self, code: str, message: str, joint: str | None = None) -> None:
        super().__init__(f"{joint}: {message}" if joint else message)
        self.code = code
        self.joint = joint


def exception_text(exc: BaseException) -> str:
    """An exception in words for a log or a fault message: a :class:`BridgeError`'s own
    message, any other with its type (``termios.error: (5, 'Input/output error')``)."""
    if isinstance(exc, BridgeError):
        return str(exc)
    kind = type(exc)
    name = kind.__qualname__ if kind.__module__ == "builtins" \
        else f"{kind.__module__}.{kind.__qualname__}"
    return f"{name}: {exc}"


def series_elastic_tolerance(torque_limit: float, stiffness: float, accuracy: float) -> float:
    """[rad] How far a series elastic joint's motor-side and link-side positions may
    disagree: the spring's deflection at the torque limit, τ_max / k, plus ``accuracy``
    (both sensors' errors together: counts, eccentricity, the gear's backlash).

    ``torque_limit`` [N·m], ``stiffness`` k [N·m/rad] of the torsional spring, ``accuracy``
    [rad].
    """
    check_range("torque_limit", torque_limit, 0.0, 1000.0, "N·m")
    check_range("stiffness", stiffness, 1e-3, 1e7, "N·m/rad")
    check_range("accuracy", accuracy, 0.0, 1.0, "rad")
    return torque_limit / stiffness + accuracy


def _check_tolerances(tolerance: tuple[float, ...], n: int) -> tuple[float, ...]:
    """``tolerance`` per joint (``()``: NaN per joint, no second sensor anywhere),
    each NaN or within (0, 1] rad."""
    if not tolerance:
        return (math.nan,) * n
    if len(tolerance) != n:
        raise ConfigError("redundancy_tolerance", f"one tolerance per joint ({n}; NaN: no "
                                                  f"second sensor), got {len(tolerance)}")
    out = tuple(float(v) for v in tolerance)
    for i, tol in enumerate(out):
        if not math.isnan(tol):
            check_range(f"redundancy_tolerance[{i}]", tol, 1e-5, 1.0, "rad")
    return out


@dataclass(frozen=True, slots=True)
class BridgeCapabilities:
    """What a bridge declares; the runtime and the supervisor plan with it."""

    joints: tuple[str, ...]  # joint names, model order
    rate_hz: float  # [Hz] control rate its transport sustains; the loop runs at this rate
    torque_limits: tuple[float, ...]  # [N·m] per joint, what the actuator can apply
    sensors: tuple[str, ...] = ("position",)
    estop_input: bool = False  # a hardware e-stop button / hand switch is wired
    needs_homing: bool = False  # must be zeroed (AMT203 zero-set, Dynamixel offset) first
    simulated: bool = False  # True only for the simulator: may run at the ``fast`` pace
    device_watchdog: bool = False  # the device drops torque by itself if the host goes quiet
    # [rad] per joint, how far its two position sensors may disagree (backlash, compliance,
    # a series elastic spring at the torque limit, plus accuracy); NaN where a joint has no
    # second sensor; () — no joint has one — reads as NaN per joint.
    redundancy_tolerance: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.torque_limits) != len(self.joints):
            raise ConfigError("torque_limits", "one torque limit per joint")
        object.__setattr__(self, "redundancy_tolerance",
                           _check_tolerances(self.redundancy_tolerance, len(self.joints)))
        check_range("rate_hz", self.rate_hz, 1.0, 10000.0, "Hz")
        for i, lim in enumerate(self.torque_limits):
            check_range(f"torque_limits[{i}]", lim, 0.0, 1000.0, "N·m")
        for s in self.sensors:
            if s not in SENSORS:
                raise ConfigError("sensors", f"unknown sensor {s!r}; known: {', '.join(SENSORS)}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz  # [s]


@dataclass(slots=True)
class BridgeReading:
    """One read of every joint. Missing measurements are NaN (never a stale value)."""

    q: np.ndarray  # [rad] (n_joints,)
    qd: np.ndarray  # [rad/s] (n_joints,), NaN when the device reports no velocity
    tau: np.ndarray  # [N·m] (n_joints,) applied torque as the device reports it, or NaN
    interaction: np.ndarray = field(default_factory=lambda: np.zeros(2))  # [N·m] per joint
    estop_pressed: bool = False
    # [rad] (n_joints,) each joint's second position sensor (a geared joint's motor encoder,
    # a series elastic joint's motor side), in the same model coordinates; NaN where a joint
    # has none — and where a declared one gave no reading, which the supervisor faults.
    q_redundant: np.ndarray = field(default_factory=lambda: np.full(2, math.nan))


@dataclass(frozen=True, slots=True)
class ActuatorReading:
    position: float  # [rad] model coordinates
    velocity: float = math.nan  # [rad/s]; NaN when the device has no speed reading
    torque: float = math.nan  # [N·m] at the joint, from the device's current/load reading
    temperature: float = math.nan  # [°C] (the one non-SI unit: it is what devices report)
    # [rad] model coordinates, from the joint's second position sensor (NaN: none, or lost).
    redundant_position: float = math.nan


class Bridge(Protocol):
    """What the control loop needs from any device, simulated or real."""

    @property
    def capabilities(self) -> BridgeCapabilities: ...

    def open(self) -> None: ...

    def close(self) -> None: ...

    def is_homed(self) -> bool: ...

    def enable(self) -> None: ...  # torque on (after a successful read)

    def disable(self) -> None: ...  # torque off; must not raise; idempotent

    def read(self) -> BridgeReading: ...  # raises BridgeError

    def write(self, tau: np.ndarray) -> None: ...  # [N·m] (n_joints,); raises BridgeError

    def failsafe(self) -> Callable[[], None] | None:
        """A picklable zero-argument action that switches torque off *from another process*
        (the watchdog's, when the loop process itself has died); None when the device needs
        none (the simulator dies with the loop)."""
        ...


class JointActuator(abc.ABC):
    """One joint's actuator and its position sensor, behind its own transport."""

    name: str

    @property
    @abc.abstractmethod
    def rate_hz(self) -> float:
        """[Hz] the read + command rate this actuator's transport sustains."""

    @property
    @abc.abstractmethod
    def torque_limit(self) -> float:
        """[N·m] at the joint."""

    @property
    @abc.abstractmethod
    def sensors(self) -> tuple[str, ...]: ...

    @property
    def needs_homing(self) -> bool:
        return False

    @property
    def device_watchdog(self) -> bool:
        return False

    @property
    def redundancy_tolerance(self) -> float:
        """[rad] how far this joint's two position sensors may disagree; NaN: it has no
        second sensor (its readings' ``redundant_position`` is not judged)."""
        return math.nan

    def is_homed(self) -> bool:
        return True

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @abc.abstractmethod
    def enable_torque(self) -> None: ...

    @abc.abstractmethod
    def disable_torque(self) -> None:
        """Torque off. Must be safe to call in any state, repeatedly."""

    @abc.abstractmethod
    def read(self) -> ActuatorReading:
        """Raises :class:`BridgeError` on a timeout, a bad checksum or a device error."""

    @abc.abstractmethod
    def command_torque(self, tau: float) -> None:
        """[N·m] at the joint; the actuator saturates nothing itself (the supervisor does),
        but refuses a command beyond its limit with BridgeError('out_of_range')."""

    def failsafe(self) -> Callable[[], None] | None:
        return None


class EstopInput(abc.ABC):
    """A hardware e-stop (mushroom button, patient hand switch), polled every period."""

    @abc.abstractmethod
    def pressed(self) -> bool: ...


def _disable_all(actions: Sequence[Callable[[], None]]) -> None:
    for act in actions:
        act()


@dataclass(frozen=True, slots=True)
class CombinedFailsafe:
    """Run every joint's failsafe (picklable as long as each action is)."""

    actions: tuple[Callable[[], None], ...]

    def __call__(self) -> None:
        _disable_all(self.actions)


class ActuatorBridge:
    """A hardware leg: one :class:`JointActuator` per joint, plus an optional e-stop input."""

    def __init__(self, joints: Sequence[JointActuator], estop: EstopInput | None = None
                 ) -> None:
        if len(joints) != 2:
            raise ConfigError("joints", f"a leg bridge has 2 joints, got {len(joints)}")
        self._joints = tuple(joints)
        self._estop = estop
        self._caps = BridgeCapabilities(
            joints=tuple(j.name for j in joints),
            rate_hz=min(j.rate_hz for j in joints),
            torque_limits=tuple(j.torque_limit for j in joints),
            sensors=tuple(sorted({s for j in joints for s in j.sensors})),
            estop_input=estop is not None,
            needs_homing=any(j.needs_homing for j in joints),
            device_watchdog=all(j.device_watchdog for j in joints),
            redundancy_tolerance=tuple(j.redundancy_tolerance for j in joints),
        )

    @property
    def capabilities(self) -> BridgeCapabilities:
        return self._caps

    @property
    def joints(self) -> tuple[JointActuator, ...]:
        return self._joints

    def open(self) -> None:
        for j in self._joints:
            j.open()

    def close(self) -> None:
        self.disable()
        for j in self._joints:
            j.close()

    def is_homed(self) -> bool:
        return all(j.is_homed() for j in self._joints)

    def enable(self) -> None:
        for j in self._joints:
            j.enable_torque()

    def disable(self) -> None:
        for j in self._joints:
            try:
                j.disable_torque()
            except Exception:  # disabling the other joint matters more than this error
                continue

    def read(self) -> BridgeReading:
        readings = [j.read() for j in self._joints]
        return BridgeReading(
            q=np.array([r.position for r in readings]),
            qd=np.array([r.velocity for r in readings]),
            tau=np.array([r.torque for r in readings]),
            estop_pressed=self._estop.pressed() if self._estop is not None else False,
            q_redundant=np.array([r.redundant_position for r in readings]),
        )

    def write(self, tau: np.ndarray) -> None:
        for j, t in zip(self._joints, tau, strict=True):
            j.command_torque(float(t))

    def failsafe(self) -> Callable[[], None] | None:
        actions = [a for a in (j.failsafe() for j in self._joints) if a is not None]
        return CombinedFailsafe(tuple(actions)) if actions else None


class SerialTransport(Protocol):
    """A byte stream to a serial bus (RS-485/TTL for Dynamixel)."""

    def write(self, data: bytes) -> None: ...

    def read(self, n: int, timeout: float) -> bytes:
        """Up to ``n`` bytes, returning early with fewer if ``timeout`` [s] passes."""
        ...

    def reset_input(self) -> None: ...  # drop unread input (after a timeout or bad packet)

    def close(self) -> None: ...


class SpiTransport(Protocol):
    """A full-duplex SPI link to one device (chip select handled per transfer)."""

    def transfer(self, data: bytes) -> bytes:
        """Clock ``data`` out with CS asserted, return the bytes clocked in (same length)."""
        ...

    def close(self) -> None: ...
