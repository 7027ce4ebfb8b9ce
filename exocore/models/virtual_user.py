"""A virtual user: the human leg as its own two-link system, strapped to the exoskeleton.

Paper 002 §2 couples a virtual human model to the exoskeleton with the joints aligned and
measures the interaction force at contact regions on the thigh and the shank (anterior and
posterior pads, Fig. 7). We do the same in the sagittal plane:

* the exoskeleton: its own links only (no leg lumped in), :func:`split_gait` /
  :func:`split_knee_ankle` — the same parts :mod:`exocore.models.patient` lumps, split
  again, so exoskeleton + user add up exactly to the session's lumped model when the cuffs
  are rigid (tested);
* the user: the patient's segments from de Leva (1996), as a second
  :class:`~exocore.models.two_link.TwoLinkParams` chain whose first joint coincides with the
  exoskeleton's (both hang from the same pelvis, or thigh for the seated knee–ankle device;
  the devices' link adjustments are set to the patient's segment lengths);
* the coupling: two **Cartesian cuffs**, one on each link ("proximal": thigh or calf cuff;
  "distal": shank cuff or foot strap), each a linear, isotropic spring–damper in the
  sagittal plane between the point at ``position`` along the exoskeleton link's axis and the
  point at the same distance along the human segment's axis:

      F_c = k_c (p_h − p_e) + c_c (ṗ_h − ṗ_e)                    (force on the exoskeleton)
      τ_int = Σ_c J_{c,e}(q_e)ᵀ F_c,   τ_{int,h} = −Σ_c J_{c,h}(q_h)ᵀ F_c

  τ_int is the interaction torque, human on exoskeleton, per exoskeleton joint — what the
  controller's aux[AUX_FORCE:+2] receives (paper 002's measured interaction force, mapped
  to the joints) — and −∂V_c/∂q_e of the cuff potential V_c = ½ Σ k_c |p_h − p_e|² (tested).

Why Cartesian cuffs and not joint-space springs: straps act on segments, not on joints. A
shank cuff loads the hip as well as the knee (its Jacobian has both columns), and a length
or axis mismatch between the device and the leg (what paper 001's extension mechanism
adjusts away) shows up as the parasitic forces it causes. For aligned joints and small
relative motion the cuffs reduce to a joint-space stiffness Σ k_c J_cᵀ J_c, so nothing of
the simpler model is lost. Isotropic stiffness is a simplification (a strap is stiffer
across the limb than along it); defaults k = 5 kN/m, c = 100 N·s/m per cuff are of the
order reported for strapped cuffs over soft tissue (assumed, not from the papers).

The user's own muscle torque models its behaviour:

    τ_m = s·g_h(q_h) + K_h (r − q_h) + D_h (ṙ − q̇_h) + τ_ff

with s the ``gravity_support`` (the fraction of its own limb weight the user carries: 1 for
a user with muscle tone, 0 for a paralysed limb hanging in the cuffs) and, per behaviour,

* :class:`Follow` — passive: K_h = D_h = 0, τ_ff = 0;
* :class:`Resist` — an impedance holding its pose r (its start pose unless given), ṙ = 0:
  the user opposes being moved;
* :class:`Intention` — the user moves on its own: a PD of its muscles to a second
  trajectory r(t), ṙ(t) (any object with ``evaluate(t) → (N, ≥4)`` in the routine layout,
  e.g. a :class:`~exocore.routines.gait.GaitTrajectory` with another phase, or samples in a
  :class:`SampledTrajectory`);
* :class:`Spasm` — torque pulses τ_ff(t) (a :class:`~exocore.disturbances.SpasmPulses`),
  otherwise passive.

r, ṙ and τ_ff are sampled before the loop on the RK4 stage grid, as the disturbance is, and
reach the deriv in u[U_INPUT:U_INPUT+6] = [r1, r2, ṙ1, ṙ2, τ_ff1, τ_ff2].

State x = [q_e1, q_e2, q̇_e1, q̇_e2, (θ1, θ2, θ̇1, θ̇2 with a SEA,) q_h1, q_h2, q̇_h1, q̇_h2]:
the exoskeleton first, so the simulator's measurement reads the exoskeleton's encoders.
The mass matrix is block-diagonal, diag(M_e(q_e), [B,] M_h(q_h)): the bodies interact only
through the cuffs, which are forces, not constraints. Energy with every damping zero and a
passive user (conserved, tested):

    E = T_e + V_e + [½ θ̇ᵀ B θ̇ + ½ Σ K dz²] + T_h + (1 − s) V_h + ½ Σ_c k_c |p_h − p_e|²

(the muscles' s·g_h is the gradient of s·V_h, so it only rescales the user's potential).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np
from numba import types

from exocore.anthropometry import BodyMeasurements, lower_limb
from exocore.config import check_fields, param
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.joint_effects import (
    E_FC,
    E_FV,
    E_VS,
    N_EFFECTS,
    PLANT_OUTPUT_SIG,
    U_ACTUATOR,
    U_DISTURBANCE,
    U_INPUT,
    U_JOINT,
    CompiledPlant,
    JointEffects,
    friction_torque,
)
from exocore.models.patient import FOOT_COM_FRACTION_OF_FOOT_LENGTH, LumpedMass, combine
from exocore.models.sea import (
    MOTOR_OFFSET,
    N_SEA,
    SeaParams,
    motor_accelerations,
    spring_torques,
)
from exocore.models.sea import energy as sea_energy
from exocore.models.two_link import (
    N_PARAMS,
    P_BASE,
    P_L1,
    PLANT_DERIV_SIG,
    TwoLinkParams,
    acceleration,
    gravity_entries,
    gravity_vector,
    mass_matrix,
)
from exocore.models.two_link import energy as link_energy
from exocore.validation import ConfigError, check_pair, check_range

# --- packed layout --------------------------------------------------------------------------
# [exo link | SEA (zeros when rigid) | effects | human leg | cuffs | muscles | flags]
SEA_OFF = N_PARAMS
EFF_OFF = N_PARAMS + N_SEA
HUMAN_OFF = EFF_OFF + N_EFFECTS
CUFF_OFF = HUMAN_OFF + N_PARAMS
C_POS, C_K, C_C = 0, 2, 4  # (proximal, distal) position [m], stiffness [N/m], damping [N·s/m]
N_CUFF = 6
MUSCLE_OFF = CUFF_OFF + N_CUFF
M_KP, M_KD, M_SUPPORT = 0, 2, 4
N_MUSCLE = 5
FLAG_OFF = MUSCLE_OFF + N_MUSCLE
F_SEA = 0  # 1.0: the exoskeleton has series elastic actuators
N_COUPLED_PARAMS = FLAG_OFF + 1
N_USER_INPUT = 6  # [r1, r2, ṙ1, ṙ2, τ_ff1, τ_ff2]

RIGID_STATE_NAMES = ("q1", "q2", "qd1", "qd2", "qh1", "qh2", "qhd1", "qhd2")
SEA_STATE_NAMES = ("q1", "q2", "qd1", "qd2", "theta1", "theta2", "thetad1", "thetad2",
                   "qh1", "qh2", "qhd1", "qhd2")


@dataclass(frozen=True, slots=True)
class CuffParams:
    """The two cuffs: proximal (thigh / calf) and distal (shank / foot), see module doc."""

    proximal_position: float = param(0.20, 0.0, 1.5, "m", "proximal cuff, from joint 1 "
                                                          "along link 1")
    distal_position: float = param(0.20, 0.0, 1.5, "m", "distal cuff, from joint 2 along "
                                                      "link 2")
    stiffness: tuple[float, float] = param((5000.0, 5000.0), 0.0, 1e6, "N/m",
                                           "cuff stiffness (proximal, distal)")
    damping: tuple[float, float] = param((100.0, 100.0), 0.0, 1e4, "N·s/m",
                                         "cuff damping (proximal, distal)")

    def __post_init__(self) -> None:
        check_fields(self)

    def to_array(self) -> np.ndarray:
        return np.array([self.proximal_position, self.distal_position, *self.stiffness,
                         *self.damping], dtype=np.float64)


def _check_support(value: float) -> None:
    check_range("gravity_support", value, 0.0, 1.0, "")


@dataclass(frozen=True, slots=True)
class Follow:
    """Passive user: no muscle torque beyond carrying ``gravity_support`` of its weight."""

    gravity_support: float = 1.0  # [-] 1: carries its own limb, 0: paralysed

    def __post_init__(self) -> None:
        _check_support(self.gravity_support)


@dataclass(frozen=True, slots=True)
class Resist:
    """The user holds its pose with an impedance (stiffness, damping), opposing motion."""

    stiffness: tuple[float, float] = (40.0, 20.0)  # [N·m/rad] K_h
    damping: tuple[float, float] = (2.0, 1.0)  # [N·m·s/rad] D_h
    pose: tuple[float, float] | None = None  # [rad] held pose, model coordinates; None: start
    gravity_support: float = 1.0

    def __post_init__(self) -> None:
        check_pair("stiffness", self.stiffness, 0.0, 2000.0, "N·m/rad")
        check_pair("damping", self.damping, 0.0, 200.0, "N·m·s/rad")
        if self.pose is not None:
            check_pair("pose", self.pose, -math.pi, math.pi, "rad")
        _check_support(self.gravity_support)


@dataclass(frozen=True, slots=True)
class Intention:
    """The user moves on its own: its muscles track ``reference`` with a PD.

    ``reference.evaluate(t)`` → (N, ≥4) [q1, q2, q̇1, q̇2, …] in model coordinates.
    """

    reference: Any
    stiffness: tuple[float, float] = (80.0, 40.0)  # [N·m/rad] K_h
    damping: tuple[float, float] = (8.0, 4.0)  # [N·m·s/rad] D_h
    gravity_support: float = 1.0

    def __post_init__(self) -> None:
        if not callable(getattr(self.reference, "evaluate", None)):
            raise ConfigError("reference", "an intention reference needs evaluate(t) → (N, ≥4)")
        check_pair("stiffness", self.stiffness, 0.0, 2000.0, "N·m/rad")
        check_pair("damping", self.damping, 0.0, 200.0, "N·m·s/rad")
        _check_support(self.gravity_support)


@dataclass(frozen=True, slots=True)
class Spasm:
    """Involuntary torque pulses of the user's muscles; ``pulses.evaluate(t)`` → (N, 2) N·m
    (e.g. :class:`~exocore.disturbances.SpasmPulses`); passive otherwise."""

    pulses: Any
    gravity_support: float = 1.0

    def __post_init__(self) -> None:
        if not callable(getattr(self.pulses, "evaluate", None)):
            raise ConfigError("pulses", "spasm pulses need evaluate(t) → (N, 2)")
        _check_support(self.gravity_support)


@dataclass(frozen=True, slots=True, eq=False)
class SampledTrajectory:
    """An intention given as samples: positions (and optionally velocities) at increasing
    times, linearly interpolated, held at the end values outside [t_0, t_N].

    Without ``velocities`` they are the numerical derivative of the positions (np.gradient).
    """

    times: np.ndarray  # [s] (N,)
    positions: np.ndarray  # [rad] (N, 2) model coordinates
    velocities: np.ndarray | None = None  # [rad/s] (N, 2)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        q = np.asarray(self.positions, dtype=float)
        if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0.0):
            raise ConfigError("times", "times must be ≥ 2 strictly increasing samples")
        if q.shape != (t.size, 2) or not np.all(np.isfinite(q)):
            raise ConfigError("positions", f"positions must be finite, shape ({t.size}, 2), "
                                           f"got {q.shape}")
        v = np.gradient(q, t, axis=0) if self.velocities is None else \
            np.asarray(self.velocities, dtype=float)
        if v.shape != (t.size, 2) or not np.all(np.isfinite(v)):
            raise ConfigError("velocities", f"velocities must be finite, shape ({t.size}, 2)")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", q)
        object.__setattr__(self, "velocities", v)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """(N, 4) [q1, q2, q̇1, q̇2] at t."""
        t = np.asarray(t, dtype=float)
        v = self.velocities
        assert v is not None  # set in __post_init__
        cols = [np.interp(t, self.times, self.positions[:, j]) for j in range(2)]
        cols += [np.interp(t, self.times, v[:, j]) for j in range(2)]
        return np.stack(cols, axis=1)


Behaviour = Follow | Resist | Intention | Spasm
BEHAVIOURS = ("follow", "resist", "intention", "spasm")


def behaviour_name(b: Behaviour) -> str:
    return {Follow: "follow", Resist: "resist", Intention: "intention", Spasm: "spasm"}[type(b)]


def muscle_array(b: Behaviour) -> np.ndarray:
    """[K_h1, K_h2, D_h1, D_h2, s] of a behaviour."""
    if isinstance(b, (Resist, Intention)):
        return np.array([*b.stiffness, *b.damping, b.gravity_support], dtype=np.float64)
    return np.array([0.0, 0.0, 0.0, 0.0, b.gravity_support], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class UserInput:
    """The behaviour's time-varying inputs [r, ṙ, τ_ff] (an :class:`InputSignal`)."""

    behaviour: Behaviour
    start_pose: tuple[float, float]  # [rad]

    @property
    def width(self) -> int:
        return N_USER_INPUT

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.zeros((t.size, N_USER_INPUT))
        b = self.behaviour
        if isinstance(b, Resist):
            out[:, 0:2] = b.pose if b.pose is not None else self.start_pose
        elif isinstance(b, Intention):
            r = np.asarray(b.reference.evaluate(t), dtype=float)
            if r.ndim != 2 or r.shape[0] != t.size or r.shape[1] < 4:
                raise ConfigError("reference", f"an intention reference must return shape "
                                               f"(N, ≥4), got {r.shape}")
            out[:, 0:4] = r[:, 0:4]
        elif isinstance(b, Spasm):
            d = np.asarray(b.pulses.evaluate(t), dtype=float)
            if d.shape != (t.size, 2):
                raise ConfigError("pulses", f"spasm pulses must return shape (N, 2), "
                                            f"got {d.shape}")
            out[:, 4:6] = d
        return out


@dataclass(frozen=True, slots=True)
class VirtualUser:
    """The user's leg, its cuffs and its behaviour."""

    leg: TwoLinkParams
    cuffs: CuffParams = field(default_factory=CuffParams)
    behaviour: Behaviour = field(default_factory=Follow)

    def __post_init__(self) -> None:
        if not isinstance(self.leg, TwoLinkParams):
            raise ConfigError("leg", "leg must be a TwoLinkParams")
        if not isinstance(self.behaviour, (Follow, Resist, Intention, Spasm)):
            raise ConfigError("behaviour", f"behaviour must be one of {', '.join(BEHAVIOURS)}")
        check_range("proximal_position", self.cuffs.proximal_position, 0.0, self.leg.l1, "m")


# --- the exoskeleton's and the user's parts of the session models ---------------------------


def _rod(mass: float, length: float) -> float:
    """Slender-rod inertia about the centre of mass, as :mod:`exocore.models.patient` uses."""
    return mass * length * length / 12.0


def _with_lengths(body: BodyMeasurements, **lengths: float) -> BodyMeasurements:
    """The patient's measurements with the device's fitted segment lengths."""
    return BodyMeasurements(
        body_mass=body.body_mass, height=body.height, sex=body.sex,
        thigh_length=lengths.get("thigh", body.thigh_length),
        shank_length=lengths.get("shank", body.shank_length),
        foot_length=lengths.get("foot", body.foot_length))


def split_gait(body: BodyMeasurements, thigh_length: float, shank_length: float,
               base_pitch: float = gait_hip_knee.STANDING_BASE_PITCH,
               joint_damping: tuple[float, float] = (0.0, 0.0)
               ) -> tuple[TwoLinkParams, TwoLinkParams]:
    """(exoskeleton links alone, the user's leg) of the hip–knee device; the same parts as
    :func:`exocore.models.patient.gait_model`, which lumps them (exo + user = lumped).

    ``joint_damping`` [N·m·s/rad] is the user's passive joint viscosity (hip, knee).
    """
    gait_hip_knee.DEVICE.links[0].check("thigh_length", thigh_length)
    gait_hip_knee.DEVICE.links[1].check("shank_length", shank_length)
    exo = gait_hip_knee.PAPER_PARAMS
    seg = lower_limb(_with_lengths(body, thigh=thigh_length, shank=shank_length))
    thigh, shank, foot = seg["thigh"], seg["shank"], seg["foot"]
    lc2_exo = exo.lc2 * shank_length / gait_hip_knee.PAPER_SHANK_LENGTH
    exo_links = TwoLinkParams(
        m1=exo.m1, m2=exo.m2, l1=thigh_length, lc1=exo.lc1 * thigh_length / exo.l1,
        lc2=lc2_exo, I1=_rod(exo.m1, thigh_length), I2=_rod(exo.m2, shank_length),
        alpha=0.0, base_pitch=base_pitch)
    lower = combine([LumpedMass(shank.mass, shank.com_distance, shank.inertia_com),
                     LumpedMass(foot.mass, shank_length, foot.inertia_com)])
    leg = TwoLinkParams(m1=thigh.mass, m2=lower.mass, l1=thigh_length,
                        lc1=thigh.com_distance, lc2=lower.com, I1=thigh.inertia_com,
                        I2=lower.inertia, alpha=0.0, base_pitch=base_pitch,
                        b1=joint_damping[0], b2=joint_damping[1])
    return exo_links, leg


def split_knee_ankle(body: BodyMeasurements, calf_length: float, foot_length: float,
                     base_pitch: float = knee_ankle.SEATED_BASE_PITCH,
                     joint_damping: tuple[float, float] = (0.0, 0.0)
                     ) -> tuple[TwoLinkParams, TwoLinkParams]:
    """(exoskeleton links alone, the user's shank and foot) of the knee–ankle device; the
    parts :func:`exocore.models.patient.knee_ankle_model` lumps."""
    knee_ankle.DEVICE.links[0].check("calf_length", calf_length)
    knee_ankle.DEVICE.links[1].check("foot_length", foot_length)
    exo = knee_ankle.PAPER_PARAMS
    seg = lower_limb(_with_lengths(body, shank=calf_length, foot=foot_length))
    shank, foot = seg["shank"], seg["foot"]
    exo_links = TwoLinkParams(
        m1=exo.m1, m2=exo.m2, l1=calf_length, lc1=exo.lc1 * calf_length / exo.l1,
        lc2=exo.lc2, I1=_rod(exo.m1, calf_length), I2=_rod(exo.m2, foot_length),
        alpha=exo.alpha, base_pitch=base_pitch)
    leg = TwoLinkParams(m1=shank.mass, m2=foot.mass, l1=calf_length,
                        lc1=shank.com_distance,
                        lc2=FOOT_COM_FRACTION_OF_FOOT_LENGTH * foot_length,
                        I1=shank.inertia_com, I2=foot.inertia_com, alpha=exo.alpha,
                        base_pitch=base_pitch, b1=joint_damping[0], b2=joint_damping[1])
    return exo_links, leg


# --- compiled maths ---------------------------------------------------------------------------

_f8 = types.float64
_arr = types.float64[::1]


@nb.njit(types.UniTuple(_f8, 4)(_arr, types.int64, _arr), **KERNEL_OPTIONS)
def cuff_torques(x: np.ndarray, hx: int, p: np.ndarray) -> tuple[float, float, float, float]:
    """(τ_int1, τ_int2, τ_h1, τ_h2): cuff torques on the exoskeleton (x[0:4]) and on the
    user (x[hx:hx+4]), generalised forces of F_c = k (p_h − p_e) + c (ṗ_h − ṗ_e).

    Link axes point along u(φ) = (sin φ, −cos φ) from their joint (φ from the downward
    vertical), so ∂u/∂φ = (cos φ, sin φ).
    """
    c = CUFF_OFF
    rp, rd = p[c + C_POS], p[c + C_POS + 1]
    kp, kd = p[c + C_K], p[c + C_K + 1]
    cp, cd = p[c + C_C], p[c + C_C + 1]
    # exoskeleton chain
    a1 = x[0] + p[P_BASE]
    a12 = a1 + x[1]
    s1, c1 = math.sin(a1), math.cos(a1)
    s12, c12 = math.sin(a12), math.cos(a12)
    l1 = p[P_L1]
    # human chain
    b1 = x[hx] + p[HUMAN_OFF + P_BASE]
    b12 = b1 + x[hx + 1]
    t1, d1 = math.sin(b1), math.cos(b1)
    t12, d12 = math.sin(b12), math.cos(b12)
    m1 = p[HUMAN_OFF + P_L1]
    qd1, qd2 = x[2], x[3]
    hd1, hd2 = x[hx + 2], x[hx + 3]
    # proximal cuff: p = rp u(φ1), J = [rp u'(φ1), 0]
    fx = kp * rp * (t1 - s1) + cp * rp * (d1 * hd1 - c1 * qd1)
    fy = kp * rp * (-d1 + c1) + cp * rp * (t1 * hd1 - s1 * qd1)
    te1 = rp * (c1 * fx + s1 * fy)
    th1 = -rp * (d1 * fx + t1 * fy)
    # distal cuff: p = l1 u(φ1) + rd u(φ12); J = [l1 u'(φ1) + rd u'(φ12), rd u'(φ12)]
    je1x, je1y = l1 * c1 + rd * c12, l1 * s1 + rd * s12
    je2x, je2y = rd * c12, rd * s12
    jh1x, jh1y = m1 * d1 + rd * d12, m1 * t1 + rd * t12
    jh2x, jh2y = rd * d12, rd * t12
    dpx = (m1 * t1 + rd * t12) - (l1 * s1 + rd * s12)
    dpy = -(m1 * d1 + rd * d12) + (l1 * c1 + rd * c12)
    dvx = (jh1x * hd1 + jh2x * hd2) - (je1x * qd1 + je2x * qd2)
    dvy = (jh1y * hd1 + jh2y * hd2) - (je1y * qd1 + je2y * qd2)
    gx = kd * dpx + cd * dvx
    gy = kd * dpy + cd * dvy
    te1 += je1x * gx + je1y * gy
    te2 = je2x * gx + je2y * gy
    th1 -= jh1x * gx + jh1y * gy
    th2 = -(jh2x * gx + jh2y * gy)
    return te1, te2, th1, th2


@nb.njit(PLANT_DERIV_SIG, **KERNEL_OPTIONS)
def coupled_deriv(t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                  dx: np.ndarray) -> None:
    """ẋ of exoskeleton (rigid or SEA) + cuffs + user; the user's inputs in u[U_INPUT:]."""
    sea = p[FLAG_OFF + F_SEA] != 0.0
    hx = 8 if sea else 4
    te1, te2, th1, th2 = cuff_torques(x, hx, p)
    if sea:
        ts1, ts2 = spring_torques(x, 0, MOTOR_OFFSET, p)
        a1, a2 = acceleration(x[0], x[1], x[2], x[3], ts1 + u[U_DISTURBANCE] + te1,
                              ts2 + u[U_DISTURBANCE + 1] + te2, p)
        motor_accelerations(x, MOTOR_OFFSET, ts1, ts2, u[U_ACTUATOR], u[U_ACTUATOR + 1], p, dx)
    else:
        e = EFF_OFF
        f1 = friction_torque(x[2], p[e + E_FC], p[e + E_FV], p[e + E_VS])
        f2 = friction_torque(x[3], p[e + E_FC + 1], p[e + E_FV + 1], p[e + E_VS + 1])
        a1, a2 = acceleration(x[0], x[1], x[2], x[3], u[U_JOINT] - f1 + te1,
                              u[U_JOINT + 1] - f2 + te2, p)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = a1
    dx[3] = a2
    ph = p[HUMAN_OFF:HUMAN_OFF + N_PARAMS]
    m = MUSCLE_OFF
    q1, q2, v1, v2 = x[hx], x[hx + 1], x[hx + 2], x[hx + 3]
    g1, g2 = gravity_entries(q1, q2, ph)
    s = p[m + M_SUPPORT]
    i = U_INPUT
    m1 = (s * g1 + p[m + M_KP] * (u[i] - q1) + p[m + M_KD] * (u[i + 2] - v1) + u[i + 4])
    m2 = (s * g2 + p[m + M_KP + 1] * (u[i + 1] - q2) + p[m + M_KD + 1] * (u[i + 3] - v2)
          + u[i + 5])
    b1, b2 = acceleration(q1, q2, v1, v2, m1 + th1, m2 + th2, ph)
    dx[hx] = v1
    dx[hx + 1] = v2
    dx[hx + 2] = b1
    dx[hx + 3] = b2


@nb.njit(PLANT_OUTPUT_SIG, **KERNEL_OPTIONS)
def interaction_output(t: float, x: np.ndarray, p: np.ndarray, y: np.ndarray) -> None:
    """The interaction torque, human on exoskeleton, per exoskeleton joint [N·m]."""
    hx = 8 if p[FLAG_OFF + F_SEA] != 0.0 else 4
    te1, te2, _, _ = cuff_torques(x, hx, p)
    y[0] = te1
    y[1] = te2


# --- Python API -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CoupledModel:
    """What a coupled plant is made of (for the Python-side energy and mass matrix)."""

    exo: TwoLinkParams
    user: VirtualUser
    sea: SeaParams | None
    effects: JointEffects

    @property
    def human_offset(self) -> int:
        return 8 if self.sea is not None else 4

    def cuff_points(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cuff points (2 cuffs × (x, y)) [m] on the exoskeleton and on the user."""
        x = np.asarray(x, dtype=float)
        c = self.user.cuffs

        def points(q: np.ndarray, link: TwoLinkParams) -> np.ndarray:
            a1 = q[0] + link.base_pitch
            a12 = a1 + q[1]
            prox = c.proximal_position * np.array([math.sin(a1), -math.cos(a1)])
            dist = link.l1 * np.array([math.sin(a1), -math.cos(a1)]) + \
                c.distal_position * np.array([math.sin(a12), -math.cos(a12)])
            return np.stack([prox, dist])

        h = self.human_offset
        return points(x[0:2], self.exo), points(x[h:h + 2], self.user.leg)

    def cuff_potential(self, x: np.ndarray) -> float:
        """½ Σ k_c |p_h − p_e|² [J]."""
        pe, ph = self.cuff_points(x)
        d2 = np.sum((ph - pe) ** 2, axis=1)
        return float(0.5 * np.dot(np.asarray(self.user.cuffs.stiffness), d2))

    def energy(self, x: np.ndarray) -> float:
        """Total mechanical energy [J] (see module docstring), passive user."""
        x = np.asarray(x, dtype=float)
        h = self.human_offset
        if self.sea is None:
            ke, ve = link_energy(x[0:2], x[2:4], self.exo)
            exo = ke + ve
        else:
            exo = sea_energy(x[0:8], self.exo, self.sea, self.effects)
        kh, vh = link_energy(x[h:h + 2], x[h + 2:h + 4], self.user.leg)
        support = self.user.behaviour.gravity_support
        return exo + kh + (1.0 - support) * vh + self.cuff_potential(x)

    def mass_matrix(self, x: np.ndarray) -> np.ndarray:
        """The coupled system's mass matrix over its velocities (4×4, or 6×6 with a SEA):
        block-diagonal, diag(M_e(q_e), [B,] M_h(q_h))."""
        x = np.asarray(x, dtype=float)
        h = self.human_offset
        blocks = [mass_matrix(x[0:2], self.exo)]
        if self.sea is not None:
            blocks.append(np.diag(self.sea.motor_inertia))
        blocks.append(mass_matrix(x[h:h + 2], self.user.leg))
        n = 2 * len(blocks)
        out = np.zeros((n, n))
        for i, b in enumerate(blocks):
            out[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
        return out


def coupled_array(exo: TwoLinkParams, user: VirtualUser, sea: SeaParams | None = None,
                  effects: JointEffects | None = None) -> np.ndarray:
    """The packed parameters :func:`coupled_deriv` reads (layout at the top of the module)."""
    eff = JointEffects() if effects is None else effects
    sea_block = np.zeros(N_SEA) if sea is None else sea.to_array()
    flags = np.array([1.0 if sea is not None else 0.0])
    return np.concatenate([exo.to_array(), sea_block, eff.to_array(), user.leg.to_array(),
                           user.cuffs.to_array(), muscle_array(user.behaviour), flags])


def coupled_plant(exo: TwoLinkParams, user: VirtualUser, sea: SeaParams | None = None,
                  effects: JointEffects | None = None,
                  start_pose: tuple[float, float] = (0.0, 0.0)
                  ) -> tuple[CompiledPlant, CoupledModel]:
    """The exoskeleton (rigid, or with ``sea``) coupled to ``user``, for
    :func:`exocore.simulator.simulate`; also returns the model for Python-side checks.

    ``start_pose`` is the pose a :class:`Resist` user holds when it names none.
    """
    eff = JointEffects() if effects is None else effects
    if sea is None and eff.backlash.enabled:
        raise ConfigError("backlash", "backlash needs the flexible-joint exoskeleton: pass "
                                      "sea (e.g. SeaParams.geared())")
    if not math.isclose(exo.base_pitch, user.leg.base_pitch, abs_tol=1e-12):
        raise ConfigError("base_pitch", "the user's leg and the exoskeleton hang from the same "
                                        "base: their base_pitch must be equal "
                                        f"({exo.base_pitch:g} vs {user.leg.base_pitch:g} rad)")
    check_range("proximal_position", user.cuffs.proximal_position, 0.0, exo.l1, "m")
    check_pair("start_pose", start_pose, -math.pi, math.pi, "rad")
    model = CoupledModel(exo, user, sea, eff)
    names = RIGID_STATE_NAMES if sea is None else SEA_STATE_NAMES
    plant = CompiledPlant(
        f"{'sea' if sea is not None else 'rigid'}+user:{behaviour_name(user.behaviour)}",
        coupled_deriv, coupled_array(exo, user, sea, eff), names, output=interaction_output,
        inputs=UserInput(user.behaviour, (float(start_pose[0]), float(start_pose[1]))),
        motor_offset=MOTOR_OFFSET if sea is not None else None, energy=model.energy)
    return plant, model


def aligned_state(model: CoupledModel, q: np.ndarray, qd: np.ndarray | None = None
                  ) -> np.ndarray:
    """Exoskeleton and user at the same pose and velocity (cuffs unloaded); with a SEA the
    springs are wound to hold the exoskeleton's own weight."""
    q = np.asarray(q, dtype=float)
    v = np.zeros(2) if qd is None else np.asarray(qd, dtype=float)
    parts = [q, v]
    if model.sea is not None:
        g = gravity_vector(q, model.exo)
        half = 0.5 * np.asarray(model.effects.backlash.width)
        parts += [q + g / np.asarray(model.sea.stiffness) + np.sign(g) * half, v]
    parts += [q, v]
    return np.concatenate(parts)


__all__ = [
    "BEHAVIOURS", "N_COUPLED_PARAMS", "Behaviour", "CoupledModel", "CuffParams", "Follow",
    "Intention", "Resist", "SampledTrajectory", "Spasm", "UserInput", "VirtualUser",
    "aligned_state", "behaviour_name", "coupled_array", "coupled_deriv", "coupled_plant",
    "cuff_torques", "interaction_output", "muscle_array", "split_gait", "split_knee_ankle",
]
