"""Joint effects (friction, backlash, delay) and the building blocks every compiled plant shares.

Every effect is off by default, so a plant built with ``JointEffects()`` is the ideal plant
of the papers.

**Plant input layout.** The simulator calls ``deriv(t, x, u, p, dx)`` (``PLANT_DERIV_SIG``)
with an input vector laid out as

    u[U_JOINT:U_JOINT+2]              τ + d   actuator torque plus disturbance [N·m]
    u[U_ACTUATOR:U_ACTUATOR+2]        τ       actuator torque alone [N·m]
    u[U_DISTURBANCE:U_DISTURBANCE+2]  d       external disturbance alone [N·m]
    u[U_INPUT:U_INPUT+n_in]           the plant's own sampled inputs (e.g. a virtual user's
                                      intention), at the RK4 stage time

so a rigid plant reads u[0:2] (actuator and disturbance act at the same joint, as before),
while a flexible-joint plant puts τ on the motor and d on the link.

**Friction** (Coulomb + viscous, smooth):

    τ_f(v) = F_c tanh(v / v_s) + F_v v

The sign function of Coulomb friction is replaced by tanh with the velocity scale v_s: the
right-hand side stays smooth, so RK4 keeps its order, and τ_f·v ≥ 0 for every v, so friction
only ever removes energy (tested). Near v = 0 it acts as a viscous damper F_c/v_s; RK4 at the
step h stays stable while h·(F_c/v_s + F_v)/J < 2.78 for the smallest inertia J it acts on
(e.g. F_c = 1 N·m, v_s = 0.02 rad/s, J = 0.1 kg·m², h = 1 ms: 0.5). It does not model
stiction (a stuck joint); that needs a state machine and a variable step.

**Backlash** (gear play, ROBOTIS MX-106: 20 arcmin = 0.33°, the servo of paper 000's ankle):
a dead band of full width b in the transmission between motor and link. It needs the motor
as its own body, so it exists only in the flexible-joint model (:mod:`exocore.models.sea`):
the transmission spring becomes a dead-zone spring

    τ_s = K dz(θ − q),   dz(δ) = δ − b/2 (δ > b/2),  0 (|δ| ≤ b/2),  δ + b/2 (δ < −b/2)

with potential ½ K dz(δ)²; a geared, nominally rigid joint is the same model with the gear's
(high) torsional stiffness. The force is continuous, only its slope jumps at contact, so no
impulse is needed and energy is conserved exactly by the model (RK4 loses a little at each
contact change). A rigid plant refuses a backlash setting instead of ignoring it.

**Delay** (:class:`Delays`): whole control periods of sensing delay (the controller sees
the measurement of n_s periods ago) and actuation delay (the torque commanded at k is
applied over period k + n_a; zero torque before the first command arrives). They are
implemented in the simulator's loop with ring buffers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numba as nb
import numpy as np
from numba import types

from exocore.config import check_fields, param
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import (
    N_PARAMS,
    N_STATE,
    PLANT_DERIV_SIG,
    TwoLinkParams,
    acceleration,
)
from exocore.models.two_link import energy as link_energy
from exocore.validation import ConfigError

# --- plant input layout -----------------------------------------------------------------------
U_JOINT = 0  # [N·m] τ + d per joint
U_ACTUATOR = 2  # [N·m] τ per joint
U_DISTURBANCE = 4  # [N·m] d per joint
U_INPUT = 6  # first slot of the plant's own sampled inputs

#: Signature of a plant's measured output: ``output(t, x, p, y_out)``, y = the interaction
#: torque the human exerts on the exoskeleton per joint [N·m] (what aux[AUX_FORCE:+2] holds).
PLANT_OUTPUT_SIG = types.void(types.float64, types.float64[::1], types.float64[::1],
                              types.float64[::1])

MX106_BACKLASH = math.radians(0.33)  # [rad] ROBOTIS e-Manual MX-106: 20 arcmin


def plant_input(tau: np.ndarray, disturbance: np.ndarray | None = None,
                inputs: np.ndarray | None = None) -> np.ndarray:
    """The simulator's input vector ``u`` for a Python call of a plant's deriv."""
    t = np.asarray(tau, dtype=np.float64)
    d = np.zeros(2) if disturbance is None else np.asarray(disturbance, dtype=np.float64)
    extra = np.zeros(0) if inputs is None else np.asarray(inputs, dtype=np.float64)
    return np.ascontiguousarray(np.concatenate([t + d, t, d, extra]))


# --- configuration ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FrictionParams:
    """Coulomb + viscous joint friction, τ_f = F_c tanh(v / v_s) + F_v v (per joint)."""

    coulomb: tuple[float, float] = param((0.0, 0.0), 0.0, 100.0, "N·m",
                                         "Coulomb friction F_c per joint")
    viscous: tuple[float, float] = param((0.0, 0.0), 0.0, 100.0, "N·m·s/rad",
                                         "viscous friction F_v per joint")
    velocity_scale: float = param(0.02, 1e-4, 10.0, "rad/s",
                                  "v_s of the tanh (0.02 rad/s ≈ 1.1 °/s)")

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def enabled(self) -> bool:
        return any(c > 0.0 for c in self.coulomb) or any(v > 0.0 for v in self.viscous)


@dataclass(frozen=True, slots=True)
class BacklashParams:
    """Gear play: full width of the transmission's dead band per joint."""

    width: tuple[float, float] = param((0.0, 0.0), 0.0, math.radians(10.0), "rad",
                                       "full width b of the dead band per joint (MX-106: "
                                       "MX106_BACKLASH)")

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def enabled(self) -> bool:
        return any(w > 0.0 for w in self.width)


# Packed layout of JointEffects.to_array() (appended after a plant's other parameters).
E_FC, E_FV, E_VS, E_BL = 0, 2, 4, 6
N_EFFECTS = 8


@dataclass(frozen=True, slots=True)
class JointEffects:
    """The optional non-idealities of the exoskeleton's joints (all off by default).

    Friction acts where the gear is: at the joint of a rigid plant, on the motor side of a
    flexible (SEA or geared) one. Backlash needs the flexible model (see module docstring).
    """

    friction: FrictionParams = param(factory=FrictionParams, doc="joint friction (off)")
    backlash: BacklashParams = param(factory=BacklashParams, doc="gear backlash (off)")

    def __post_init__(self) -> None:
        check_fields(self)

    def to_array(self) -> np.ndarray:
        f = self.friction
        vs = f.velocity_scale
        return np.array([*f.coulomb, *f.viscous, vs, vs, *self.backlash.width],
                        dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Delays:
    """Loop delays in whole control periods (see module docstring)."""

    sensing: int = param(0, 0, 1000, "periods",
                         "the controller sees the measurement of k − sensing")
    actuation: int = param(0, 0, 1000, "periods",
                           "the command of k is applied over period k + actuation")

    def __post_init__(self) -> None:
        check_fields(self)


# --- the compiled plant bundle ----------------------------------------------------------------


class InputSignal(Protocol):
    """A plant's own time-varying input (e.g. a virtual user's intention), sampled before the
    loop on the RK4 stage grid like the disturbance."""

    @property
    def width(self) -> int: ...  # columns

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...  # (N,) → (N, width)


@dataclass(frozen=True, slots=True, eq=False)
class CompiledPlant:
    """Everything the simulator needs to integrate a plant other than the default rigid one.

    ``deriv`` has ``PLANT_DERIV_SIG`` and reads ``params``; ``output`` (``PLANT_OUTPUT_SIG``)
    gives the interaction torque the controller's aux[AUX_FORCE:+2] receives, or is None;
    ``inputs`` is sampled on the RK4 stage grid and handed to ``deriv`` in u[U_INPUT:];
    ``motor_offset`` is the index of θ1 in x (θ̇1 at motor_offset + 2) when the plant has a
    motor encoder; ``energy`` (x → J) is the total mechanical energy, for tests and tools.
    """

    name: str
    deriv: Any
    params: np.ndarray
    state_names: tuple[str, ...]
    output: Any = None
    inputs: InputSignal | None = None
    motor_offset: int | None = None
    energy: Callable[[np.ndarray], float] | None = None

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    def derivative(self, t: float, x: np.ndarray, tau: np.ndarray,
                   disturbance: np.ndarray | None = None,
                   inputs: np.ndarray | None = None) -> np.ndarray:
        """ẋ from Python (tests, tools): the same compiled deriv the simulator runs."""
        n_in = 0 if self.inputs is None else self.inputs.width
        extra = np.zeros(n_in) if inputs is None else inputs
        dx = np.empty(self.n_state)
        self.deriv(float(t), np.ascontiguousarray(x, dtype=np.float64),
                   plant_input(tau, disturbance, extra), self.params, dx)
        return dx

    def interaction(self, t: float, x: np.ndarray) -> np.ndarray:
        """The interaction torque of state x [N·m] (zeros for a plant without a user)."""
        y = np.zeros(2)
        if self.output is not None:
            self.output(float(t), np.ascontiguousarray(x, dtype=np.float64), self.params, y)
        return y


# --- compiled maths ---------------------------------------------------------------------------

_f8 = types.float64
_arr = types.float64[::1]


@nb.njit(_f8(_f8, _f8, _f8, _f8), **KERNEL_OPTIONS)
def friction_torque(v: float, coulomb: float, viscous: float, scale: float) -> float:
    """τ_f(v) = F_c tanh(v / v_s) + F_v v [N·m]; it opposes v, τ_f·v ≥ 0."""
    return coulomb * math.tanh(v / scale) + viscous * v


@nb.njit(_f8(_f8, _f8), **KERNEL_OPTIONS)
def dead_zone(delta: float, half_width: float) -> float:
    """dz(δ): 0 inside ±half_width, δ ∓ half_width outside (continuous, slope 0 or 1)."""
    if delta > half_width:
        return delta - half_width
    if delta < -half_width:
        return delta + half_width
    return 0.0


@nb.njit(PLANT_DERIV_SIG, **KERNEL_OPTIONS)
def rigid_effects_deriv(t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                        dx: np.ndarray) -> None:
    """Rigid two-link plant with joint friction: M q̈ + C q̇ + g + B q̇ + τ_f(q̇) = τ + d.

    ``p`` = [TwoLinkParams (N_PARAMS) | JointEffects (N_EFFECTS)].
    """
    e = N_PARAMS
    f1 = friction_torque(x[2], p[e + E_FC], p[e + E_FV], p[e + E_VS])
    f2 = friction_torque(x[3], p[e + E_FC + 1], p[e + E_FV + 1], p[e + E_VS + 1])
    a1, a2 = acceleration(x[0], x[1], x[2], x[3], u[U_JOINT] - f1, u[U_JOINT + 1] - f2, p)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = a1
    dx[3] = a2


@nb.njit(PLANT_OUTPUT_SIG, **KERNEL_OPTIONS)
def no_output(t: float, x: np.ndarray, p: np.ndarray, y: np.ndarray) -> None:
    """The output of a plant without a user: no interaction torque."""
    y[0] = 0.0
    y[1] = 0.0


# --- Python API -------------------------------------------------------------------------------


def rigid_plant(params: TwoLinkParams, effects: JointEffects | None = None) -> CompiledPlant:
    """The rigid two-link plant with joint friction (``effects``; backlash is refused)."""
    eff = JointEffects() if effects is None else effects
    if eff.backlash.enabled:
        raise ConfigError("backlash", "backlash needs the motor as its own body: use the "
                                      "flexible-joint model, exocore.models.sea.geared_plant")
    p = np.concatenate([params.to_array(), eff.to_array()])

    def energy(x: np.ndarray) -> float:
        k, v = link_energy(x[0:2], x[2:4], params)
        return k + v

    return CompiledPlant("rigid+effects", rigid_effects_deriv, p,
                         ("q1", "q2", "qd1", "qd2"), energy=energy)


__all__ = [
    "E_BL", "E_FC", "E_FV", "E_VS", "MX106_BACKLASH", "N_EFFECTS", "N_STATE",
    "PLANT_OUTPUT_SIG", "U_ACTUATOR", "U_DISTURBANCE", "U_INPUT", "U_JOINT", "BacklashParams",
    "CompiledPlant", "Delays", "FrictionParams", "InputSignal", "JointEffects", "dead_zone",
    "friction_torque", "no_output", "plant_input", "rigid_effects_deriv", "rigid_plant",
]
