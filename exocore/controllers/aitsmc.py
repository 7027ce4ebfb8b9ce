"""Adaptive integral terminal sliding mode control, AITSMC (paper 001 §5.1, eq. 23; ref. [24]).

Source. Paper 001 compares its ANTSMC with the AITSMC of Riani, Madani, Benallegue and Djouani,
"Adaptive integral terminal sliding mode control for upper-limb rehabilitation exoskeleton",
Control Engineering Practice 75 (2018) 108–117, and prints only its surface,

    s = q̇ + ∫ α q̇^{a/b} + β q̃^{a/2b−a} dt                                         (23)

with α = diag(3), β = diag(4), a = 5, b = 3, λ = diag(100 300), Γ = diag(300) and "the
boundary layer method". We could not obtain the published formulation (searched: the
abstract only — "uses only the exoskeleton nominal model while the system upper bounds are
adjusted adaptively"), so what follows is OUR READING of (23), stated term by term.

What we read, and why:

* q̇, q̃ in (23) are the tracking error and its rate (q̃ = q − q_d, q̃̇ = q̇ − q̇_d, paper
  001's notation); the paper's (22) drops the tildes the same way.
* "a/2b−a" is a/(2b − a): (23) is the integral terminal surface of Chiu (Automatica 48,
  2012), s = ė + ∫ (α sig(ė)^γ + β sig(e)^{γ/(2−γ)}) dt, whose exponent pair (γ, γ/(2−γ))
  is Bhat–Bernstein's homogeneous finite-time controller: on s = 0 the error obeys
  ë = −α sig(ė)^γ − β sig(e)^{γ/(2−γ)}, finite-time stable for 0 < γ < 1. With γ = a/b
  that is exactly the printed a/(2b − a).
* The powers. Printed, a/b = 5/3 and a/(2b−a) = 5: both above 1, so the surface is not
  terminal at all — near q̃ = 0 the restoring term 4 q̃⁵ vanishes (4·10⁻⁵ rad/s² at
  q̃ = 0.1 rad) and the 0.1 rad initial error of §5.1 barely decays. Paper 001 reused a = 5,
  b = 3 from its own ANTSMC, where 1 < a/b < 2 is required; Chiu's surface needs the
  ratio below 1. We read the pair as γ = b/a = 3/5 and γ/(2−γ) = b/(2a − b) = 3/7 (the
  same odd integers, the ratio inverted into (0, 1)). ``printed_powers = True`` runs the
  powers as printed, to compare.
* x^γ is sign(x)|x|^γ (x^[γ]), real for every sign.
* The integral's initial value is σ(0) = −q̃̇(0), so s(0) = 0: no reaching phase — the
  reason for an integral surface (Chiu 2012). Stored in the state, set at the first call.
* λ = diag(100, 300) is the linear reaching term −λ s, in acceleration units (1/s) through
  M0: the nominal closed loop is ṡ = −λ s, poles at 100 and 300 rad/s (λ·dt ≤ 0.3 at 1 kHz).
  As a torque gain (N·m·s/rad) the knee's 300 over λmin(M0) ≈ 0.05 kg·m² would be a
  6000 rad/s pole, unstable at 1 kHz.
* The adapted "system upper bounds" are paper 001's (6), ‖ρ‖ < Qβ with Q = [1, ‖q‖, ‖q̇‖²]
  (paper 001 cites [24] among the works that use this bound); Γ = diag(300) is 300·I₃ on
  β̂ = [b̂0, b̂1, b̂2], in place of μ1⁻¹ in 001's own adaptive law (12).

The law (Slotine–Li form: the Lyapunov argument then needs no M0⁻¹ in the robust term):

    σ̇   = α q̃̇^[γ] + β q̃^[γ'],   γ' = γ/(2−γ),   σ(0) = −q̃̇(0)
    s    = q̃̇ + σ,   q̇_r = q̇_d − σ,   q̈_r = q̈_d − σ̇             (so s = q̇ − q̇_r)
    τ    = M0 (q̈_r − λ s) + C0(q, q̇) q̇_r + g0 − Qβ̂ · s / max(‖s‖, w)
    w    = max(φ, Qβ̂ / κ_L)                                        (boundary-layer width)
    β̂̇   = Γ Qᵀ max(0, ‖s‖ − w) − κ (β̂ − β̂(0)),   β̂ projected onto [0, β_max]

With the true plant M q̈ + C q̇ + g = τ + d the loop is M ṡ + C s = −M0 λ s + τ_r + ρ_r
(ρ_r the model error at q̈_r, q̇_r plus d), and V = ½ sᵀ M s + ½ Γ⁻¹ β̃ᵀβ̃ (β̃ = β − β̂) gives,
outside the layer and without leakage, V̇ = −sᵀ M0 λ s − ‖s‖ (Qβ̂ − ‖ρ_r‖) − …
≤ −sᵀ M0 λ s ≤ 0: the robust term covers the bound Qβ and the adaptation cancels the β̃ cross
term (Ṁ − 2C skew). sym(M0 λ) ≻ 0 is a condition on λ (λ1 ≠ λ2 couples the joints); it holds
over the whole knee range for Table II with ±20 % (tested).

Keeping β̂ bounded (the learning term only grows; with sensor noise ‖s‖ never settles to 0):

* boundary layer: the robust term is continuous, s/w inside ‖s‖ ≤ w;
* the layer widens with the estimate, w ≥ Qβ̂/κ_L (Slotine–Li's balance of layer width and
  gain), so the layer's gain Qβ̂/w never exceeds κ_L = 20 N·m·s/rad: its pole
  κ_L/λmin(M0) ≤ 20/0.05 = 400 rad/s, plus λ ≤ 300 rad/s, stays below 1/dt — no sample-rate
  chattering. With a fixed width a growing β̂ raised that gain past the sample rate, the
  chattering raised ‖s‖, and the estimates ran to the cap (seen with 5 mrad/s velocity noise);
* dead zone = the layer (Slotine & Coetsee's s_Δ = s − w sat(s/w)): nothing is learned while
  ‖s‖ ≤ w, and as w grows with β̂ noise excursions past it become rarer;
* leakage κ = 0.05 1/s toward β̂(0) (σ-modification, a rate, so one value fits all three
  components' units): what is learnt from noise alone is forgotten in ~20 s (three gait
  cycles), so the estimates reach a stationary level instead of creeping up (tested over
  120 s with noise and d(t));
* projection onto [0, β_max] = [20, 20, 20]: a bound above the actuators' 20 N·m cannot be
  acted on; a hard guarantee, not reached in normal use.

φ = 0.02 rad/s, the smallest width (the dead zone while β̂ ≈ 0): under the paper's model error
and d(t) the linear term alone leaves ‖s‖ ≈ ‖ρ‖/(λ M0) ≈ 0.03 rad/s on the hip, so with
φ = 0.02 the adaptation acts on what λ cannot remove; with φ ≳ 0.03 it would never act.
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
from exocore.controllers.spec import ControllerSpec
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import TwoLinkParams, model_entries
from exocore.validation import ConfigError

NAME = "aitsmc"
INTERNALS = ("s1", "s2", "sigma1", "sigma2", "beta_hat0", "beta_hat1", "beta_hat2",
             "tau_r1", "tau_r2")
SUMMARY = ("adaptive integral terminal sliding mode (paper 001 eq. 23, Riani et al. 2018; "
           "our reading)")

# State layout: [σ1, σ2, b̂0, b̂1, b̂2, initialised flag].
_S_SIGMA, _S_BETA, _S_INIT = 0, 2, 5


@dataclass(frozen=True, slots=True)
class AitsmcGains:
    alpha: tuple[float, float] = gain((3.0, 3.0), 0.0, 1e3, "rad^(1−γ)·s^(γ−2)",
                                      "α of (23): weight of q̃̇^[γ], per joint")
    beta: tuple[float, float] = gain((4.0, 4.0), 1e-3, 1e3, "rad^(1−γ')·s^−2",
                                     "β of (23): weight of q̃^[γ'], γ' = γ/(2−γ), per joint")
    a: float = gain(5.0, 1.0, 99.0, "", "odd integer a of (23); γ = b/a (our reading)")
    b: float = gain(3.0, 1.0, 99.0, "", "odd integer b of (23)")
    lam: tuple[float, float] = gain((100.0, 300.0), 0.0, 900.0, "1/s",
                                    "λ: linear reaching term −M0 λ s, per joint")
    Gamma: float = gain(300.0, 0.0, 1e4, "N·m/rad per unit of Q",
                        "Γ: adaptation rate of β̂ (Γ·I₃)")
    phi: float = gain(0.02, 1e-4, 10.0, "rad/s",
                      "smallest boundary-layer width on ‖s‖ (also the adaptation dead zone)")
    layer_gain: float = gain(20.0, 1e-3, 1e3, "N·m·s/rad",
                             "largest gain Qβ̂/width of the robust term inside the layer")
    beta0: tuple[float, float, float] = gain((0.0, 0.0, 0.0), 0.0, 100.0,
                                             "N·m, N·m/rad, N·m·s²/rad²",
                                             "initial estimate β̂(0) = [b̂0, b̂1, b̂2]")
    beta_max: tuple[float, float, float] = gain((20.0, 20.0, 20.0), 0.0, 1e3,
                                                "N·m, N·m/rad, N·m·s²/rad²",
                                                "projection cap on β̂ (keeps it bounded)")
    leakage: float = gain(0.05, 0.0, 10.0, "1/s",
                          "leakage rate κ of β̂ toward β̂(0) (σ-modification)")
    # (23) as printed: γ = a/b and γ' = a/(2b − a) (5/3 and 5 for the paper's a, b).
    printed_powers: bool = False

    def __post_init__(self) -> None:
        validate_gains(self)
        for name in ("a", "b"):
            v = getattr(self, name)
            if v != int(v) or int(v) % 2 == 0:
                raise ConfigError(name, f"{name} = {v:g} must be an odd integer")
        if self.printed_powers:
            if not 2.0 * self.b > self.a:
                raise ConfigError("a", f"a = {self.a:g} must be below 2b = {2 * self.b:g} "
                                       "for the printed power a/(2b − a)")
        elif not self.b < self.a:
            raise ConfigError("b", f"b = {self.b:g} must be below a = {self.a:g}: the "
                                   "terminal power γ = b/a must lie in (0, 1)")
        for i in range(3):
            if self.beta0[i] > self.beta_max[i]:
                raise ConfigError(f"beta0[{i}]", f"beta0[{i}] = {self.beta0[i]:g} is above "
                                                 f"beta_max[{i}] = {self.beta_max[i]:g}")

    @property
    def powers(self) -> tuple[float, float]:
        """(γ, γ'): the powers on q̃̇ and q̃ in (23)."""
        if self.printed_powers:
            return self.a / self.b, self.a / (2.0 * self.b - self.a)
        g = self.b / self.a
        return g, g / (2.0 - g)


def pack_gains(g: AitsmcGains) -> np.ndarray:
    gv, gp = g.powers
    return np.array([*g.alpha, *g.beta, gv, gp, *g.lam, g.Gamma, g.phi, *g.beta_max,
                     g.layer_gain, g.leakage, *g.beta0])


def make_state(g: AitsmcGains) -> np.ndarray:
    return np.array([0.0, 0.0, *g.beta0, 0.0])


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def aitsmc_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    al1, al2, be1, be2 = gains[0], gains[1], gains[2], gains[3]
    gv, gp = gains[4], gains[5]
    lam1, lam2 = gains[6], gains[7]
    Gamma, phi = gains[8], gains[9]
    e1, e2 = q[0] - ref[0], q[1] - ref[1]
    ed1, ed2 = qd[0] - ref[2], qd[1] - ref[3]
    if state[_S_INIT] == 0.0:
        # σ(0) = −q̃̇(0): the integral surface starts on s = 0 (no reaching phase).
        state[_S_SIGMA] = -ed1
        state[_S_SIGMA + 1] = -ed2
        state[_S_INIT] = 1.0
    sig1, sig2 = state[_S_SIGMA], state[_S_SIGMA + 1]
    sd1 = al1 * signed_power(ed1, gv) + be1 * signed_power(e1, gp)
    sd2 = al2 * signed_power(ed2, gv) + be2 * signed_power(e2, gp)
    s1 = ed1 + sig1
    s2 = ed2 + sig2
    vr1, vr2 = ref[2] - sig1, ref[3] - sig2
    a1 = ref[4] - sd1 - lam1 * s1
    a2 = ref[5] - sd2 - lam2 * s2

    m11, m12, m22, h, g1, g2 = model_entries(q[0], q[1], nominal)
    # C0(q, q̇) q̇_r with C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].
    c1 = h * qd[1] * vr1 + h * (qd[0] + qd[1]) * vr2
    c2 = -h * qd[0] * vr1

    nq = math.sqrt(q[0] * q[0] + q[1] * q[1])
    nqd2 = qd[0] * qd[0] + qd[1] * qd[1]
    ns = math.sqrt(s1 * s1 + s2 * s2)
    rho = state[_S_BETA] + state[_S_BETA + 1] * nq + state[_S_BETA + 2] * nqd2  # Q β̂
    # The layer widens with the estimate so its gain Qβ̂/width never passes layer_gain.
    width = max(phi, rho / gains[13])
    scale = rho / max(ns, width)  # boundary layer: s/width inside, s/‖s‖ outside
    tr1 = -scale * s1
    tr2 = -scale * s2
    tau[0] = m11 * a1 + m12 * a2 + c1 + g1 + tr1
    tau[1] = m12 * a1 + m22 * a2 + c2 + g2 + tr2

    # Adaptation on s_Δ (zero inside the layer) with leakage toward β̂(0), explicit Euler,
    # projected onto [0, β_max].
    rate = Gamma * max(ns - width, 0.0) * dt
    leak = gains[14] * dt
    for i in range(3):
        qi = 1.0 if i == 0 else (nq if i == 1 else nqd2)
        bi = state[_S_BETA + i]
        bi += rate * qi - leak * (bi - gains[15 + i])
        state[_S_BETA + i] = min(max(bi, 0.0), gains[10 + i])
    # σ integrated over this period (explicit Euler), used from the next sample on.
    state[_S_SIGMA] = sig1 + dt * sd1
    state[_S_SIGMA + 1] = sig2 + dt * sd2

    internals[0], internals[1] = s1, s2
    internals[2], internals[3] = sig1, sig2
    internals[4] = state[_S_BETA]
    internals[5] = state[_S_BETA + 1]
    internals[6] = state[_S_BETA + 2]
    internals[7], internals[8] = tr1, tr2


def make(gains: AitsmcGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, aitsmc_kernel, INTERNALS, pack_gains,
                              make_state)


def spec() -> ControllerSpec:
    """The catalogue entry."""
    return ControllerSpec(NAME, AitsmcGains, make, SUMMARY)
