"""Planar two-link serial chain on a pitched base: the dynamics both exoskeletons share.

Both papers model one leg as two revolute links hanging from a base segment (the thigh for
the knee–ankle device of paper 000, the pelvis for the hip–knee device of paper 001):

    M(q) q̈ + C(q, q̇) q̇ + g(q) + B q̇ = τ                                   (000 eq. 1, 001 eq. 1)

Coordinates (the papers' own): ``q1`` is link 1's angle from the base's longitudinal axis,
``q2`` link 2's angle from the extension of link 1's axis, both positive counter-clockwise
when the patient faces +x and gravity points along −y. Link 2's centre of mass lies at the
angle ``alpha`` from its axis (paper 000, Table 3: α = 9.6°; paper 001: α = 0).

Base pitch ``base_pitch`` is the angle of the base's longitudinal axis from the downward
vertical, so the absolute angle of link 1 from the downward vertical is φ1 = q1 + base_pitch.
The papers print g(q) for ``base_pitch = 0`` (thigh along gravity). Seated with the thigh
horizontal, ``base_pitch = π/2`` and a hanging shank (q1 = −π/2) needs no knee torque.

Derivation (Euler–Lagrange, written once here because paper 001's printed M11/M12 swap
l_c1/l_c2 and l_2/l_c2). With r1 = lc1·u(φ1), r2 = l1·u(φ1) + lc2·u(φ1 + q2 + α) and
u(θ) = (sin θ, −cos θ):

    T = ½ (m1 lc1² + I1) q̇1² + ½ I2 (q̇1 + q̇2)² + ½ m2 |ṙ2|²
    |ṙ2|² = l1² q̇1² + lc2² (q̇1 + q̇2)² + 2 l1 lc2 cos(q2 + α) q̇1 (q̇1 + q̇2)
    V = −g [m1 lc1 cos φ1 + m2 (l1 cos φ1 + lc2 cos(φ1 + q2 + α))]

which gives (000 eq. 3; 001 eq. 1 with α = 0 and the typos corrected)

    M11 = I1 + I2 + m1 lc1² + m2 (l1² + lc2² + 2 l1 lc2 cos(q2 + α)) + Jr1
    M12 = M21 = I2 + m2 (lc2² + l1 lc2 cos(q2 + α))
    M22 = I2 + m2 lc2² + Jr2
    h   = −m2 l1 lc2 sin(q2 + α)
    C   = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]]              (Christoffel form: Ṁ − 2C skew)
    g1  = g [(m1 lc1 + m2 l1) sin φ1 + m2 lc2 sin(φ1 + q2 + α)]
    g2  = g m2 lc2 sin(φ1 + q2 + α)

``Jr1``/``Jr2`` are actuator inertias reflected to the joints (zero unless configured) and
B = diag(b1, b2) is viscous joint damping (zero by default, as in both papers).

The maths is written once, as numba-compiled scalar functions over a packed parameter array,
so the compiled simulator and the Python API (and the tests) run the same code.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.validation import check_finite, check_range

# Packed layout of TwoLinkParams.to_array(); the compiled kernels index it by these constants.
P_M1, P_M2, P_L1, P_LC1, P_LC2, P_I1, P_I2, P_ALPHA, P_BASE, P_G = range(10)
P_B1, P_B2, P_JR1, P_JR2 = range(10, 14)
N_PARAMS = 14

#: Plant state layout: x = [q1, q2, q̇1, q̇2].
N_STATE = 4


@dataclass(frozen=True, slots=True)
class TwoLinkParams:
    """Inertial and geometric parameters of one leg (SI)."""

    m1: float  # [kg] mass of link 1
    m2: float  # [kg] mass of link 2
    l1: float  # [m] length of link 1 (joint 1 to joint 2)
    lc1: float  # [m] joint 1 to link 1's centre of mass
    lc2: float  # [m] joint 2 to link 2's centre of mass
    I1: float  # [kg·m²] link 1 inertia about its centre of mass
    I2: float  # [kg·m²] link 2 inertia about its centre of mass
    alpha: float = 0.0  # [rad] angle of link 2's centre of mass from link 2's axis
    base_pitch: float = 0.0  # [rad] base axis from the downward vertical
    g: float = 9.81  # [m/s²]
    b1: float = 0.0  # [N·m·s/rad] viscous damping, joint 1
    b2: float = 0.0  # [N·m·s/rad] viscous damping, joint 2
    Jr1: float = 0.0  # [kg·m²] reflected actuator inertia, joint 1
    Jr2: float = 0.0  # [kg·m²] reflected actuator inertia, joint 2

    def __post_init__(self) -> None:
        for f in fields(self):
            check_finite(f.name, getattr(self, f.name))
        check_range("m1", self.m1, 1e-3, 100.0, "kg")
        check_range("m2", self.m2, 1e-3, 100.0, "kg")
        check_range("l1", self.l1, 0.05, 1.5, "m")
        check_range("lc1", self.lc1, 0.0, self.l1, "m")
        check_range("lc2", self.lc2, 0.0, 1.5, "m")
        check_range("I1", self.I1, 0.0, 10.0, "kg·m²")
        check_range("I2", self.I2, 0.0, 10.0, "kg·m²")
        check_range("alpha", self.alpha, -math.pi, math.pi, "rad")
        check_range("base_pitch", self.base_pitch, -math.pi, math.pi, "rad")
        check_range("g", self.g, 0.0, 20.0, "m/s²")
        check_range("b1", self.b1, 0.0, 100.0, "N·m·s/rad")
        check_range("b2", self.b2, 0.0, 100.0, "N·m·s/rad")
        check_range("Jr1", self.Jr1, 0.0, 10.0, "kg·m²")
        check_range("Jr2", self.Jr2, 0.0, 10.0, "kg·m²")

    def to_array(self) -> np.ndarray:
        """Packed float64 array in the ``P_*`` layout the compiled kernels read."""
        return np.array(
            [
                self.m1, self.m2, self.l1, self.lc1, self.lc2, self.I1, self.I2,
                self.alpha, self.base_pitch, self.g, self.b1, self.b2, self.Jr1, self.Jr2,
            ],
            dtype=np.float64,
        )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TwoLinkParams:
        return cls(**{k: float(v) for k, v in data.items()})

    def with_base_pitch(self, base_pitch: float) -> TwoLinkParams:
        return replace(self, base_pitch=base_pitch)

    def perturbed(self, fraction: float, seed: int) -> tuple[TwoLinkParams, dict[str, int]]:
        """A nominal model whose masses, inertias and centre-of-mass distances differ by ±fraction.

        Paper 001 §5 builds M0, C0, g0 "considering an uncertainty of 20%" without saying in
        which direction. We draw one sign per parameter (m1, m2, lc1, lc2, I1, I2) from a
        generator seeded with ``seed`` and return the signs so the choice is reported with
        the results. Lengths l1 (measured when the device is fitted) and α are left exact.
        """
        check_range("uncertainty", fraction, 0.0, 0.9, "")
        rng = np.random.default_rng(seed)
        names = ("m1", "m2", "lc1", "lc2", "I1", "I2")
        draws = rng.choice([-1, 1], size=len(names))
        signs = {n: int(s) for n, s in zip(names, draws, strict=True)}
        changes: dict[str, float] = {n: getattr(self, n) * (1.0 + signs[n] * fraction)
                                     for n in names}
        # lc1 must stay inside link 1 after perturbation.
        changes["lc1"] = min(changes["lc1"], self.l1)
        return replace(self, **changes), signs


# --- compiled maths -------------------------------------------------------------------------

_f8 = types.float64
_arr = types.float64[::1]


@nb.njit(types.UniTuple(_f8, 3)(_f8, _arr), **KERNEL_OPTIONS)
def mass_entries(q2: float, p: np.ndarray) -> tuple[float, float, float]:
    """(M11, M12, M22) of M(q); M depends on q2 only."""
    m2, l1, lc2 = p[P_M2], p[P_L1], p[P_LC2]
    cq = math.cos(q2 + p[P_ALPHA])
    m22 = p[P_I2] + m2 * lc2 * lc2
    m12 = m22 + m2 * l1 * lc2 * cq
    m11 = (
        p[P_I1] + p[P_I2] + p[P_M1] * p[P_LC1] * p[P_LC1]
        + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * cq) + p[P_JR1]
    )
    return m11, m12, m22 + p[P_JR2]


@nb.njit(types.UniTuple(_f8, 4)(_f8, _f8, _f8, _arr), **KERNEL_OPTIONS)
def coriolis_entries(q2: float, qd1: float, qd2: float, p: np.ndarray) -> tuple[float, ...]:
    """(C11, C12, C21, C22) of the Christoffel-form Coriolis matrix."""
    h = -p[P_M2] * p[P_L1] * p[P_LC2] * math.sin(q2 + p[P_ALPHA])
    return h * qd2, h * (qd1 + qd2), -h * qd1, 0.0


@nb.njit(types.UniTuple(_f8, 2)(_f8, _f8, _arr), **KERNEL_OPTIONS)
def gravity_entries(q1: float, q2: float, p: np.ndarray) -> tuple[float, float]:
    """(g1, g2) of the gravity vector for the base pitch in ``p``."""
    phi1 = q1 + p[P_BASE]
    s12 = math.sin(phi1 + q2 + p[P_ALPHA])
    g2 = p[P_G] * p[P_M2] * p[P_LC2] * s12
    g1 = p[P_G] * (p[P_M1] * p[P_LC1] + p[P_M2] * p[P_L1]) * math.sin(phi1) + g2
    return g1, g2


@nb.njit(types.UniTuple(_f8, 6)(_f8, _f8, _arr), **KERNEL_OPTIONS)
def model_entries(q1: float, q2: float, p: np.ndarray) -> tuple[float, ...]:
    """(M11, M12, M22, h, g1, g2) at q, with C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].

    The same values as :func:`mass_entries`, :func:`coriolis_entries` and
    :func:`gravity_entries` (tested equal), computed from two sin/cos pairs so the compiled
    code needs two ``sincos`` calls: the simulator evaluates this four times per RK4 step.
    """
    m1, m2, l1, lc1, lc2 = p[P_M1], p[P_M2], p[P_L1], p[P_LC1], p[P_LC2]
    beta = q2 + p[P_ALPHA]
    cb, sb = math.cos(beta), math.sin(beta)
    phi1 = q1 + p[P_BASE]
    c1, s1 = math.cos(phi1), math.sin(phi1)
    k = m2 * l1 * lc2
    m22 = p[P_I2] + m2 * lc2 * lc2
    m12 = m22 + k * cb
    m11 = p[P_I1] + m1 * lc1 * lc1 + m22 + m2 * l1 * l1 + 2.0 * k * cb + p[P_JR1]
    g2 = p[P_G] * m2 * lc2 * (s1 * cb + c1 * sb)
    g1 = p[P_G] * (m1 * lc1 + m2 * l1) * s1 + g2
    return m11, m12, m22 + p[P_JR2], -k * sb, g1, g2


@nb.njit(types.UniTuple(_f8, 2)(_f8, _f8, _f8, _f8, _f8, _f8, _arr), **KERNEL_OPTIONS)
def acceleration(
    q1: float, q2: float, qd1: float, qd2: float, tau1: float, tau2: float, p: np.ndarray
) -> tuple[float, float]:
    """q̈ = M⁻¹ (τ − C q̇ − g − B q̇), solved in closed form for the 2×2 case."""
    m11, m12, m22, h, g1, g2 = model_entries(q1, q2, p)
    r1 = tau1 - h * qd2 * qd1 - h * (qd1 + qd2) * qd2 - g1 - p[P_B1] * qd1
    r2 = tau2 + h * qd1 * qd1 - g2 - p[P_B2] * qd2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@nb.njit(types.UniTuple(_f8, 2)(_f8, _f8, _f8, _f8, _f8, _f8, _f8, _f8, _arr), **KERNEL_OPTIONS)
def row_accelerations(
    q1: float, q2: float, qd1: float, qd2: float, qdd1: float, qdd2: float, tau1: float,
    tau2: float, p: np.ndarray
) -> tuple[float, float]:
    """Each joint's q̈ from its own row of M q̈ = τ − C q̇ − g − B q̇, the other joint's
    acceleration given (``qdd1``, ``qdd2``: e.g. an observer's estimates):

        q̈1 = (r1 − M12 q̈2) / M11,    q̈2 = (r2 − M12 q̈1) / M22.

    What a joint's torque does to that joint while the other moves as observed: the
    frozen-reading check's rest stage judges one joint with the other in motion (a foot held
    still while the knee swings), where the full solution :func:`acceleration` would credit
    the knee's own torque to the foot.
    """
    m11, m12, m22, h, g1, g2 = model_entries(q1, q2, p)
    r1 = tau1 - h * qd2 * qd1 - h * (qd1 + qd2) * qd2 - g1 - p[P_B1] * qd1
    r2 = tau2 + h * qd1 * qd1 - g2 - p[P_B2] * qd2
    return (r1 - m12 * qdd2) / m11, (r2 - m12 * qdd1) / m22


@nb.njit(types.UniTuple(_f8, 4)(_f8, _f8, _arr), **KERNEL_OPTIONS)
def row_stiffness(q1: float, q2: float, p: np.ndarray) -> tuple[float, float, float, float]:
    """(∂g1/∂q1, ∂g2/∂q2 [N·m/rad], M11, M22 [kg·m²]) at q: each joint's gravity
    stiffness and inertia with the other joint held, from

        g2 = G m2 lc2 sin(φ1 + q2 + α),   g1 = G (m1 lc1 + m2 l1) sin φ1 + g2,   φ1 = q1 + base.

    Positive stiffness pulls a joint back toward where gravity balances it (a hanging
    limb); zero where the limb is horizontal. What a joint's rest is for the frozen-reading
    check's rest stage: a pendulum of ω² = stiffness / inertia.
    """
    m11, _, m22, _, _, _ = model_entries(q1, q2, p)
    phi1 = q1 + p[P_BASE]
    k2 = p[P_G] * p[P_M2] * p[P_LC2] * math.cos(phi1 + q2 + p[P_ALPHA])
    k1 = p[P_G] * (p[P_M1] * p[P_LC1] + p[P_M2] * p[P_L1]) * math.cos(phi1) + k2
    return k1, k2, m11, m22


#: Signature every plant's state derivative has, so the simulator can take any plant:
#: ``deriv(t, x, u, params, dx_out)`` with x and dx of the plant's state size.
PLANT_DERIV_SIG = types.void(_f8, _arr, _arr, _arr, _arr)


@nb.njit(PLANT_DERIV_SIG, **KERNEL_OPTIONS)
def rigid_deriv(t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    """ẋ = f(t, x, u, p) for x = [q, q̇] and u = joint torque (actuator + disturbance)."""
    a1, a2 = acceleration(x[0], x[1], x[2], x[3], u[0], u[1], p)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = a1
    dx[3] = a2


# --- Python API (thin wrappers over the compiled maths) ---------------------------------------


def _params_array(params: TwoLinkParams | np.ndarray) -> np.ndarray:
    if isinstance(params, TwoLinkParams):
        return params.to_array()
    return np.ascontiguousarray(params, dtype=np.float64)


def mass_matrix(q: np.ndarray, params: TwoLinkParams | np.ndarray) -> np.ndarray:
    """M(q) [kg·m²], 2×2."""
    m11, m12, m22 = mass_entries(float(q[1]), _params_array(params))
    return np.array([[m11, m12], [m12, m22]])


def coriolis_matrix(
    q: np.ndarray, qd: np.ndarray, params: TwoLinkParams | np.ndarray
) -> np.ndarray:
    """C(q, q̇) [N·m·s/rad] in Christoffel form, 2×2."""
    c11, c12, c21, c22 = coriolis_entries(float(q[1]), float(qd[0]), float(qd[1]),
                                          _params_array(params))
    return np.array([[c11, c12], [c21, c22]])


def gravity_vector(q: np.ndarray, params: TwoLinkParams | np.ndarray) -> np.ndarray:
    """g(q) [N·m]."""
    return np.array(gravity_entries(float(q[0]), float(q[1]), _params_array(params)))


def forward_dynamics(
    t: float, x: np.ndarray, u: np.ndarray, params: TwoLinkParams | np.ndarray
) -> np.ndarray:
    """ẋ for x = [q1, q2, q̇1, q̇2] [rad, rad/s] and joint torques u [N·m]."""
    dx = np.empty(N_STATE)
    rigid_deriv(float(t), np.ascontiguousarray(x, dtype=np.float64),
                np.ascontiguousarray(u, dtype=np.float64), _params_array(params), dx)
    return dx


def energy(q: np.ndarray, qd: np.ndarray,
           params: TwoLinkParams | np.ndarray) -> tuple[float, float]:
    """(kinetic, potential) energy [J]; the potential's zero is the base joint's height."""
    p = _params_array(params)
    M = mass_matrix(q, p)
    kinetic = 0.5 * float(qd @ M @ qd)
    phi1 = q[0] + p[P_BASE]
    potential = -p[P_G] * (
        p[P_M1] * p[P_LC1] * math.cos(phi1)
        + p[P_M2] * (p[P_L1] * math.cos(phi1) + p[P_LC2] * math.cos(phi1 + q[1] + p[P_ALPHA]))
    )
    return kinetic, float(potential)
