"""Conventional sliding mode control, SMC (paper 001 §5.1, eq. 22 — a comparison controller).

Paper 001 prints only the surface, "s = q̇ + K q" (22), with K = diag(4) and "the upper bound of
uncertainties β = [3 2 0.5]ᵀ", and says the chattering is suppressed "by the boundary layer
method". The control law and the layer width are not given. We use the textbook robot SMC
(Slotine & Li, *Applied Nonlinear Control*, 1991, §9.3) on the tracking error, with paper
001's own uncertainty bound (6) as the switching gain:

    q̃ = q − q_d,  q̃̇ = q̇ − q̇_d                                   (001 §4.2)
    s   = q̃̇ + K q̃                                                 (22), on the tracking error
    q̇_r = q̇_d − K q̃,   q̈_r = q̈_d − K q̃̇                           (so s = q̇ − q̇_r)
    τ   = M0(q) q̈_r + C0(q, q̇) q̇_r + g0(q) − k(q, q̇) sat(s / φ)   (per joint)
    k   = Q β = β0 + β1 ‖q‖ + β2 ‖q̇‖²,  Q = [1, ‖q‖, ‖q̇‖²]            (001 eq. 6)

sat(x) = x for |x| ≤ 1, sign(x) otherwise (per joint).

Why this law. With the true model M q̈ + C q̇ + g = τ + d, the loop is
M ṡ + C s = −k sat(s/φ) + ρ_r with ρ_r = (M0 − M) q̈_r + (C0 − C) q̇_r + (g0 − g) + d, and
V = ½ sᵀ M s gives (Ṁ − 2C skew-symmetric) V̇ = sᵀ(ρ_r − k sat(s/φ)) ≤ −Σᵢ |sᵢ| (k − |ρ_r,ᵢ|)
outside the layer: every joint's |sᵢ| > φ shrinks as long as k exceeds the uncertainty, which
is what (6)'s bound Qβ is (|ρᵢ| ≤ ‖ρ‖ < Qβ). Using q̇_r in the Coriolis term (not q̇) is what
makes the skew-symmetry cancel exactly; no term of the gain needs M0⁻¹.

Decisions where the paper is silent, and why:

* K is the surface slope of (22) ("s = q̇ + Kq"), so Λ = K = diag(4, 4) [1/s]: the error on
  the surface decays as e^{−4t} (time constant 0.25 s, well inside a 6.3 s gait cycle). β is
  the switching gain's uncertainty bound, in (6)'s form and units (N·m, N·m/rad,
  N·m·s²/rad²). No extra reaching margin: (6) is a strict bound, so k = Qβ > ‖ρ‖ already.
* φ = 0.2 rad/s, a layer that cannot chatter at the 1 kHz control rate. Inside the layer
  the loop is M ṡ ≈ −(k/φ) s, whose fastest pole is k/(φ λmin(M0)); over the gait at A = 1
  (‖q‖ ≤ 1.2 rad, ‖q̇‖² ≤ 1.1 rad²/s²) k ≤ 6 N·m and λmin(M0) ≥ 0.05 kg·m² for Table II
  with ±20 %, so the pole is ≤ 600 rad/s: pole·dt ≤ 0.6 < 1, a monotone (non-ringing)
  sampled response even at the largest gain. The sampled loop rings for pole·dt > 1 and is
  unstable for pole·dt > 2, i.e. φ ≲ 0.04 rad/s at the typical k ≈ 4 N·m: at φ = 0.03 the
  torque reverses ~850 times a second (chattering), at 0.05 it does not (tested). The
  tracking error hardly depends on φ above that (whole-run RMSE 0.0072 rad on the hip at
  φ = 0.05, 0.0077 at 0.2), so the margin costs little. The residual inside the layer is
  |q̃| ≲ φ ‖ρ‖ / (k K): about 0.01 rad for ‖ρ‖ ≈ 1 N·m.
* Boundary-layer invariance: outside the layer k > |ρ_r,ᵢ| drives |sᵢ| down, so once
  |sᵢ| ≤ φ it stays there (up to sampling; tested on the gait run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from exocore.controllers.base import (
    CONTROLLER_SIG,
    CompiledController,
    gain,
    validate_gains,
)
from exocore.controllers.spec import ControllerSpec
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import TwoLinkParams, model_entries

NAME = "smc"
INTERNALS = ("s1", "s2", "k", "tau_sw1", "tau_sw2")
SUMMARY = "conventional sliding mode, s = q̃̇ + K q̃, boundary layer (paper 001, eq. 22)"


@dataclass(frozen=True, slots=True)
class SmcGains:
    K: tuple[float, float] = gain((4.0, 4.0), 1e-2, 100.0, "1/s",
                                  "slope of the sliding surface s = q̃̇ + K q̃, eq. (22)")
    beta: tuple[float, float, float] = gain((3.0, 2.0, 0.5), 0.0, 100.0, "N·m, N·m/rad, "
                                            "N·m·s²/rad²",
                                            "uncertainty bound [b0, b1, b2] of eq. (6): "
                                            "switching gain k = b0 + b1‖q‖ + b2‖q̇‖²")
    phi: float = gain(0.2, 1e-4, 10.0, "rad/s", "boundary-layer width on each |sᵢ|")

    def __post_init__(self) -> None:
        validate_gains(self)


def pack_gains(g: SmcGains) -> np.ndarray:
    return np.array([*g.K, *g.beta, g.phi])


def make_state(g: SmcGains) -> np.ndarray:
    return np.zeros(1)  # stateless; one slot so every controller has a state array


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def smc_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    k1, k2 = gains[0], gains[1]
    phi = gains[5]
    e1, e2 = q[0] - ref[0], q[1] - ref[1]
    ed1, ed2 = qd[0] - ref[2], qd[1] - ref[3]
    s1 = ed1 + k1 * e1
    s2 = ed2 + k2 * e2
    # Reference velocity and acceleration: s = q̇ − q̇_r.
    vr1, vr2 = ref[2] - k1 * e1, ref[3] - k2 * e2
    ar1, ar2 = ref[4] - k1 * ed1, ref[5] - k2 * ed2

    m11, m12, m22, h, g1, g2 = model_entries(q[0], q[1], nominal)
    # C0(q, q̇) q̇_r with C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].
    c1 = h * qd[1] * vr1 + h * (qd[0] + qd[1]) * vr2
    c2 = -h * qd[0] * vr1

    nq = math.sqrt(q[0] * q[0] + q[1] * q[1])
    nqd2 = qd[0] * qd[0] + qd[1] * qd[1]
    k = gains[2] + gains[3] * nq + gains[4] * nqd2  # Q β
    x1, x2 = s1 / phi, s2 / phi
    sw1 = -k * min(1.0, max(-1.0, x1))
    sw2 = -k * min(1.0, max(-1.0, x2))
    tau[0] = m11 * ar1 + m12 * ar2 + c1 + g1 + sw1
    tau[1] = m12 * ar1 + m22 * ar2 + c2 + g2 + sw2

    internals[0], internals[1] = s1, s2
    internals[2] = k
    internals[3], internals[4] = sw1, sw2


def make(gains: SmcGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, smc_kernel, INTERNALS, pack_gains,
                              make_state)


def spec() -> ControllerSpec:
    """The catalogue entry."""
    return ControllerSpec(NAME, SmcGains, make, SUMMARY)
