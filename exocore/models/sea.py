"""Series elastic actuators: the flexible-joint model of paper 001 §6.2 (Spong 1987).

Each joint is a motor (harmonic drive FHA-14C-100, its rotor inertia and losses reflected
through the gear to the joint side) driving the link through a torsional spring:

    link:   M(q) q̈ + C(q, q̇) q̇ + g(q) + B_l q̇ = τ_s + d
    motor:  B θ̈ + D_m θ̇ + τ_f(θ̇) + τ_s = u
    spring: τ_s = K dz(θ − q) + c(θ − q) D_s (θ̇ − q̇)

per joint, with q the link angles, θ the motor angles (both at the joint side of the gear),
B = diag(B1, B2) the reflected motor inertia, D_m its viscous loss, τ_f the optional gear
friction and dz the optional backlash dead zone of :mod:`exocore.models.joint_effects`
(dz(δ) = δ without backlash), K = diag(K1, K2) the springs, D_s an optional viscous element
parallel to the spring — acting in contact only, c = 1 without backlash and
c = min(1, |dz|/CONTACT_RAMP) with it, so nothing couples motor and link inside the play and
the force stays continuous at impact —, d the external disturbance (paper 001's τ_h acts on
the link), and B_l = diag(b1, b2) the link damping of
:class:`~exocore.models.two_link.TwoLinkParams`. The link's own ``Jr`` should stay 0 here:
the actuator's inertia is B, on the motor side.

State layout x = [q1, q2, q̇1, q̇2, θ1, θ2, θ̇1, θ̇2]: the link first, so the simulator's
measurement (x[0:2], x[2:4]) reads the link encoders unchanged; ``measure="motor"`` in
:class:`~exocore.simulator.SensorConfig` reads the motor encoders x[4:6], x[6:8] instead
(the device has both: one AMT20 on the motor shaft, one on the link, §2).

Energy (conserved when every damping and friction is zero and u = d = 0, tested):

    E = ½ q̇ᵀ M(q) q̇ + V(q) + ½ Σ Bᵢ θ̇ᵢ² + ½ Σ Kᵢ dz(θᵢ − qᵢ)²

**The stiffness unit.** §6.2 gives "10 Nm/grad" (hip) and "30 Nm/grad" (knee). We read
"grad" as the degree (Spanish *grado*, German *Grad*; the authors write in that tradition),
so K_hip = 10·180/π = 573 N·m/rad and K_knee = 1719 N·m/rad:

* per radian (10 and 30 N·m/rad) is implausible: the FHA-14C's 20 N·m would wind the hip
  spring 115° — beyond the joint's range — and with gait torques of a few N·m the motor
  would run tens of degrees ahead of the link, whereas Fig. 18 shows the knee's motor "close
  to" its link and Fig. 17 only a "noticeable" offset at the hip;
* the degree reading gives deflections of a fraction of a degree to ~1° at gait torques:
  visible on the hip plot, nearly invisible at the knee, as the text describes; and 573 /
  1719 N·m/rad are typical SEA stiffnesses for lower-limb exoskeleton joints (10²–10³
  N·m/rad), stiff enough for position control yet compliant;
* the gradian (gon) would give 637 / 1910 N·m/rad — only 10 % more, but it is a surveying
  unit nobody uses for spring rates.

**Motor parameters.** The paper gives neither B nor D_m. The reflected rotor inertia of a
100:1 harmonic drive is N²·J_rotor, of the order of 0.1 kg·m² for the FHA-14C class: we take
B = 0.1 kg·m². D_m = 3 N·m·s/rad is of the order of the back-EMF damping Kt²/R of a
voltage-driven FHA-14C-100 (Kt ≈ 2.9 N·m/A at the output for the 24 V winding, R of a few
ohms) plus gear losses. Both are documented assumptions; set them from a datasheet or an
identification when known. D_m matters: a controller on the *link* encoders is
non-collocated, and for one joint with link inertia J, PD gains (k_p, k_d) and no other
damping, Routh–Hurwitz on

    B J s⁴ + D_m J s³ + K (B + J) s² + K (D_m + k_d) s + K k_p = 0

needs D_m J > B k_d (and one more inequality): with D_m = 0.5 paper 001's PD (k_d = 5 at the
hip) limit-cycles at the torque limit, with D_m = 3 it is stable (tested). The coupled
motor–link mode is at √(K (1/B + 1/J)) ≈ 90 rad/s (hip) to ≈ 180 rad/s (knee): ωh ≤ 0.2 at
1 kHz, inside RK4's stability region; RK4 dissipates such a mode's energy at the relative
rate ≈ (ωh)⁶/72 per step, which is what an energy check at 1 kHz sees when the spring mode
is strongly excited (tested: the drift shrinks as h⁵).

Measured with the session's patient model (75 kg, 1.75 m) on the gait routine (A = 0.6),
paper 001's PD gives RMS motor–link deflections of ≈ 0.8° at the hip and ≈ 0.1° at the knee:
visible at the hip, nearly invisible at the knee, which is what §6.2 and Figs. 17–18 report.

A geared joint with play (the MX-106 of paper 000's ankle) is the same model with the gear's
high torsional stiffness and a backlash: :meth:`SeaParams.geared`, :func:`geared_plant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from exocore.config import check_fields, param
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.joint_effects import (
    E_BL,
    E_FC,
    E_FV,
    E_VS,
    MX106_BACKLASH,
    N_EFFECTS,
    U_ACTUATOR,
    U_DISTURBANCE,
    BacklashParams,
    CompiledPlant,
    JointEffects,
    dead_zone,
    friction_torque,
)
from exocore.models.two_link import (
    N_PARAMS,
    PLANT_DERIV_SIG,
    TwoLinkParams,
    acceleration,
    gravity_vector,
)
from exocore.models.two_link import energy as link_energy

#: Paper 001 §6.2, in its own unit (N·m per degree, see the module docstring).
PAPER_STIFFNESS_PER_DEGREE = (10.0, 30.0)  # [N·m/°] hip, knee
PAPER_STIFFNESS = (PAPER_STIFFNESS_PER_DEGREE[0] * 180.0 / math.pi,
                   PAPER_STIFFNESS_PER_DEGREE[1] * 180.0 / math.pi)  # [N·m/rad]

#: Packed layout of SeaParams.to_array() (after the link's N_PARAMS).
S_K, S_B, S_DM, S_DS = 0, 2, 4, 6
N_SEA = 8
#: Offsets in a SEA plant's packed parameters: [link | SEA | effects].
SEA_OFFSET = N_PARAMS
EFFECTS_OFFSET = N_PARAMS + N_SEA
N_SEA_PLANT_PARAMS = N_PARAMS + N_SEA + N_EFFECTS
MOTOR_OFFSET = 4  # θ1 is x[4]
#: [rad] penetration over which the spring damping D_s ramps in at a backlash contact.
CONTACT_RAMP = 1e-4
N_SEA_STATE = 8
STATE_NAMES = ("q1", "q2", "qd1", "qd2", "theta1", "theta2", "thetad1", "thetad2")


@dataclass(frozen=True, slots=True)
class SeaParams:
    """Spring and motor of each joint's series elastic actuator (joint side of the gear)."""

    stiffness: tuple[float, float] = param(PAPER_STIFFNESS, 1.0, 1e6, "N·m/rad",
                                           "spring stiffness K per joint (paper 001 §6.2)")
    motor_inertia: tuple[float, float] = param((0.1, 0.1), 1e-4, 10.0, "kg·m²",
                                               "reflected motor inertia B (assumed)")
    motor_damping: tuple[float, float] = param((3.0, 3.0), 0.0, 100.0, "N·m·s/rad",
                                               "motor damping D_m (assumed)")
    spring_damping: tuple[float, float] = param((0.0, 0.0), 0.0, 100.0, "N·m·s/rad",
                                                "damping D_s parallel to the spring")

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_paper_units(cls, stiffness_per_degree: tuple[float, float],
                         **kwargs: tuple[float, float]) -> SeaParams:
        """Stiffness in the paper's N·m/° (§6.2's "Nm/grad")."""
        k = tuple(s * 180.0 / math.pi for s in stiffness_per_degree)
        return cls(stiffness=(k[0], k[1]), **kwargs)

    @classmethod
    def geared(cls, stiffness: tuple[float, float] = (3000.0, 3000.0),
               motor_inertia: tuple[float, float] = (0.05, 0.05),
               motor_damping: tuple[float, float] = (0.2, 0.2),
               spring_damping: tuple[float, float] = (0.5, 0.5)) -> SeaParams:
        """A nominally rigid geared joint: the gear's torsional stiffness and a little
        structural damping (order-of-magnitude defaults for a small servo gear train)."""
        return cls(stiffness, motor_inertia, motor_damping, spring_damping)

    def to_array(self) -> np.ndarray:
        """Packed float64 array in the ``S_*`` layout: [K, B, D_m, D_s] (two each)."""
        return np.array([*self.stiffness, *self.motor_inertia, *self.motor_damping,
                         *self.spring_damping], dtype=np.float64)


def plant_array(link: TwoLinkParams, sea: SeaParams,
                effects: JointEffects | None = None) -> np.ndarray:
    """[link (N_PARAMS) | SEA (N_SEA) | effects (N_EFFECTS)], what :func:`sea_deriv` reads."""
    eff = JointEffects() if effects is None else effects
    return np.concatenate([link.to_array(), sea.to_array(), eff.to_array()])


# --- compiled maths ---------------------------------------------------------------------------


@nb.njit(nb.types.UniTuple(nb.types.float64, 2)(nb.types.float64[::1], nb.types.int64,
                                                nb.types.int64, nb.types.float64[::1]),
         **KERNEL_OPTIONS)
def spring_torques(x: np.ndarray, link_off: int, motor_off: int,
                   p: np.ndarray) -> tuple[float, float]:
    """τ_s per joint for link states at x[link_off:] and motor states at x[motor_off:]."""
    s, e = SEA_OFFSET, EFFECTS_OFFSET
    b1, b2 = p[e + E_BL], p[e + E_BL + 1]
    d1 = dead_zone(x[motor_off] - x[link_off], 0.5 * b1)
    d2 = dead_zone(x[motor_off + 1] - x[link_off + 1], 0.5 * b2)
    # D_s acts in contact only: inside the play nothing touches. It is ramped in over the
    # first CONTACT_RAMP of penetration so the force stays continuous (no impulse at impact).
    c1 = 1.0 if b1 == 0.0 else min(1.0, abs(d1) / CONTACT_RAMP)
    c2 = 1.0 if b2 == 0.0 else min(1.0, abs(d2) / CONTACT_RAMP)
    t1 = p[s + S_K] * d1 + c1 * p[s + S_DS] * (x[motor_off + 2] - x[link_off + 2])
    t2 = p[s + S_K + 1] * d2 + c2 * p[s + S_DS + 1] * (x[motor_off + 3] - x[link_off + 3])
    return t1, t2


@nb.njit(nb.types.void(nb.types.float64[::1], nb.types.int64, nb.types.float64,
                       nb.types.float64, nb.types.float64, nb.types.float64,
                       nb.types.float64[::1], nb.types.float64[::1]), **KERNEL_OPTIONS)
def motor_accelerations(x: np.ndarray, motor_off: int, ts1: float, ts2: float, u1: float,
                        u2: float, p: np.ndarray, dx: np.ndarray) -> None:
    """Writes θ̇ and θ̈ = (u − D_m θ̇ − τ_f(θ̇) − τ_s) / B into dx[motor_off:motor_off+4]."""
    s, e = SEA_OFFSET, EFFECTS_OFFSET
    for j in range(2):
        v = x[motor_off + 2 + j]
        ts = ts1 if j == 0 else ts2
        uj = u1 if j == 0 else u2
        f = friction_torque(v, p[e + E_FC + j], p[e + E_FV + j], p[e + E_VS + j])
        dx[motor_off + j] = v
        dx[motor_off + 2 + j] = (uj - p[s + S_DM + j] * v - f - ts) / p[s + S_B + j]


@nb.njit(PLANT_DERIV_SIG, **KERNEL_OPTIONS)
def sea_deriv(t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    """ẋ of the flexible-joint plant; the motor gets τ = u[U_ACTUATOR:], the link d."""
    ts1, ts2 = spring_torques(x, 0, MOTOR_OFFSET, p)
    a1, a2 = acceleration(x[0], x[1], x[2], x[3], ts1 + u[U_DISTURBANCE],
                          ts2 + u[U_DISTURBANCE + 1], p)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = a1
    dx[3] = a2
    motor_accelerations(x, MOTOR_OFFSET, ts1, ts2, u[U_ACTUATOR], u[U_ACTUATOR + 1], p, dx)


# --- Python API -------------------------------------------------------------------------------


def _spring_potential(delta: np.ndarray, sea: SeaParams, effects: JointEffects) -> float:
    half = 0.5 * np.asarray(effects.backlash.width)
    dz = np.sign(delta) * np.maximum(np.abs(delta) - half, 0.0)
    return float(0.5 * np.sum(np.asarray(sea.stiffness) * dz * dz))


def energy(x: np.ndarray, link: TwoLinkParams, sea: SeaParams,
           effects: JointEffects | None = None) -> float:
    """Total mechanical energy [J]: link kinetic + gravity + motor kinetic + spring."""
    eff = JointEffects() if effects is None else effects
    x = np.asarray(x, dtype=float)
    k, v = link_energy(x[0:2], x[2:4], link)
    motor = 0.5 * float(np.sum(np.asarray(sea.motor_inertia) * x[6:8] ** 2))
    return k + v + motor + _spring_potential(x[4:6] - x[0:2], sea, eff)


def deflection(x: np.ndarray) -> np.ndarray:
    """θ − q [rad] for a state or a record of states (..., 8)."""
    x = np.asarray(x, dtype=float)
    return x[..., 4:6] - x[..., 0:2]


def equilibrium_state(link: TwoLinkParams, sea: SeaParams, q: np.ndarray,
                      effects: JointEffects | None = None) -> np.ndarray:
    """The resting state at link pose q: springs wound to hold gravity, K dz(θ − q) = g(q).

    With backlash the motor sits on the loaded flank, δ = g/K + sign(g)·b/2.
    """
    eff = JointEffects() if effects is None else effects
    q = np.asarray(q, dtype=float)
    g = gravity_vector(q, link)
    half = 0.5 * np.asarray(eff.backlash.width)
    delta = g / np.asarray(sea.stiffness) + np.sign(g) * half
    return np.concatenate([q, np.zeros(2), q + delta, np.zeros(2)])


def sea_plant(link: TwoLinkParams, sea: SeaParams | None = None,
              effects: JointEffects | None = None) -> CompiledPlant:
    """The flexible-joint plant for :func:`exocore.simulator.simulate` (motor encoder at 4)."""
    s = SeaParams() if sea is None else sea
    eff = JointEffects() if effects is None else effects
    return CompiledPlant("sea", sea_deriv, plant_array(link, s, eff), STATE_NAMES,
                         motor_offset=MOTOR_OFFSET,
                         energy=lambda x: energy(x, link, s, eff))


def geared_plant(link: TwoLinkParams, backlash: tuple[float, float] = (MX106_BACKLASH,
                                                                       MX106_BACKLASH),
                 gear: SeaParams | None = None,
                 effects: JointEffects | None = None) -> CompiledPlant:
    """A nominally rigid geared joint with play: stiff gear spring + backlash dead band."""
    eff = JointEffects() if effects is None else effects
    eff = JointEffects(friction=eff.friction, backlash=BacklashParams(width=backlash))
    return sea_plant(link, SeaParams.geared() if gear is None else gear, eff)


__all__ = [
    "MOTOR_OFFSET", "N_SEA", "N_SEA_PLANT_PARAMS", "PAPER_STIFFNESS",
    "PAPER_STIFFNESS_PER_DEGREE", "STATE_NAMES", "SeaParams", "deflection", "energy",
    "equilibrium_state", "geared_plant", "motor_accelerations", "plant_array", "sea_deriv",
    "sea_plant", "spring_torques",
]
