"""Adaptive nonsingular terminal sliding mode control, ANTSMC (paper 001, eq. 8–12, 19, 20).

Errors q̃ = q − q_d, q̃̇ = q̇ − q̇_d; r = a/b with a, b odd and 1 < r < 2; x^[p] = sign(x)|x|^p.

    s    = q̃ + K q̃̇^[r]                                                          (8)
    τ    = τ_eq + τ_Δ                                                             (11a)
    τ_eq = C0(q, q̇) q̇ + g0(q) + M0(q) q̈_d − (b/a) M0(q) K⁻¹ q̃̇^[2−r]             (11b)
    w    = sᵀ C1 D M0⁻¹(q),  C1 = (a/b) K,  D = diag(|q̃̇ᵢ|^(r−1))                 (11c)
    τ_Δ  = −(wᵀ / ‖w‖) Q β̂ · min(1, ‖s‖ / η),  Q = [1, ‖q‖, ‖q̇‖²]                (19)
    β̂̇   = μ1⁻¹ Qᵀ ‖s‖  if ‖s‖ > ϵ,  else 0                                        (20)

Our reading of the garbled print, and why:

* (10b)/(11b) print "C0(q, q̇)" without q̇; the Coriolis *torque* is C0 q̇.
* C1 in (11c)/(19) is never defined; the proof (14) has (a/b) K in its place, so C1 = K a/b.
* "diag(q̇^{a/b} − 1)" is diag(|q̃̇|^{a/b−1}) as in (9) and the proof; |·| keeps it real.
* (19)'s inner branch prints (ε/η) Λ β̂, with no direction and ε reused from the dead zone.
  We read it as the standard boundary layer: the same direction scaled by ‖s‖/η, so τ_Δ is
  continuous at ‖s‖ = η and vanishes at s = 0.
* The direction wᵀ/‖w‖ is 0/0 when q̃̇ = 0 (e.g. t = 0 from rest): D has a zero entry and w
  can vanish with s ≠ 0. We floor |q̃̇ᵢ| at ``qd_floor`` inside D (only there), so w ≠ 0
  whenever s ≠ 0; at s = 0 exactly the direction is defined as 0. τ is then finite and
  well defined everywhere.
* β̂(0) is not given; ``beta0`` (default 0: the adaptation learns the bound).
* Λ in (19)/(20) is Q of (6).

Gains: simulation set a = 5, b = 3, K = diag(0.3, 0.2), η = 0.02, μ1 = 0.1, ϵ = 0.06 (§5,
``AntsmcGains()`` and the catalogue's default under ``paper_conditions``); experimental set
K = diag(3, 1), η = 0.2, μ1 = 3 (§6, :data:`EXPERIMENT_GAINS`).

On a real leg (:data:`CLINICAL_GAINS`, the catalogue's default outside the paper's
conditions). On the clinical plant — 20 % model error, a 12-bit encoder with 0.2 mrad noise
read through the ESO — the paper's law tracked the default gait session to 2.46° / 0.68°
(hip / knee MAE) and chattered at 1122 / 3380 N·m/s. Why, and what each addition does (every
one is off at its default 0, so the paper's law is unchanged bit for bit):

* ``velocity_layer`` δ. (11b)'s −(b/a) M0 K⁻¹ q̃̇^[2−r] has an infinite slope at q̃̇ = 0
  (2 − r = 1/3): the ESO's velocity error (std 0.0105 rad/s, measured on the default gait
  session) became torque noise of ~1 N·m per period — most of the chattering. Below δ the
  power is replaced by its chord q̃̇ δ^(1−r) (continuous at δ), and D of (11c) is floored at
  δ^(r−1) for the same reason. δ = 0.06 rad/s ≈ 6 σ of that velocity error: noise alone
  rarely leaves the linear region. Near the manifold the law is then a PD-like loop whose
  damping is (b/a) K⁻¹ δ^(1−r) M0.
* ``layer_inertia`` m_ref (per joint). The chord's torque is (b/a) M0 K⁻¹ δ^(1−r) q̃̇, so
  its noise grows with the leg's inertia: on the gait report card the 8 patients above a
  target were mostly heavy or tall legs chattering at 253–576 N·m/s, while the 75 kg default
  leg chattered at 183 / 213. Each joint's layer is widened to
  δ_j = δ · max(1, m_jj / m_ref,j)^(1/(r−1)) with m_jj the nominal inertia at β = 0 — the
  reference leg's noise torque on any heavier leg; a lighter leg keeps δ (its lower noise is
  margin, and narrowing would raise the gain beyond the tuned set). D of (11c) keeps δ as its
  floor: it shapes the boundary layer's loop, which ``layer_pole`` already bounds, and
  widening it as well cost the worst patient's tracking (hip MAE 0.60° → 1.85°).
  m_ref = (2.3, 0.22) kg·m², 0.77 × the default leg's nominal (2.99, 0.292), from the gait
  card (64 patients, seed 0): m_ref = 1.0 / 0.87 / 0.77 / 0.67 × the default leg's left 7 /
  5 / 4 / 4 patients off target or failed (9 without); on a second card (seed 1, not used
  to choose) 10 → 6, the median MAE unchanged.
* ``layer_pole`` κ. Inside the boundary layer τ_Δ is a linear feedback on s of gain ρ/η, and
  ṡ = A τ_Δ with A = C1 D M0⁻¹, so the loop's fastest pole is ≤ ρ‖A‖/η. Sampled at dt it
  rings (the torque reverses every period) once pole·dt approaches 1, and ρ = Q β̂ grows as
  the adaptation learns the 20 % error. The layer is widened online to
  η_eff = max(η, ρ ‖A‖_F dt / κ), which keeps pole·dt ≤ κ whatever β̂ becomes: the adaptive
  bound then sets how far the saturated part reaches, not the gain near s = 0.
* ``layer_period`` T and ``layer_pole_max`` κ_max. κ was tuned at 1 kHz (T = 1 ms): a
  layer bandwidth κ/T = 65 rad/s. The gait exoskeleton's bridges run slower, at the rate
  their bus and encoders allow (2.6 ms one leg, 5.3 ms both; the both-legs emulated rig
  6 ms). Held to pole·dt ≤ κ there, the bandwidth fell as 1/dt and the tracking with it: on
  the default gait session on the series elastic leg the hip's worst error was 3.7°, 13.5°
  and 15.7° at those periods (MAE 1.2°, 4.5°, 6.1°), and the session faulted ``tracking``
  about 15 s in. Above T the bound is pole·dt ≤ min(κ dt / T, κ_max): the tuned bandwidth,
  until pole·dt reaches κ_max = 0.35, well short of the ringing near 1. The worst error is
  then 1.6°, 4.5° and 5.2° (hip MAE 0.51°, 1.19°, 1.34°), for more chattering at 5–6 ms
  (knee 613–669 N·m/s against 559–562). At T and faster nothing changes, bit for bit.
* ``dead_zone`` ϵ. The paper's 0.06 rad (3.4°) stops adapting long before a 20 % model error
  is learnt (the residual s sits inside it). Scaled instead to the ESO's position error
  (std 2·10⁻⁴ rad): ϵ = 10⁻³ rad ≈ 5 σ, so noise alone does not drive the adaptation.
* ``leakage`` σ (σ-modification, Ioannou & Kokotović 1983): β̂̇ = (20) − σ (β̂ − β̂(0)). With
  the small dead zone, noise keeps ‖s‖ > ϵ part of the time and (20) only ever increases β̂:
  over a 126 s gait session β̂0 ratcheted to 44 N·m without it, 17 N·m with σ = 0.02 1/s,
  at the same tracking (0.38° / 0.28°).
* ``beta_max`` (projection onto [0, β_max], per component): off in the clinical set — the
  leakage already bounds β̂ — and available for a hard cap on a long session.
* K, η, μ1: K = (0.27, 0.09), η = 0.011 rad, μ1 = 0.023 were chosen by a seeded search on
  three patients (the default 75 kg / 1.75 m, a heavy short 105 kg / 1.56 m with 28 % error,
  a light tall 55 kg / 1.90 m) for max(MAE / 0.5°, chattering / 250 N·m/s) < 1 on all three
  (tests/exocore/controllers/test_controllers.py checks the default session's figures).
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
from exocore.models.two_link import (
    P_I1,
    P_I2,
    P_JR1,
    P_JR2,
    P_L1,
    P_LC1,
    P_LC2,
    P_M1,
    P_M2,
    TwoLinkParams,
    model_entries,
)
from exocore.validation import ConfigError

NAME = "antsmc"
INTERNALS = ("s1", "s2", "beta_hat0", "beta_hat1", "beta_hat2", "tau_delta1", "tau_delta2")


@dataclass(frozen=True, slots=True)
class AntsmcGains:
    a: float = gain(5.0, 1.0, 99.0, "", "odd integer numerator of the power a/b (1 < a/b < 2)")
    b: float = gain(3.0, 1.0, 99.0, "", "odd integer denominator of the power a/b")
    K: tuple[float, float] = gain((0.3, 0.2), 1e-3, 100.0, "s^(a/b)",
                                  "sliding-manifold gain per joint, eq. (8)")
    eta: float = gain(0.02, 1e-6, 10.0, "rad", "boundary-layer width on ‖s‖, eq. (19)")
    mu1: float = gain(0.1, 1e-3, 1e3, "", "inverse adaptation rate μ1, eq. (20)")
    dead_zone: float = gain(0.06, 0.0, 10.0, "rad", "adaptation dead zone ϵ on ‖s‖, eq. (20)")
    beta0: tuple[float, float, float] = gain((0.0, 0.0, 0.0), 0.0, 1e3, "N·m",
                                             "initial estimate of β = [b0, b1, b2]")
    qd_floor: float = gain(1e-6, 1e-12, 1e-2, "rad/s",
                           "floor on |q̃̇| inside D so the direction is defined")
    # Clinical additions (module docstring, "On a real leg"); 0 = off = paper 001's law.
    velocity_layer: float = gain(0.0, 0.0, 10.0, "rad/s",
                                 "below this |q̃̇| the terms q̃̇^[2−r] of (11b) and D of (11c) "
                                 "are linear/constant (0: the paper's powers)")
    leakage: float = gain(0.0, 0.0, 100.0, "1/s",
                          "σ-modification of (20): β̂̇ −= σ (β̂ − β̂(0)) (0: none)")
    layer_pole: float = gain(0.0, 0.0, 2.0, "",
                             "widen the layer η so that its loop's pole × dt stays below this "
                             "(0: η fixed, the paper's)")
    layer_inertia: tuple[float, float] = gain((0.0, 0.0), 0.0, 100.0, "kg·m²",
                                              "reference inertia per joint: the velocity "
                                              "layer of (11b) widens as (nominal inertia / "
                                              "this)^(1/(r−1)) (0: fixed layer)")
    beta_max: tuple[float, float, float] = gain((0.0, 0.0, 0.0), 0.0, 1e3, "N·m",
                                                "projection of β̂ onto [0, beta_max] per "
                                                "component (0: unbounded, the paper's)")
    layer_period: float = gain(0.0, 0.0, 0.1, "s",
                               "the period layer_pole was tuned at: at a longer period the "
                               "layer's pole × dt may grow with dt (its bandwidth kept) up to "
                               "layer_pole_max (0: pole × dt ≤ layer_pole at any period)")
    layer_pole_max: float = gain(0.0, 0.0, 2.0, "",
                                 "the ceiling on the layer's pole × dt above layer_period "
                                 "(0: none)")

    def __post_init__(self) -> None:
        validate_gains(self)
        for name in ("a", "b"):
            v = getattr(self, name)
            if v != int(v) or int(v) % 2 == 0:
                raise ConfigError(name, f"{name} = {v:g} must be an odd integer")
        if not 1.0 < self.a / self.b < 2.0:
            raise ConfigError("a", f"a/b = {self.a / self.b:.4g} must lie strictly between 1 "
                                   "and 2")


EXPERIMENT_GAINS = AntsmcGains(K=(3.0, 1.0), eta=0.2, mu1=3.0)
#: The clinical set (module docstring, "On a real leg"): the catalogue's default outside the
#: paper's conditions.
CLINICAL_GAINS = AntsmcGains(K=(0.27, 0.09), eta=0.011, mu1=0.023, dead_zone=1e-3,
                             velocity_layer=0.06, layer_pole=0.065, leakage=0.02,
                             layer_inertia=(2.3, 0.22), layer_period=1e-3,
                             layer_pole_max=0.35)
SUMMARY = ("adaptive nonsingular terminal sliding mode (paper 001, eq. 10–20); outside the "
           "paper's conditions with an inertia-scaled velocity layer, a sampled-pole boundary "
           "layer, a noise-scaled dead zone and leakage")


def pack_gains(g: AntsmcGains) -> np.ndarray:
    return np.array([g.a, g.b, *g.K, g.eta, g.mu1, g.dead_zone, g.qd_floor,
                     g.velocity_layer, g.leakage, *g.beta_max, *g.beta0, g.layer_pole,
                     *g.layer_inertia, g.layer_period, g.layer_pole_max])


def make_state(g: AntsmcGains) -> np.ndarray:
    return np.array(g.beta0, dtype=np.float64)


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def antsmc_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    a, b = gains[0], gains[1]
    k1, k2 = gains[2], gains[3]
    eta, mu1, dead, floor = gains[4], gains[5], gains[6], gains[7]
    vlayer, sigma = gains[8], gains[9]
    r = a / b
    e1, e2 = q[0] - ref[0], q[1] - ref[1]
    ed1, ed2 = qd[0] - ref[2], qd[1] - ref[3]
    # |q̃̇|^r and |q̃̇|^(2−r) from one logarithm per joint; the floor enters D only.
    sg1 = 0.0 if ed1 == 0.0 else math.copysign(1.0, ed1)
    sg2 = 0.0 if ed2 == 0.0 else math.copysign(1.0, ed2)
    l1 = math.log(abs(ed1)) if ed1 != 0.0 else -745.0
    l2 = math.log(abs(ed2)) if ed2 != 0.0 else -745.0
    lf = math.log(floor)
    s1 = e1 + k1 * sg1 * math.exp(r * l1)
    s2 = e2 + k2 * sg2 * math.exp(r * l2)

    m11, m12, m22, h, g1, g2 = model_entries(q[0], q[1], nominal)
    # τ_eq (11b): the last term cancels q̃̇ in ṡ, leaving ṡ = C1 D M0⁻¹ (τ_Δ + ρ).
    p1 = sg1 * math.exp((2.0 - r) * l1)
    p2 = sg2 * math.exp((2.0 - r) * l2)
    if vlayer > 0.0:
        # Clinical: |q̃̇|^(2−r) has an infinite slope at 0, so the ESO's velocity noise
        # (≈ 0.01 rad/s) is amplified without bound; below the layer it is the chord
        # q̃̇ · δ^(1−r), continuous at |q̃̇| = δ.
        lv = math.log(vlayer)
        lv1 = lv
        lv2 = lv
        if gains[17] > 0.0 and gains[18] > 0.0:
            # Clinical, inertia-scaled: the chord's torque noise is m_jj δ^(1−r) times the
            # velocity error's, so a leg heavier than the reference gets δ_j = δ (m_jj /
            # m_ref,j)^(1/(r−1)) — the reference leg's noise torque — and a lighter one keeps
            # δ. m_jj: the nominal inertia at β = 0 (its largest), a constant of the leg.
            # D of (11c) keeps the floor δ: it sets the boundary layer's loop, not the noise.
            pm2, pl1, plc2 = nominal[P_M2], nominal[P_L1], nominal[P_LC2]
            mm22 = nominal[P_I2] + pm2 * plc2 * plc2
            mm11 = (nominal[P_I1] + nominal[P_M1] * nominal[P_LC1] * nominal[P_LC1] + mm22
                    + pm2 * pl1 * pl1 + 2.0 * pm2 * pl1 * plc2 + nominal[P_JR1])
            mm22 += nominal[P_JR2]
            lv1 += max(0.0, math.log(mm11 / gains[17])) / (r - 1.0)
            lv2 += max(0.0, math.log(mm22 / gains[18])) / (r - 1.0)
        if abs(ed1) < math.exp(lv1):
            p1 = ed1 * math.exp((1.0 - r) * lv1)
        if abs(ed2) < math.exp(lv2):
            p2 = ed2 * math.exp((1.0 - r) * lv2)
        lf = max(lf, lv)
    v1 = ref[4] - (b / a) * p1 / k1
    v2 = ref[5] - (b / a) * p2 / k2
    teq1 = h * qd[1] * qd[0] + h * (qd[0] + qd[1]) * qd[1] + g1 + m11 * v1 + m12 * v2
    teq2 = -h * qd[0] * qd[0] + g2 + m12 * v1 + m22 * v2

    # w = sᵀ C1 D M0⁻¹ (a row vector), D floored so w ≠ 0 whenever s ≠ 0.
    det = m11 * m22 - m12 * m12
    i11, i12, i22 = m22 / det, -m12 / det, m11 / det
    d1 = math.exp((r - 1.0) * max(l1, lf))
    d2 = math.exp((r - 1.0) * max(l2, lf))
    u1 = s1 * r * k1 * d1
    u2 = s2 * r * k2 * d2
    w1 = u1 * i11 + u2 * i12
    w2 = u1 * i12 + u2 * i22
    nw = math.sqrt(w1 * w1 + w2 * w2)
    ns = math.sqrt(s1 * s1 + s2 * s2)

    nq = math.sqrt(q[0] * q[0] + q[1] * q[1])
    nqd2 = qd[0] * qd[0] + qd[1] * qd[1]
    rho = state[0] + state[1] * nq + state[2] * nqd2  # Q β̂
    td1 = 0.0
    td2 = 0.0
    if gains[16] > 0.0:
        # Clinical: inside the layer ṡ ≈ −A Aᵀ s ρ/(η‖Aᵀs‖)‖s‖, A = C1 D M0⁻¹, a loop whose
        # fastest pole is ≤ ρ‖A‖/η (‖A‖_F bounds the spectral norm). Sampled at dt it rings
        # for pole·dt ≳ 1 — the torque reverses every period (chattering) as β̂ grows; the
        # layer widens with ρ so that pole·dt ≤ layer_pole whatever β̂ becomes.
        c1, c2 = r * k1 * d1, r * k2 * d2
        na = math.sqrt((c1 * i11) ** 2 + (c1 * i12) ** 2 + (c2 * i12) ** 2 + (c2 * i22) ** 2)
        kappa = gains[16]
        if gains[19] > 0.0 and dt > gains[19]:
            # Clinical, rate-aware: the bound was tuned at ``layer_period``; at a longer
            # period (a slower bridge) pole·dt ≤ κ would cut the layer's bandwidth κ/dt with
            # it, and with it the tracking. Keep the bandwidth, up to pole·dt ≤ κ_max.
            kappa = kappa * dt / gains[19]
            if gains[20] > 0.0:
                kappa = min(kappa, gains[20])
        eta = max(eta, rho * na * dt / kappa)
    if nw > 0.0:
        layer = 1.0 if ns > eta else ns / eta
        td1 = -w1 / nw * rho * layer
        td2 = -w2 / nw * rho * layer
    tau[0] = teq1 + td1
    tau[1] = teq2 + td2

    # Adaptive law (20) with its dead zone, explicit Euler over one control period.
    if ns > dead:
        rate = ns / mu1
        state[0] += dt * rate
        state[1] += dt * rate * nq
        state[2] += dt * rate * nqd2
    if sigma > 0.0:
        # Clinical σ-modification: β̂ relaxes towards β̂(0), so noise that keeps ‖s‖ above
        # the dead zone cannot ratchet the estimate up without bound.
        for i in range(3):
            state[i] -= dt * sigma * (state[i] - gains[13 + i])
    for i in range(3):
        # Clinical projection onto [0, beta_max]: a bounded gain whatever the run's length.
        if gains[10 + i] > 0.0 and state[i] > gains[10 + i]:
            state[i] = gains[10 + i]

    internals[0], internals[1] = s1, s2
    internals[2], internals[3], internals[4] = state[0], state[1], state[2]
    internals[5], internals[6] = td1, td2


def make(gains: AntsmcGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, antsmc_kernel, INTERNALS, pack_gains,
                              make_state)


def default_gains(paper: bool) -> AntsmcGains:
    """Paper 001 §5's set under the paper's conditions, :data:`CLINICAL_GAINS` otherwise."""
    return AntsmcGains() if paper else CLINICAL_GAINS


def spec() -> ControllerSpec:
    """The catalogue entry."""

    return ControllerSpec(NAME, AntsmcGains, make, SUMMARY, defaults=default_gains)
