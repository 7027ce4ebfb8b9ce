"""The simulator behind the bridge interface, with fault injection.

The control loop talks to it exactly as to hardware: :meth:`SimulatorBridge.read` returns
what a 12-bit encoder would (quantised, noisy angles; no velocity, the loop estimates it),
:meth:`SimulatorBridge.write` sets the torque the simulated actuators hold until the next
command. The plant advances on the bridge's clock: each read integrates the exocore plant
(RK4) over every whole control period elapsed since the last one, with the torque last
written held — so a late or stalled loop leaves the last torque acting for as long as it
stalls, as a Dynamixel in Protocol 1.0 would. In the ``fast`` pace the clock is a
:class:`~exocore.clock.ManualClock` the loop advances one period per step.

Fault injection (:class:`FaultInjection`), on the plant's time:

* ``encoder_freeze`` — the angle reading stops changing;
* ``nan`` — the angle reading is NaN;
* ``dropped_link`` — reads and writes raise ``BridgeError('link_lost')``; the simulated
  actuators keep the last torque, as a real servo without a bus watchdog does;
* ``slow_replies`` — each read takes ``magnitude`` seconds longer (on the bridge's clock);
* ``spasm`` — a torque of ``magnitude`` N·m on ``joint`` acts on the limb;
* ``stalled_loop`` — one read blocks for ``magnitude`` seconds (the loop stalls in its
  transport, the worst place it can);
* ``estop_button`` — the simulated hardware e-stop input reads pressed;
* ``reading_offset`` — ``joint``'s reading is off by ``magnitude`` rad (a slipped encoder
  coupling; beyond the plausible range it is an out-of-range reading);
* ``tremor`` — a torque of amplitude ``magnitude`` N·m at ``TREMOR_HZ`` on ``joint``.

A second position sensor per joint (``redundant_sensor``, off by default: every reading,
recording and campaign result stays as it was): the *motor* side of each joint — a geared
joint's motor encoder, a series elastic joint's motor-side encoder across its spring (the
spring's deflection τ/k with ``redundant_stiffness``) — read with its own noise stream and
resolution into :attr:`BridgeReading.q_redundant`; the bridge declares
``redundancy_tolerance`` for it. :class:`SensorFault` freezes or slips (an offset ramp) one
joint's *link* sensor (the reading the controller sees) or its *motor* sensor.

:meth:`SimulatorBridge.disable` models the drives' torque-enable line, separate from the data
link (like a drive's safe-torque-off input): it works even while the link is down.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from exocore.bridges.base import (
    BridgeCapabilities,
    BridgeError,
    BridgeReading,
    series_elastic_tolerance,
)
from exocore.bridges.simulated_kernel import (
    FAULT_KINDS,
    NOISE_BLOCK,
    READING_FAULTS,
    S_T,
    STOP_DAMPING,
    STOP_STIFFNESS,
    TREMOR_HZ,
    fault_bit,
    kernels_for,
    pack_state,
    rk4_rigid,
    state_views,
    stepper_for,
)
from exocore.clock import Clock
from exocore.config import Section, check_fields, param
from exocore.models.two_link import rigid_deriv
from exocore.simulator import Disturbance
from exocore.validation import ConfigError, check_range

__all__ = ["DEFAULT_MAGNITUDE", "FAULT_KINDS", "NOISE_BLOCK", "SPASM_DURATION",
           "STOP_DAMPING", "STOP_STIFFNESS", "TREMOR_HZ", "FaultInjection", "SensorFault",
           "SimulatorBridge", "SimulatorBridgeConfig", "default_duration", "rk4_rigid",
           "stepper_for"]

#: The magnitude of a fault when none is given (the fault campaign's): a 2 ms slow reply,
#: a 0.2 s stall, a 25 N·m spasm; the other kinds have none.
DEFAULT_MAGNITUDE = {"slow_replies": 0.002, "stalled_loop": 0.2, "spasm": 25.0}
#: [s] A spasm is a pulse (1 s); every other fault lasts to the end of the session.
SPASM_DURATION = 1.0


def default_duration(kind: str) -> float:
    """[s] How long a fault of ``kind`` lasts when no duration is given."""
    return SPASM_DURATION if kind == "spasm" else math.inf


@dataclass(frozen=True, slots=True)
class FaultInjection(Section):
    kind: Literal["encoder_freeze", "nan", "dropped_link", "slow_replies", "spasm",
                  "stalled_loop", "estop_button", "reading_offset",
                  "tremor"] = param(doc="the fault injected")
    start: float = param(lo=0.0, hi=1e6, unit="s", doc="plant time it starts at")
    duration: float = param(math.inf, 1e-6, math.inf, "s", "how long it lasts; null: to the "
                                                         "end", infinite=True)
    magnitude: float = param(0.0, -100.0, 100.0, "s or N·m",
                             "[s] for slow_replies/stalled_loop (0–10), [N·m] for spasm")
    joint: int = param(0, 0, 1, "", "the joint (spasm), model order")
    # Which of the session's legs: 0 its first (the left of a bilateral session, or its
    # only leg), 1 the right of a bilateral session. estop_button is the device's one
    # button and acts on every leg. (An index: a fractional one is refused, see config.)
    leg: int = param(0, 0, 1, "", "the session's leg (0: first/left, 1: right of both)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.kind in ("slow_replies", "stalled_loop"):
            check_range("magnitude", self.magnitude, 0.0, 10.0, "s")
        elif self.kind in ("spasm", "tremor"):
            check_range("magnitude", self.magnitude, -100.0, 100.0, "N·m")

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True, slots=True)
class SensorFault(Section):
    """One joint's position sensor failing: the *link* sensor (the reading the controller
    sees, :attr:`BridgeReading.q`) or the *motor* sensor (the second one,
    :attr:`BridgeReading.q_redundant`, with ``redundant_sensor``)."""

    sensor: Literal["link", "motor"] = param(doc="which of the joint's two position sensors")
    kind: Literal["freeze", "slip"] = param(doc="freeze: its reading stops changing; slip: "
                                                "it drifts off at ``rate`` (a slipping "
                                                "coupling)")
    start: float = param(lo=0.0, hi=1e6, unit="s", doc="plant time it starts at")
    rate: float = param(0.0, -10.0, 10.0, "rad/s", "how fast a slip drifts off")
    joint: int = param(0, 0, 1, "", "the joint, model order")
    duration: float = param(math.inf, 1e-6, math.inf, "s", "how long it lasts; null: to the "
                                                         "end", infinite=True)

    def __post_init__(self) -> None:
        check_fields(self)

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True, slots=True)
class SimulatorBridgeConfig(Section):
    """How the simulated device behaves (serialisable; the plant comes from the session)."""

    faults: tuple[FaultInjection, ...] = param((), doc="faults injected (the campaign's)")
    position_noise: float = param(2e-4, 0.0, 0.1, "rad", "std of the encoder reading")
    encoder_bits: int = param(12, 0, 24, "", "encoder resolution (AMT203: 12)")
    seed: int = param(0, 0, 2**63 - 1, "", "seed of the encoder noise")
    homed: bool = param(True, doc="false: a device that still needs zeroing (the session "
                                  "must refuse)")
    estop_input: bool = param(True, doc="a (simulated) e-stop button is wired")
    rate_hz: float = param(1000.0, 10.0, 10000.0, "Hz", "bridge rate (= 1/dt of the session)")
    # Start with the leg at rest as an unpowered leg would lie (settled under gravity on its
    # hard stops), as a therapist leaves it before pressing start; False: start at x0.
    settle: bool = param(True, doc="start with the leg settled on its hard stops, as an "
                                   "unpowered leg lies; false: at the session's start pose")
    # A second position sensor per joint (see the module docstring). Its seed is ``seed``'s
    # own second stream, so the first sensor's readings are the same with it on or off.
    redundant_sensor: bool = param(False, doc="a second (motor-side) position sensor per "
                                              "joint, judged by the supervisor")
    redundant_noise: float = param(2e-4, 0.0, 0.1, "rad", "std of the second sensor's reading")
    redundant_bits: int = param(16, 0, 24, "", "the second sensor's resolution at the joint")
    redundant_stiffness: float = param(0.0, 0.0, 1e6, "N·m/rad",
                                       "a series elastic joint's spring between the two "
                                       "sensors (0: rigid)")
    redundant_accuracy: float = param(0.005, 1e-5, 1.0, "rad",
                                      "how far the two sensors may disagree besides the "
                                      "spring (counts, noise, backlash); the tolerance "
                                      "declared adds τ_max / k for a spring")
    sensor_faults: tuple[SensorFault, ...] = param((), doc="link or motor sensors frozen or "
                                                           "slipping")

    def __post_init__(self) -> None:
        check_fields(self)


_LINK_DOWN = fault_bit("dropped_link")


def _count(v: float, quantum: float) -> float:
    """``v`` [rad] rounded to the nearest encoder count of ``quantum`` [rad], as
    ``quantum * np.floor(v / quantum + 0.5)`` gives it (non-finite values pass through)."""
    r = v / quantum + 0.5
    return quantum * (math.floor(r) if math.isfinite(r) else r)


class SimulatorBridge:
    """An exocore plant as a device (see the module docstring).

    A reading is one compiled call (:mod:`exocore.bridges.simulated_kernel`): it advances the
    plant (the plant faults, spasm and tremor, act there) and returns the noisy, quantised
    angles. The faults that act on the reading or the link (a frozen, NaN or offset reading,
    a dropped link, slow or stalled replies, the e-stop input) are handled here, in
    :meth:`_read_faulted`, in the periods they are active.
    """

    def __init__(self, plant_array: np.ndarray, x0: np.ndarray, joints: tuple[str, str],
                 torque_limits: tuple[float, float], clock: Clock,
                 config: SimulatorBridgeConfig | None = None,
                 disturbance: Disturbance | None = None,
                 plant_deriv: Any = rigid_deriv,
                 stops: tuple[tuple[float, float], tuple[float, float]] | None = None,
                 spring: tuple[float, float] | None = None,
                 spring_peak: float = 28.0) -> None:
        self._cfg = config or SimulatorBridgeConfig()
        # A series elastic plant (x = [q, q̇, θ, θ̇], exocore.models.sea): the command drives
        # the motors, the hard stops and a spasm act on the links, the motor-side encoder is
        # always there (the device has both), and the torque read is the spring's.
        self._spring = None if spring is None else (float(spring[0]), float(spring[1]))
        if self._spring is not None and np.asarray(x0).size < 8:
            raise ConfigError("x0", "a series elastic plant's state is [q₁, q₂, q̇₁, q̇₂, θ₁, "
                                    f"θ₂, θ̇₁, θ̇₂], got {np.asarray(x0).size} values")
        self._rk4 = stepper_for(plant_deriv)
        self._kernels = kernels_for(self._rk4)
        self._clock = clock
        self._dist = disturbance
        self._dt = 1.0 / self._cfg.rate_hz
        bits = self._cfg.encoder_bits
        self._quantum = 0.0 if bits == 0 else 2 * math.pi / 2**bits  # [rad] per count
        # Mechanical end stops [rad] (model coordinates): a stiff spring-damper past them, as
        # the device's hard stops; without them an unpowered simulated foot falls forever.
        self._stops = stops
        # Everything a period reads in the one array the kernels work on (the plant time, the
        # held command, the plant state and parameters, the faults, the encoder noise); the
        # parts the bridge reads or writes itself are views of it.
        self._s = pack_state(np.array(x0, dtype=np.float64), self._dt, self._quantum, stops,
                             np.ascontiguousarray(plant_array, dtype=np.float64),
                             self._cfg.faults, motor_side=self._spring is not None)
        views = state_views(self._s)
        self._x, self._tau = views.x, views.tau  # [N·m] the held command
        self._noise_block = views.noise  # drawn on the first reading (see _noise)
        self._noise_i = NOISE_BLOCK
        self._d = np.zeros((3, 2))  # [N·m] the disturbance at a period's stage times
        self._frozen_q: np.ndarray | None = None
        self._rng = np.random.default_rng(self._cfg.seed)
        self._noise_on = self._cfg.position_noise > 0
        self._torque_on = False
        self._open = False
        self._t0 = 0.0  # [s] the clock at open()
        self._stalled: set[int] = set()
        self._nan2 = np.full(2, math.nan)
        # The springs' tolerance is their deflection at the actuator's peak torque, not at
        # the session's cap: the motor's inertia winds a spring past the command for a few
        # milliseconds when the controller reverses (paper 001's ANTSMC does, every cycle).
        self._second = _SecondSensor(self._cfg, (spring_peak, spring_peak)
                                     if self._spring is not None else torque_limits,
                                     self._spring) \
            if self._cfg.redundant_sensor or self._cfg.sensor_faults \
            or self._spring is not None else None
        self._caps = BridgeCapabilities(
            joints=joints, rate_hz=self._cfg.rate_hz, torque_limits=torque_limits,
            sensors=("position", "torque"), estop_input=self._cfg.estop_input,
            needs_homing=not self._cfg.homed, simulated=True,
            redundancy_tolerance=self._second.tolerance if self._second is not None else ())
        self._tolerance = tuple(lim + 1e-9 for lim in self._caps.torque_limits)  # [N·m]
        # The active faults' bits at the plant time (it changes only in read).
        self._mask = self._active_mask()

    # --- the Bridge interface ---
    @property
    def capabilities(self) -> BridgeCapabilities:
        return self._caps

    def open(self) -> None:
        if self._cfg.settle:
            self._settle()
        self._open = True
        self._t0 = self._clock.now()

    def _settle(self, max_time: float = 30.0, still: float = 1e-3) -> None:
        """Integrate unpowered, without disturbance or faults, until the leg is at rest."""
        self._kernels.settle(round(max_time / self._dt), still, self._s)
        self._s[S_T] = 0.0
        self._mask = self._active_mask()

    def close(self) -> None:
        self.disable()
        self._open = False

    def is_homed(self) -> bool:
        return self._cfg.homed

    def enable(self) -> None:
        self._check_link("enable")
        self._torque_on = True

    def disable(self) -> None:
        self._torque_on = False
        self._tau[:] = 0.0

    def failsafe(self) -> Callable[[], None] | None:
        return None  # the simulated device dies with the loop process

    def read(self) -> BridgeReading:
        if not self._open:
            raise BridgeError("not_open", "the simulator bridge is not open")
        target = self._clock.now() - self._t0
        steps = -1  # the kernel advances over every whole period to target
        if self._dist is not None:
            self._advance_disturbed(target)
            steps = 0
        i = -1
        if self._noise_on:
            i = self._noise_i
            if i >= NOISE_BLOCK:
                self._draw_noise()
                i = self._noise_i = 0
        q = np.empty(2)
        mask = self._mask = self._kernels.read(target, steps, self._torque_on, i, self._s, q)
        if mask & READING_FAULTS:
            reading = self._read_faulted()
        else:
            if i >= 0:
                self._noise_i = i + 1
            self._frozen_q = None
            reading = BridgeReading(q, self._nan2.copy(),
                                    self._tau.copy() if self._torque_on else np.zeros(2))
        if self._second is not None:
            self._second.read(reading, self.plant_time, self._x,
                              self._tau if self._torque_on else np.zeros(2))
            if self._spring is not None:
                # The joint's torque sensor is its spring: K (θ − q) from the two encoders,
                # as the hardware bridge computes it (paper 001 §2, §6.2).
                red, link = reading.q_redundant, reading.q
                reading.tau = np.array((self._spring[0] * (red[0] - link[0]),
                                        self._spring[1] * (red[1] - link[1])))
        return reading

    def _read_faulted(self) -> BridgeReading:
        """The reading while a fault is active (the plant already advanced)."""
        t = self.plant_time
        active = self._active_faults()
        for i, f in enumerate(self._cfg.faults):
            if not f.active(t):
                continue
            if f.kind == "slow_replies":
                self._clock.sleep(f.magnitude)
            elif f.kind == "stalled_loop" and i not in self._stalled:
                self._stalled.add(i)
                self._clock.sleep(f.magnitude)
        if "dropped_link" in active:
            raise BridgeError("link_lost", "no reply to read: link down")
        # Scalar arithmetic on the two joints, as the kernel does it.
        q0, q1 = float(self._x[0]), float(self._x[1])
        if self._noise_on:
            n0, n1 = self._noise()
            q0, q1 = q0 + n0, q1 + n1
        qn = self._quantum
        if qn > 0.0:
            q0, q1 = _count(q0, qn), _count(q1, qn)
        q = np.array((q0, q1))
        if "encoder_freeze" in active:
            if self._frozen_q is None:
                self._frozen_q = np.array(q)
            q = self._frozen_q.copy()
        else:
            self._frozen_q = None
        if "reading_offset" in active:
            for f in self._cfg.faults:
                if f.kind == "reading_offset" and f.active(t):
                    q[f.joint] += f.magnitude
        if "nan" in active:
            q = np.full(2, math.nan)
        return BridgeReading(q=q, qd=self._nan2.copy(),
                             tau=self._tau.copy() if self._torque_on else np.zeros(2),
                             estop_pressed="estop_button" in active)

    def _noise(self) -> tuple[float, float]:
        """[rad] this reading's encoder noise per joint. Drawn NOISE_BLOCK readings at a time:
        one call for many is the same stream of numbers (a seeded generator's values do not
        depend on how they are asked for) at a fraction of the cost per reading."""
        i = self._noise_i
        if i >= NOISE_BLOCK:
            self._draw_noise()
            i = 0
        self._noise_i = i + 1
        row = self._noise_block[i]
        return float(row[0]), float(row[1])

    def _draw_noise(self) -> None:
        self._noise_block[:] = self._rng.normal(0.0, self._cfg.position_noise, (NOISE_BLOCK, 2))

    def write(self, tau: np.ndarray) -> None:
        if self._mask & _LINK_DOWN:
            raise BridgeError("link_lost", "no reply to write: link down")
        tol = self._tolerance
        if not (abs(tau[0]) <= tol[0] and abs(tau[1]) <= tol[1]):
            self._refuse(tau)
        if self._torque_on:
            self._tau[:] = tau

    def _refuse(self, tau: np.ndarray) -> None:
        for j in range(2):
            lim = self._caps.torque_limits[j]
            if not abs(tau[j]) <= lim + 1e-9:
                raise BridgeError("out_of_range", f"torque {tau[j]:.3f} N·m beyond the "
                                                  f"actuator's ±{lim:g} N·m",
                                  self._caps.joints[j])

    # --- for tests and the fault campaign ---
    def __deepcopy__(self, memo: dict[int, Any]) -> SimulatorBridge:
        """A copy whose views look into its own state array (``copy.deepcopy`` would copy
        each view apart from the array the kernels write): a session forked mid-run, as the
        freeze sweep does, goes on exactly as the original would."""
        twin = object.__new__(SimulatorBridge)
        memo[id(self)] = twin
        for name, value in vars(self).items():
            setattr(twin, name, copy.deepcopy(value, memo))
        views = state_views(twin._s)
        twin._x, twin._tau, twin._noise_block = views.x, views.tau, views.noise
        return twin

    @property
    def plant_state(self) -> np.ndarray:
        return self._x.copy()

    @property
    def plant_time(self) -> float:
        return float(self._s[S_T])

    @property
    def applied_torque(self) -> np.ndarray:
        return self._tau.copy() if self._torque_on else np.zeros(2)

    @property
    def torque_on(self) -> bool:
        return self._torque_on

    # --- internals ---
    def _fault(self, kind: str) -> bool:
        return kind in self._active_faults()

    def _active_faults(self) -> frozenset[str]:
        if not self._cfg.faults:
            return frozenset()
        t = self.plant_time
        return frozenset(f.kind for f in self._cfg.faults if f.active(t))

    def _active_mask(self) -> int:
        mask = 0
        for kind in self._active_faults():
            mask |= fault_bit(kind)
        return mask

    def _check_link(self, what: str) -> None:
        if self._mask & _LINK_DOWN:
            raise BridgeError("link_lost", f"no reply to {what}: link down")

    def _advance_disturbed(self, target: float) -> None:
        """Integrate over every whole period elapsed to ``target`` [s] with the disturbance
        (a Python object, evaluated at each period's stage times)."""
        assert self._dist is not None
        dt = self._dt
        steps = math.floor((target - self.plant_time) / dt + 1e-6)
        try:
            for _ in range(max(steps, 0)):
                t = self.plant_time
                self._d[:, :] = self._dist.evaluate(np.array([t, t + 0.5 * dt, t + dt]))
                self._kernels.step_disturbed(self._torque_on, self._s, self._d)
        except BaseException:
            self._mask = self._active_mask()  # the plant time moved: keep the link's state
            raise


class _SecondSensor:
    """The second position sensor of each joint and the :class:`SensorFault` s (see the
    module docstring): its own noise stream (``seed``'s second), so the link sensor's
    readings are those of a bridge without it."""

    def __init__(self, cfg: SimulatorBridgeConfig, torque_limits: tuple[float, float],
                 spring: tuple[float, float] | None = None,
                 spring_peak: float = 28.0) -> None:
        self._on = cfg.redundant_sensor or spring is not None
        self._noise = cfg.redundant_noise
        bits = cfg.redundant_bits
        self._quantum = 0.0 if bits == 0 else 2 * math.pi / 2**bits  # [rad] per count
        self._stiffness = cfg.redundant_stiffness
        self._faults = cfg.sensor_faults
        self._rng = np.random.default_rng([cfg.seed, 1])
        self._held: dict[int, float] = {}  # a frozen sensor's reading, by fault index
        if not self._on:
            self.tolerance: tuple[float, ...] = ()
        elif spring is not None:  # each joint's own spring at its torque limit
            self.tolerance = tuple(series_elastic_tolerance(lim, k, cfg.redundant_accuracy)
                                   for lim, k in zip(torque_limits, spring, strict=True))
        elif self._stiffness > 0.0:
            self.tolerance = tuple(series_elastic_tolerance(lim, self._stiffness,
                                                            cfg.redundant_accuracy)
                                   for lim in torque_limits)
        else:
            self.tolerance = (cfg.redundant_accuracy,) * 2

    def read(self, reading: BridgeReading, t: float, x: np.ndarray, tau: np.ndarray) -> None:
        """Fill ``reading.q_redundant`` (plant time ``t``, true state ``x``, the torque the
        actuators apply ``tau``) and apply the sensor faults active at ``t`` to both."""
        if self._on:
            red = np.empty(2)
            noise = self._rng.normal(0.0, self._noise, 2) if self._noise > 0.0 else (0.0, 0.0)
            for j in range(2):
                if x.size >= 8:  # a series elastic plant: its motor angles, x[4:6]
                    v = float(x[4 + j]) + float(noise[j])
                else:  # the motor side leads the link by the spring's deflection τ/k
                    v = float(x[j]) + (float(tau[j]) / self._stiffness
                                       if self._stiffness > 0.0 else 0.0) + float(noise[j])
                red[j] = _count(v, self._quantum) if self._quantum > 0.0 else v
            reading.q_redundant = red
        for i, f in enumerate(self._faults):
            if not f.active(t):
                self._held.pop(i, None)
                continue
            values = reading.q if f.sensor == "link" else reading.q_redundant
            if f.kind == "freeze":
                values[f.joint] = self._held.setdefault(i, float(values[f.joint]))
            else:
                values[f.joint] += f.rate * (t - f.start)
