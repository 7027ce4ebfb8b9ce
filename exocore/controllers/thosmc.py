"""Terminal high-order sliding mode control, THOSMC (paper 000, eq. 14–24, Table 4).

Errors e = q_d − q (10); x^[v] = sign(x)|x|^v, 0 < v < 1.

    σ   = e + Γ ∫₀ᵗ e^[v] dτ,        σ̇ = ė + Γ e^[v]                              (14)
    s   = ë + β σ̇ + α σ                                                          (15)
    τ   = M_e(q) [τ_a + τ_b]                                                      (17)
    τ_a = q̈_d + β (ė + Γ e^[v]) + α (e + Γ ∫ e^[v])                              (19)
    τ̇_b + c τ_b = (Λ1ᵀ P + Λ2ᵀ B2) sign(s) + K sign(s)                           (24)
    Λ1 = [1, ‖q‖, ‖q̇‖²],  Λ2 = [1, ‖q̇‖, cos‖q̇‖]                                  (13)

Units. With the fractional power e^[v] the law is not unit-invariant: in radians a 10⁻⁴ rad
error gives |e|^0.1 = 0.40 and Γ e^[v] = 1.2 rad/s, a relay that chatters at 1 kHz; in
degrees the same error gives 1.8 °/s. Table 4's gains go with q(0) = [−90, 0] — degrees — so
they were tuned in degrees. We keep SI at the interface (q in rad, τ in N·m) and evaluate
the law in the unit the gains were tuned in: every angle entering (14)–(24) is multiplied by
``angle_scale`` (default 180/π, the paper's degrees) and τ_a + τ_b, an acceleration in
that unit, is divided by it before M_e turns it into N·m. ``angle_scale = 1`` runs the law
in radians.

τ_b is the low-pass filter (24) integrated exactly over a control period with sign(s) held
(zero-order hold): τ_b ← e^{−c dt} τ_b + (1 − e^{−c dt})/c · (Λ1ᵀP + Λ2ᵀB2 + K) sign(s).

Acceleration estimate. s uses ë = q̈_d − q̈, which no sensor of paper 000 measures (the
AMT203 gives 12-bit position, 1.5 mrad per count). The controller takes q̈ as an input; on
an encoder the runtime passes the estimate of an extended-state observer on position
(:func:`exocore.simulator.observer_update`, ``eso``): its prediction uses the nominal model
and the torque applied over the last period, and a third state absorbs the model error.
Why this one: double differencing 1.5 mrad steps at 1 kHz gives ±3000 rad/s² of noise;
Levant's robust exact differentiator chatters at the sample rate on quantised input; a
model-free tracking observer is smooth but lags by its bandwidth, and a lagging ë gives
sign(s) the wrong sign — with it the clinical ACL ankle error grows to tens of degrees
(``--sensors observer``), while with the ESO the knee and ankle stay near 0.02° and 0.1°.
The papers' simulations (``--sensors ideal``) pass the plant's own acceleration.

Parameters (Table 4): α = 0.05, β = 20, Γ = diag(3, 3), v = 0.1, K = diag(10, 10), c = 0.5,
P = [1, 1, 0.5]ᵀ, B2 = [1, 1, 5]ᵀ. M_e is the paper's only model term: gravity and Coriolis
are left to τ_b. ``model_compensation`` (our extension, off under the paper's conditions,
on in clinical sessions) adds the nominal C0 q̇ + g0, so τ_b only learns the model error: on
a patient's foot (M22 ≈ 0.02 kg·m²) gravity alone is ~3000 °/s², more than τ_b can follow.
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
    signed_power,
    validate_gains,
)
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import TwoLinkParams, model_entries
from exocore.validation import ConfigError

NAME = "thosmc"
INTERNALS = ("s1", "s2", "sigma1", "sigma2", "tau_a1", "tau_a2", "tau_b1", "tau_b2")
DEGREES = 180.0 / math.pi


@dataclass(frozen=True, slots=True)
class ThosmcGains:
    alpha: float = gain(0.05, 0.0, 1e3, "1/s²", "α of the surface (15)")
    beta: float = gain(20.0, 0.0, 1e3, "1/s", "β of the surface (15)")
    Gamma: tuple[float, float] = gain((3.0, 3.0), 0.0, 100.0, "unit^(1−v)/s",
                                      "Γ of the terminal term (14), per joint")
    v: float = gain(0.1, 0.01, 0.99, "", "fractional power v of e^[v], 0 < v < 1")
    K: tuple[float, float] = gain((10.0, 10.0), 0.0, 1e5, "unit/s³",
                                  "switching gain of (24), per joint")
    c: float = gain(0.5, 1e-3, 1e3, "1/s", "low-pass filter pole c of (24)")
    P: tuple[float, float, float] = gain((1.0, 1.0, 0.5), 0.0, 1e4, "",
                                         "P of (24): weights of Λ1 = [1, ‖q‖, ‖q̇‖²]")
    B2: tuple[float, float, float] = gain((1.0, 1.0, 5.0), 0.0, 1e4, "",
                                          "B2 of (24): weights of Λ2 = [1, ‖q̇‖, cos‖q̇‖]")
    angle_scale: float = gain(DEGREES, 1.0, DEGREES, "unit/rad",
                              "unit the gains were tuned in: 180/π = degrees (paper), 1 = rad")
    # Our extension, off in the paper's conditions: add the nominal model's C0 q̇ + g0 to
    # (17) so τ_b only has to learn the model *error*, not the whole gravity load.
    model_compensation: bool = False

    def __post_init__(self) -> None:
        validate_gains(self)
        if not 0.0 < self.v < 1.0:
            raise ConfigError("v", f"v = {self.v:g} must lie strictly between 0 and 1")


# Packed layout of pack_gains (offsets of each gain; a pair or triple takes 2 or 3 slots).
G_ALPHA, G_BETA, G_GAMMA, G_V, G_K, G_C = 0, 1, 2, 4, 5, 7
G_P, G_B2, G_ANGLE_SCALE, G_MODEL_COMPENSATION = 8, 11, 14, 15
N_GAINS = 16


def pack_gains(g: ThosmcGains) -> np.ndarray:
    """The gains as the kernel reads them (the ``G_*`` offsets)."""
    return np.array([g.alpha, g.beta, *g.Gamma, g.v, *g.K, g.c, *g.P, *g.B2, g.angle_scale,
                     1.0 if g.model_compensation else 0.0])


def make_state(g: ThosmcGains) -> np.ndarray:
    # [∫e^[v] joint 1, joint 2, τ_b joint 1, joint 2], in the gains' angle unit.
    return np.zeros(4)


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def thosmc_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    alpha, beta = gains[G_ALPHA], gains[G_BETA]
    G1, G2 = gains[G_GAMMA], gains[G_GAMMA + 1]
    v = gains[G_V]
    K1, K2 = gains[G_K], gains[G_K + 1]
    c = gains[G_C]
    kappa = gains[G_ANGLE_SCALE]

    e1, e2 = kappa * (ref[0] - q[0]), kappa * (ref[1] - q[1])
    ed1, ed2 = kappa * (ref[2] - qd[0]), kappa * (ref[3] - qd[1])
    edd1, edd2 = kappa * (ref[4] - qdd[0]), kappa * (ref[5] - qdd[1])
    ev1, ev2 = signed_power(e1, v), signed_power(e2, v)
    sig1 = e1 + G1 * state[0]
    sig2 = e2 + G2 * state[1]
    sigd1 = ed1 + G1 * ev1
    sigd2 = ed2 + G2 * ev2
    s1 = edd1 + beta * sigd1 + alpha * sig1
    s2 = edd2 + beta * sigd2 + alpha * sig2
    ta1 = kappa * ref[4] + beta * sigd1 + alpha * sig1
    ta2 = kappa * ref[5] + beta * sigd2 + alpha * sig2

    # One evaluation of the nominal model gives M_e and, for the compensation, C q̇ and g.
    m11, m12, m22, h, g1, g2 = model_entries(q[0], q[1], nominal)
    u1 = (ta1 + state[2]) / kappa
    u2 = (ta2 + state[3]) / kappa
    tau[0] = m11 * u1 + m12 * u2
    tau[1] = m12 * u1 + m22 * u2
    if gains[G_MODEL_COMPENSATION] != 0.0:
        # C q̇ with C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].
        tau[0] += h * qd[1] * qd[0] + h * (qd[0] + qd[1]) * qd[1] + g1
        tau[1] += -h * qd[0] * qd[0] + g2

    # Low-pass filter (24), exact over one period with sign(s) held.
    nq = kappa * math.sqrt(q[0] * q[0] + q[1] * q[1])
    nqd = kappa * math.sqrt(qd[0] * qd[0] + qd[1] * qd[1])
    bound = (gains[G_P] + gains[G_P + 1] * nq + gains[G_P + 2] * nqd * nqd
             + gains[G_B2] + gains[G_B2 + 1] * nqd + gains[G_B2 + 2] * math.cos(nqd))
    decay = math.exp(-c * dt)
    gain_in = (1.0 - decay) / c
    sg1 = 0.0 if s1 == 0.0 else math.copysign(1.0, s1)
    sg2 = 0.0 if s2 == 0.0 else math.copysign(1.0, s2)
    state[2] = decay * state[2] + gain_in * (bound + K1) * sg1
    state[3] = decay * state[3] + gain_in * (bound + K2) * sg2
    state[0] += dt * ev1
    state[1] += dt * ev2

    internals[0], internals[1] = s1, s2
    internals[2], internals[3] = sig1, sig2
    internals[4], internals[5] = ta1, ta2
    internals[6], internals[7] = state[2], state[3]


def make(gains: ThosmcGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, thosmc_kernel, INTERNALS, pack_gains,
                              make_state)
