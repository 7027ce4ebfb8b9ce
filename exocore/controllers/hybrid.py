"""Hybrid position–force control with a constrained adaptive force loop (paper 002, §3.3–3.4).

Plant (paper 002 eq. 1 and 7, with its contact term): M q̈ + C q̇ + g + B q̇ = τ + F, where
F = ``aux[AUX_FORCE:+2]`` is the measured interaction torque, human on exoskeleton [N·m].
Both laws share one structure, the inverse dynamics of the nominal model,

    τ = M0(q) a + C0(q, q̇) q̇ + g0(q) + B0 q̇ − F                                  (11), (14)

i.e. g_a⁻¹ (a − f) with g_a = M0⁻¹ (9) and f the drift of (1) *including* its contact term
D⁻¹JᵀF, which we measure — hence −F: the interaction is compensated like gravity, so the
joint acceleration is the commanded a in either mode, and a switch changes a alone. Each
joint j has its own mode (§2.1: the paired sensors "activate the force control per joint"):

    position mode  a_j = q̈_d,j − δ̈_r,j + k_p e_j + k_d ė_j + k_i ∫e_j,   e = δ − δ_r
    force mode     a_j = −c_j (K1_j(t) σ_j + K2_j(t) σ̇_j + F̈_t,j),        σ = F_t − F

with δ = q_d − q, plus a decaying bumpless offset b_j; δ_r is the re-entry path after force
mode (zero until then), F_t the force target. All below.

Sign of (11). As printed, u = −g_a⁻¹(k_p δ + k_d δ̇ + k_i ∫δ) + g_a⁻¹(h − f) with
δ = θ* − θ gives δ̈ = k_p δ + k_d δ̇ + k_i ∫δ: characteristic polynomial
s³ − k_d s² − k_p s − k_i, which is −k_i < 0 at s = 0 and → +∞, so it has a positive real
root for every positive gain set — positive feedback. We use +(k_p δ + …) (error dynamics
s³ + k_d s² + k_p s + k_i, Hurwitz iff k_d k_p > k_i, checked); ``printed_sign`` keeps the
printed form to show the divergence (tested). Defaults: a triple pole at −10 rad/s,
k_d = 30 1/s, k_p = 300 1/s², k_i = 1000 1/s³.

Dimensions of (14). As printed, (14) adds a force error K(t)σ and the reference's dynamics
h(F*) = F̈* [N·m/s²] to a joint acceleration, with nothing to map one into the other. We map
through the user's nominal compliance c_j [rad/(N·m)]: a user resisting displacement like a
spring of stiffness 1/c about a pose q_h gives F = −(q − q_h)/c, so the torque F_t is met at
the pose q_F = q_h − c F_t and q − q_F = c σ. Tracking q_F with the state feedback of
(14)–(15) is the force law above: the error E = c [σ, σ̇] [rad, rad/s] obeys
Ë = −K1 E1 − K2 E2 when c matches the user; a mismatched user (stiffness k_h ≠ 1/c) scales
the loop gain by c k_h > 0, so any spring-like (passive) user keeps it stable in continuous
time (but see the force-rate condition below). The feedforward is h(F*) through the same
map, −c F̈_t (the print's "+h" is the sign of the inverse map). q_h is never needed: σ is
measured. Defaults c = (1/80, 1/50) rad/(N·m) (hip, knee), the order of magnitude of a
co-contracting leg's joint stiffness; the tests run users 25–30 % softer and twice as
stiff. Ḟ is a first-order-filtered backward difference of F, F̈_t a filtered backward
difference of the target rate (time constant ``force_filter`` T_f, 5 ms).

Force-rate condition (the paper is silent). The D-term acts on the measured force rate.
F is measured through a coupling with damping B — the cuffs, F ∋ −B (q̇ − q̇_h) — so Ḟ at
sample k holds −B q̈ over the period before, the acceleration the previous command set:
the term feeds the law's own output back, a_k ∋ −c K2 B a_{k−1}, a parasitic pole at
z = −κ with κ = c·K2·B. Stable iff κ < 1. (The filter on Ḟ moves it to
z = 1 − β (1 + κ), β = dt/(T_f + dt), stable for κ < 1 + 2 T_f/dt; we take no credit for
that: it depends on the control period, and T_f may be 0.) The session's default cuffs
(100 N·s/m each, mid-thigh and mid-shank of the default 75 kg, 1.75 m patient) put
B = 45.8 / 4.76 N·m·s/rad on hip / knee (:func:`cuff_joint_damping`; the default
B_n = 46 / 4.8 rounds them up), so the massless-spring design K2* = 30 1/s gives
κ = 17 / 2.9, and the loop diverged (4000 N·m commanded at the hip). Decision: the
controller knows the coupling's damping, B_n (``coupling_damping``; a session gives it its
cuffs'), and keeps c·K2(t)·B_n ≤ κ* (``rate_margin``, 0.5: the parasitic pole halves every
sample) — each force phase starts from K̄2* = min(K2*, κ*/(c B_n)) (0.87 / 5.2 1/s on the
default cuffs; :attr:`HybridGains.rate_gain`) and (16)'s box for K2 is
[K̄2*, min(k_max K̄2*, κ*/(c B_n))]. What the bound takes from the loop's damping the
coupling gives back: for a user F = −(q − q_h)/c − B q̇ the matched loop is
(1 + κ) q̈ + (K2 + c K1 B) q̇ + K1 q = 0, and c K1* B_n (129 / 22 1/s on the default cuffs)
is of the order of the 2ω_n = 30 1/s the rate term was designed to give. B_n = 0 leaves
K2* unbounded (no damping known). Tested: with T_f = 0 a joint-space user of damping B
diverges at κ = 1.25 and holds at κ = 0.5; on the session's cuffs and encoder the
unbounded K2* = 30 saturates the actuators while the bounded default holds.

K(t), (15)–(17). The paper's A = [[0, I], [K1*, K2*]] of (15) is Hurwitz only for negative
K*: its gains enter as +K. We use the positive-gain form — A = [[0, 1], [0, 0]] (the error's
double integrator), B = [0, 1]ᵀ, A − BK* Hurwitz ⟺ K1*, K2* > 0 — in which the stabilising
adaptation has the opposite sign of the print's σσᵀPB term (transposed to K's shape). Per
joint, with the normalised error ε = [σ/σ_s, σ̇/(σ_s ω_n)], ω_n = √K1*, in time ω_n t, P̂
solves (A − BK̂*)ᵀP̂ + P̂(A − BK̂*) = −I for K̂* = [1, 2ζ], 2ζ = K2*/ω_n (P̂12 = 1/2,
P̂22 = 1/(2ζ); :func:`lyapunov_p`), and

    2γ K̇_i + (γ̇ + αγ) K̃_i − 2 ρ K*_i (BᵀP̂ε) ε_i = 0,   K̃ = K − K*,  i = 1, 2    (16)

so that V = εᵀP̂ε + γ Σ K̃_i²/(ρK*_i) has V̇ = −‖ε‖² − αγ Σ K̃_i²/(ρK*_i) ≤ 0 (normalised
units, matched user). (17) is integrated in two parts per period: the homogeneous part
exactly — d/dt(√γ K̃) = −(α/2)√γ K̃, so K̃ ← K̃ √(γ_prev/γ) e^{−α dt/2}, no γ̇ needed — then
the forcing term by explicit Euler; K is projected onto [K*, ``k_max_ratio``·K*] (a box
containing K*: projecting only shortens K̃, V̇ ≤ 0 is kept). Near a bound γ → 0, so K̃ grows
like 1/√γ and the forcing like 1/γ: the loop stiffens as F nears F⁺ or F⁻ (tested). K is
reset to K* at every handover into force mode. Defaults: K1* = 225 1/s², K2* = 30 1/s
(ω_n = 15 rad/s, ζ = 1 for the massless spring user), α = 2 1/s (K̃ decays in ~1 s),
ρ = 1 1/s, σ_s = 1 N·m, k_max_ratio = 4; K2* is bounded by the force-rate condition above
(K̄2* replaces it in ζ and P̂).

Anti-windup of (11) (the paper is silent). The integral k_i ∫e has no bound in (11): on a
leg the actuator cannot carry (a heavy patient on a 20 N·m knee) the error persists, ∫e
grows without end and the command with it — measured on the 256-patient ACL report card,
up to 3e6 N·m commanded against 20 N·m, and a leg that cannot recover when the load eases
because the integral must first unwind. Decision: conditional integration (clamping)
against the actuator limit ``torque_limit`` τ̄_j: ∫e_j holds while |τ_j| > τ̄_j and e_j
would drive τ_j further beyond it; it integrates as before otherwise (so a saturated joint
can still unwind). Chosen over back-calculation because it adds no gain (no tracking time
constant to tune per patient) and changes nothing while the command stays inside the
limits — the paper conditions, and every session that does not saturate, run bit for bit
as before. A session with a user strapped in gives the controller its device's limits;
0 (the default) turns it off.

With those limits known the command is also clipped to them (the paper is silent).
Without it, on a leg the actuator cannot carry at all, the P and D terms of (11) asked for
up to 4.6× the 20 N·m knee limit on the error they cannot remove (the ACL report card's
heaviest legs) — a command no drive delivers, which a safety supervisor's torque check then
reads as a runaway law. The simulator and every bridge saturate at the same limit, so the
torque applied, the motion and the integral's condition (judged on the unclipped demand) are
unchanged bit for bit; only the recorded command differs. Such a leg still counts as
saturated: a command *at* the limit is saturation (:mod:`exocore.metrics`), and the preview
flags it from the inverse dynamics before it runs.

γ(t), (18): γ_j = (F⁺_j − F_j)/F⁺_j · (F⁻_j − F_j)/F⁻_j, positive inside (F⁻, F⁺) with
F⁻ < 0 < F⁺ (12), 1 at F = 0, 0 on either bound; floored at ``gamma_min`` (0.05) in (16)
so K̇ stays finite.

Force target and handover. The paper's reference is a norm ("total fiber force", §2) and
its switch compares norms ("if the norm of the generalized vector of forces … overpasses
the expected threshold, the force controller acts", §1; "trespasses the reference force",
§3.2). A fixed signed profile cannot say on which side a particular user will resist, so
we take the reference's magnitude as an envelope and the side from the user:

* envelope E_j = √(F*_j² + w²) (``band`` w = 1.5 N·m): a smooth |F*| + w, ≥ w > 0, so no
  near-zero reference makes the switch hair-triggered;
* position → force when |F_j| > E_j (the measured torque crosses the reference), or when
  γ_j ≤ ``gamma_on`` (0.3: F within ~84 % of a bound, whatever the reference says). The
  side s_j = sign F_j is latched;
* force target F_t = s_j (E_j − h/2) (``hysteresis`` h = 1 N·m < w), capped at
  (1 − m)·F⁺ (s > 0) or (1 − m)·|F⁻| (``reference_margin`` m = 0.3; rate and acceleration
  zero while capped), so tracking it keeps F inside (F⁻, F⁺). The user feels the reference
  torque, no more: the exoskeleton yields;
* force → position when s_j F_j < F_t,j − h/2 (= E − h: the user eased off by h below the
  envelope, e.g. relaxed), or when s_j δ_j > ``agree_margin`` (0.02 rad: the trajectory now
  lies on the side the user pushes towards — the user no longer opposes the motion,
  §1's "free motion if the user is not working in opposition") and the push is back near
  the target, s_j F_j < F_t,j + h/4 (= E − h/4); either only while γ_j > γ_on — near a
  bound the constraint keeps force mode.

Hysteresis: entering needs |F| > E (or γ ≤ γ_on), leaving needs |F| < E − h (eased off) or
|F| < E − h/4 (agreeing), and γ > γ_on; the target sits h/2 below E, so tracking errors
below h/4 cannot chatter the mode, and no release threshold lies within one sample of an
entry threshold (F moves far less than h/4 = 0.25 N·m per period). Decision: the agreeing
release needs the push down near the target — released on δ alone, a push towards the
trajectory above E handed over and back every sample (measured: ~1900 knee switches in
12 s of the session's resisting user). The release threshold E − h ≥ w − h > 0 can always
be met by a relaxing user.

Bumpless transfer, both ways. At a switch the offset takes the difference of the outgoing
and incoming accelerations, b_j ← b_j + a_out − a_in, so the command at the switching
sample is exactly the outgoing law's; then b_j ← b_j e^{−dt/T_b} (``blend_time`` T_b =
0.1 s). Back in position mode the error force mode left (tens of degrees: the exoskeleton
yielded) is not snapped shut by the PID: the law tracks q_d − δ_r with the re-entry path

    δ_r(τ) = (δ0 + (δ̇0 + λδ0) τ) e^{−λτ} + (D/2) τ² e^{−μτ},   λ = 1/T_r,  μ = 1/T_b

(``reentry_time`` T_r = 0.5 s), which starts at the present error δ0, its rate δ̇0 and — through
D = δ̈0 + 2λδ̇0 + λ²δ0 — the acceleration error of the outgoing command, then decays critically
damped; the fast term moves δ_r by at most 0.14 |D| T_b², a fraction of a degree. So e, ė = 0
at the switch and b only carries the frozen integrator's k_i ∫e.

Bound. The torque step across a switching sample equals the outgoing law's own one-period
increment — no handover step at all (tested: the command equals the non-switching law's to
rounding, and its increment matches the previous one). Afterwards the offset moves the
torque by at most ‖M0(q)‖₂ |b_j| (1 − e^{−dt/T_b}) ≤ ‖M0‖₂ |b_j| dt / T_b per period beyond
the incoming law's own change, and the incoming law's change is that of a C² path. In the
tests every per-sample step through a handover stays below :data:`HANDOVER_STEP_BOUND`
(0.25 N·m per 1 ms; ≈ 0.12 observed) while the same scenario with T_b = T_r = 0 (a hard
switch) steps by up to ~20 N·m.

The position integrator runs only in position mode (frozen in force mode: no wind-up while
the user holds the leg); the adaptation runs only in force mode. Modes, latched sides,
integrators, offsets, re-entry paths, K(t) and the filters all live in the explicit
``state`` array (``S_*`` layout); INTERNALS exposes mode, δ, σ, F_t, γ, K(t), b and a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numba as nb
import numpy as np
from numba import types

from exocore.controllers.base import (
    AUX_FORCE,
    AUX_FORCE_REF,
    AUX_FORCE_REF_RATE,
    CONTROLLER_SIG,
    CompiledController,
    gain,
    validate_gains,
)
from exocore.controllers.spec import ControllerSpec
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import P_B1, P_B2, TwoLinkParams, model_entries
from exocore.validation import ConfigError

NAME = "hybrid"
INTERNALS = ("mode1", "mode2", "delta1", "delta2", "sigma1", "sigma2", "F_ref1", "F_ref2",
             "gamma1", "gamma2", "K1_1", "K1_2", "K2_1", "K2_2", "blend1", "blend2",
             "a1", "a2")

#: Torque step per 1 ms sample [N·m] every handover is held to in the tests (module
#: docstring: a bumpless handover adds no step of its own).
HANDOVER_STEP_BOUND = 0.25

POSITION_MODE, FORCE_MODE = 0.0, 1.0

# --- state layout (per-joint pairs at k, k+1) -------------------------------------------------
S_MODE = 0  # 0 position, 1 force
S_INT = 2  # [rad·s] ∫δ dt of (11)
S_BLEND = 4  # [rad/s²] bumpless offset b
S_K1 = 6  # [1/s²] K1(t)
S_K2 = 8  # [1/s] K2(t)
S_GAMMA = 10  # γ at the previous sample (floored)
S_F_PREV = 12  # [N·m] measured F at the previous sample
S_FDOT = 14  # [N·m/s] filtered Ḟ
S_REF_RATE_PREV = 16  # [N·m/s] Ė of the envelope at the previous sample
S_REF_ACC = 18  # [N·m/s²] filtered Ë
S_SIDE = 20  # ±1: the side the user pushed on when force mode was entered
S_INIT = 22  # 0 until the first sample has initialised the filters
S_SWITCHES = 23  # handovers so far (both joints, both ways)
S_RE_POS = 24  # [rad] δ at the last return to position mode (re-entry start)
S_RE_VEL = 26  # [rad/s] δ̇ at that instant
S_RE_ACC = 28  # [rad/s²] δ̈ at that instant
S_RE_TIME = 30  # [s] time since that instant
S_E_NEXT = 32  # [rad] e of this sample, integrated into S_INT once τ is known (0 in force mode)
N_STATE = 34

# --- packed gains layout ----------------------------------------------------------------------
G_KP, G_KD, G_KI = 0, 2, 4
G_SIGN = 6
G_C = 7
G_K1S, G_K2S = 9, 11
G_KMAX, G_ALPHA, G_RHO, G_SCALE = 13, 14, 15, 16
G_FUP, G_FLO = 17, 19
G_MARGIN, G_BAND, G_HYST, G_GON, G_GMIN, G_TB, G_TF, G_TR, G_AGREE = range(21, 30)
G_P12, G_P22, G_WN = 30, 32, 34
G_K2MAX = 36  # [1/s] upper bound of K2(t) per joint: min(k_max·K̄2*, κ*/(c·B_n))
G_TLIM = 38  # [N·m] actuator limit per joint for the integral's anti-windup (0: none)
N_GAINS = 40


@dataclass(frozen=True, slots=True)
class HybridGains:
    # Position law (11).
    kp: tuple[float, float] = gain((300.0, 300.0), 0.0, 1e5, "1/s²",
                                   "proportional gain of (11) per joint")
    kd: tuple[float, float] = gain((30.0, 30.0), 0.0, 1e3, "1/s",
                                   "derivative gain of (11) per joint")
    ki: tuple[float, float] = gain((1000.0, 1000.0), 0.0, 1e6, "1/s³",
                                   "integral gain of (11) per joint (k_d k_p > k_i)")
    printed_sign: bool = False  # True: (11) as printed (positive feedback; demonstration only)
    torque_limit: tuple[float, float] = gain(
        (0.0, 0.0), 0.0, 1e4, "N·m",
        "actuator limit per joint: the integral of (11) stops while the command is beyond it "
        "and the error would push it further (anti-windup; 0: none, paper 002 as printed; a "
        "session with a user strapped in gives its device's limits)")
    # Force law (14) and its gain adaptation (16)–(17).
    compliance: tuple[float, float] = gain((1.0 / 80.0, 1.0 / 50.0), 1e-4, 1.0, "rad/(N·m)",
                                           "user's nominal compliance c mapping force error "
                                           "to joint displacement in (14)")
    K1_star: tuple[float, float] = gain((225.0, 225.0), 1e-2, 1e5, "1/s²",
                                        "K1* of (15)–(16): stiffness of the force loop")
    K2_star: tuple[float, float] = gain((30.0, 30.0), 1e-2, 1e3, "1/s",
                                        "K2* of (15)–(16): damping of the force loop for a "
                                        "massless spring user; the law uses at most "
                                        "rate_margin/(c·coupling_damping)")
    coupling_damping: tuple[float, float] = gain(
        (46.0, 4.8), 0.0, 1e4, "N·m·s/rad",
        "B_n: joint damping of the coupling the force is measured through (the cuffs); the "
        "force-rate term feeds back c·K2·B_n times the last acceleration")
    rate_margin: float = gain(0.5, 0.01, 0.95, "",
                              "κ*: c·K2(t)·B_n is kept at or below this (< 1, the "
                              "stability condition of the force-rate term)")
    k_max_ratio: float = gain(4.0, 1.0, 100.0, "", "upper bound of K(t) as a multiple of K*")
    alpha: float = gain(2.0, 1e-3, 100.0, "1/s", "α of (16): decay rate of K − K*")
    adapt_rate: float = gain(1.0, 0.0, 1e3, "1/s", "ρ: adaptation rate of K(t) in (16)")
    force_scale: float = gain(1.0, 1e-3, 100.0, "N·m", "σ_s: force error normalising (16)")
    # Constraint (12), (18) and the handover.
    force_upper: tuple[float, float] = gain((15.0, 12.0), 0.1, 200.0, "N·m",
                                            "F⁺ of (12): upper interaction-torque bound")
    force_lower: tuple[float, float] = gain((-15.0, -12.0), -200.0, -0.1, "N·m",
                                            "F⁻ of (12): lower interaction-torque bound")
    reference_margin: float = gain(0.3, 0.0, 0.9, "",
                                   "the tracked reference is clipped to (1 − m)·[F⁻, F⁺]")
    band: float = gain(1.5, 0.05, 100.0, "N·m",
                       "w: force mode when |F| > E = √(F*² + w²) (F crosses the reference)")
    hysteresis: float = gain(1.0, 0.0, 100.0, "N·m",
                             "h: back to position mode when the push falls below E − h (< w)")
    agree_margin: float = gain(0.02, 0.0, 10.0, "rad",
                               "back to position mode when the trajectory lies this far on "
                               "the side the user pushes towards")
    gamma_on: float = gain(0.3, 0.0, 1.0, "", "handover to force mode when γ ≤ gamma_on")
    gamma_min: float = gain(0.05, 1e-4, 1.0, "", "floor of γ in (16)")
    blend_time: float = gain(0.1, 0.0, 5.0, "s",
                             "T_b: decay time of the bumpless offset (0: hard switch)")
    force_filter: float = gain(0.005, 0.0, 1.0, "s",
                               "time constant of the filters on Ḟ and F̈*")
    reentry_time: float = gain(0.5, 0.0, 10.0, "s",
                               "T_r: back in position mode, the error left by force mode "
                               "decays critically damped with this time constant (0: none)")

    def __post_init__(self) -> None:
        validate_gains(self)
        for j in range(2):
            if self.ki[j] > 0.0 and not self.kd[j] * self.kp[j] > self.ki[j]:
                raise ConfigError("ki", f"ki[{j}] = {self.ki[j]:g} 1/s³ must be below "
                                        f"kd[{j}]·kp[{j}] = {self.kd[j] * self.kp[j]:g} for "
                                        "the PID error dynamics of (11) to be stable")
        if not self.hysteresis < self.band:
            raise ConfigError("hysteresis", f"hysteresis = {self.hysteresis:g} N·m must be "
                                            f"below band = {self.band:g} N·m, so the release "
                                            "threshold E − h stays positive")
        if self.gamma_on >= 1.0:
            raise ConfigError("gamma_on", "gamma_on must be below 1 (γ = 1 at F = 0, so "
                                          "gamma_on ≥ 1 would force the force mode always)")

    @property
    def rate_gain_bound(self) -> tuple[float, float]:
        """[1/s] the largest K2 the force-rate condition allows, κ*/(c·B_n) (inf: B_n = 0)."""
        out = [math.inf if b == 0.0 else self.rate_margin / (c * b)
               for c, b in zip(self.compliance, self.coupling_damping, strict=True)]
        return out[0], out[1]

    @property
    def rate_gain(self) -> tuple[float, float]:
        """[1/s] K̄2* = min(K2*, κ*/(c·B_n)): the K2 the law starts each force phase with."""
        b = self.rate_gain_bound
        return min(self.K2_star[0], b[0]), min(self.K2_star[1], b[1])

    @property
    def rate_loop_gain(self) -> tuple[float, float]:
        """c·K̄2*·B_n per joint: the force-rate term's one-sample loop gain (≤ κ* < 1)."""
        k2 = self.rate_gain
        return (self.compliance[0] * k2[0] * self.coupling_damping[0],
                self.compliance[1] * k2[1] * self.coupling_damping[1])


class CuffGeometry(Protocol):
    """What :func:`cuff_joint_damping` reads (e.g. a
    :class:`~exocore.models.virtual_user.CuffParams`)."""

    @property
    def proximal_position(self) -> float: ...  # [m] along link 1

    @property
    def distal_position(self) -> float: ...  # [m] along link 2

    @property
    def damping(self) -> tuple[float, float]: ...  # [N·s/m] (proximal, distal)


def cuff_joint_damping(cuffs: CuffGeometry, l1: float) -> tuple[float, float]:
    """B_n for two Cartesian cuffs: the largest joint damping they put on each joint
    [N·m·s/rad] (hip, knee) — the ``coupling_damping`` a session gives the controller.

    A cuff at distance d along a link is a Cartesian damper c_c; in joint space it is
    c_c JᵀJ. The proximal cuff (d1 on link 1, of length ``l1``) gives c_p d1² on joint 1;
    the distal one (d2 on link 2) gives c_d (l1² + d2² + 2 l1 d2 cos q2) on joint 1 — largest
    at q2 = 0, which we take, so the condition holds over the whole ROM — and c_d d2² on
    joint 2. The off-diagonal c_d (d2² + l1 d2 cos q2) is left out: each joint's force-rate
    term is bounded on its own, with the margin κ* < 1 to spare.
    """
    cp, cd = cuffs.damping
    d1, d2 = cuffs.proximal_position, cuffs.distal_position
    return float(cp * d1**2 + cd * (l1 + d2) ** 2), float(cd * d2**2)


def lyapunov_p(k1_star: float, k2_star: float) -> np.ndarray:
    """P̂ of (16) for one joint: (A − BK̂*)ᵀP̂ + P̂(A − BK̂*) = −I, normalised (docstring)."""
    two_zeta = k2_star / math.sqrt(k1_star)
    p12 = 0.5
    p22 = 1.0 / two_zeta
    p11 = p22 + 0.5 * two_zeta
    return np.array([[p11, p12], [p12, p22]])


def pack_gains(g: HybridGains) -> np.ndarray:
    out = np.zeros(N_GAINS)
    out[G_KP:G_KP + 2] = g.kp
    out[G_KD:G_KD + 2] = g.kd
    out[G_KI:G_KI + 2] = g.ki
    out[G_SIGN] = 1.0 if g.printed_sign else 0.0
    out[G_C:G_C + 2] = g.compliance
    out[G_K1S:G_K1S + 2] = g.K1_star
    k2 = g.rate_gain
    bound = g.rate_gain_bound
    out[G_K2S:G_K2S + 2] = k2
    out[G_KMAX], out[G_ALPHA] = g.k_max_ratio, g.alpha
    out[G_RHO], out[G_SCALE] = g.adapt_rate, g.force_scale
    out[G_FUP:G_FUP + 2] = g.force_upper
    out[G_FLO:G_FLO + 2] = g.force_lower
    out[G_MARGIN], out[G_BAND], out[G_HYST] = g.reference_margin, g.band, g.hysteresis
    out[G_GON], out[G_GMIN] = g.gamma_on, g.gamma_min
    out[G_TB], out[G_TF], out[G_TR] = g.blend_time, g.force_filter, g.reentry_time
    out[G_AGREE] = g.agree_margin
    out[G_TLIM:G_TLIM + 2] = g.torque_limit
    for j in range(2):
        p = lyapunov_p(g.K1_star[j], k2[j])
        out[G_P12 + j], out[G_P22 + j] = p[0, 1], p[1, 1]
        out[G_WN + j] = math.sqrt(g.K1_star[j])
        out[G_K2MAX + j] = min(g.k_max_ratio * k2[j], bound[j])
    return out


def make_state(g: HybridGains) -> np.ndarray:
    s = np.zeros(N_STATE)
    s[S_K1:S_K1 + 2] = g.K1_star
    s[S_K2:S_K2 + 2] = g.rate_gain
    s[S_GAMMA:S_GAMMA + 2] = 1.0
    return s


_f8 = types.float64
_arr = types.float64[::1]


@nb.njit(_f8(_f8, _f8, _f8, _f8), **KERNEL_OPTIONS)
def constraint_gamma(f: float, upper: float, lower: float, floor: float) -> float:
    """γ of (18), floored: (F⁺ − F)/F⁺ · (F⁻ − F)/F⁻, at least ``floor``."""
    return max((upper - f) / upper * ((lower - f) / lower), floor)


@nb.njit(_f8(types.int64, _f8, _f8, _f8, _f8, _f8, _f8, _f8, _f8, _f8, _arr, _arr, _arr),
         **KERNEL_OPTIONS)
def _joint(j, dt, qj, qdj, qref, qdref, qddref, f, fref, fref_rate, gains, state, internals):  # type: ignore[no-untyped-def]
    """One joint: filters, mode logic, both laws, bumpless offset, adaptation; returns a_j."""
    upper, lower = gains[G_FUP + j], gains[G_FLO + j]
    tf = gains[G_TF]
    filt = dt / (tf + dt)
    # Measured force rate and reference acceleration: filtered backward differences.
    state[S_FDOT + j] += filt * ((f - state[S_F_PREV + j]) / dt - state[S_FDOT + j])
    state[S_F_PREV + j] = f
    # The envelope E = √(F*² + w²) (a smooth |F*| + w) and its rate; the acceleration
    # is a filtered difference of the rate (unsigned, so a sign latch cannot spike it).
    w = gains[G_BAND]
    env = math.sqrt(fref * fref + w * w)
    env_rate = fref * fref_rate / env
    state[S_REF_ACC + j] += filt * ((env_rate - state[S_REF_RATE_PREV + j]) / dt
                                    - state[S_REF_ACC + j])
    state[S_REF_RATE_PREV + j] = env_rate
    gamma = constraint_gamma(f, upper, lower, gains[G_GMIN])

    # Mode logic (hysteresis). Entering force mode latches the side the user pushes on and
    # resets K to K*.
    mode = state[S_MODE + j]
    switch = False
    if mode == POSITION_MODE:
        side = -1.0 if f < 0.0 else 1.0
        if abs(f) > env or gamma <= gains[G_GON]:
            switch = True
            state[S_SIDE + j] = side
            state[S_K1 + j] = gains[G_K1S + j]
            state[S_K2 + j] = gains[G_K2S + j]
    else:
        side = state[S_SIDE + j]
    # The target on that side, E − h/2, kept inside (F⁻, F⁺) with the margin.
    hyst = gains[G_HYST]
    m = gains[G_MARGIN]
    cap = (1.0 - m) * (upper if side > 0.0 else -lower)
    env_c, env_c_rate, env_c_acc = env - 0.5 * hyst, env_rate, state[S_REF_ACC + j]
    if env_c > cap:
        env_c, env_c_rate, env_c_acc = cap, 0.0, 0.0
    delta = qref - qj
    delta_dot = qdref - qdj
    # Release: the user eased off, or the trajectory now lies where the user pushes and the
    # push is back near the target, below E − h/4 (entering needs |F| > E = target + h/2:
    # without a gap an agreeing push above E would hand over and back every sample); never
    # while F is within γ_on of a bound — there the constraint keeps force mode.
    if mode == FORCE_MODE and gamma > gains[G_GON] and (
            side * f < env_c - 0.5 * hyst
            or (side * delta > gains[G_AGREE] and side * f < env_c + 0.25 * hyst)):
        switch = True
    sigma = side * env_c - f
    sigma_dot = side * env_c_rate - state[S_FDOT + j]
    fc_acc = side * env_c_acc
    fc = side * env_c

    k1, k2 = state[S_K1 + j], state[S_K2 + j]
    c = gains[G_C + j]
    a_force = -c * (k1 * sigma + k2 * sigma_dot + fc_acc)
    if switch and mode == FORCE_MODE:
        # Back to position mode: the re-entry path starts at the present error, its rate
        # and the acceleration error the outgoing command gives (q̈ = a, nominally).
        state[S_RE_POS + j] = delta
        state[S_RE_VEL + j] = delta_dot
        state[S_RE_ACC + j] = qddref - (a_force + state[S_BLEND + j])
        state[S_RE_TIME + j] = 0.0
    # Re-entry path δ_r(τ) = (A + Bτ) e^{−λτ} + (D/2) τ² e^{−μτ}, λ = 1/T_r, μ = 1/T_b: the
    # slow part matches δ and δ̇ at τ = 0, the fast part the acceleration error (it moves
    # δ_r by at most 0.14 D T_b², a fraction of a degree).
    d_r, dd_r, ddd_r = 0.0, 0.0, 0.0
    tr = gains[G_TR]
    if tr > 0.0 and state[S_RE_TIME + j] < 60.0 * tr:
        lam = 1.0 / tr
        tau_r = state[S_RE_TIME + j]
        d0, v0 = state[S_RE_POS + j], state[S_RE_VEL + j]
        pb = v0 + lam * d0
        ex = math.exp(-lam * tau_r)
        d_r = (d0 + pb * tau_r) * ex
        dd_r = (v0 - lam * pb * tau_r) * ex
        ddd_r = -2.0 * lam * dd_r - lam * lam * d_r
        if gains[G_TB] > 0.0:
            mu = 1.0 / gains[G_TB]
            dd0 = state[S_RE_ACC + j] + 2.0 * lam * v0 + lam * lam * d0
            fx = dd0 * math.exp(-mu * tau_r)
            d_r += 0.5 * tau_r * tau_r * fx
            dd_r += (tau_r - 0.5 * mu * tau_r * tau_r) * fx
            ddd_r += (1.0 - 2.0 * mu * tau_r + 0.5 * mu * mu * tau_r * tau_r) * fx
    e = delta - d_r
    e_dot = delta_dot - dd_r
    pid = gains[G_KP + j] * e + gains[G_KD + j] * e_dot + gains[G_KI + j] * state[S_INT + j]
    a_pos = qddref - ddd_r + (-pid if gains[G_SIGN] != 0.0 else pid)
    tb = gains[G_TB]
    if switch:
        state[S_SWITCHES] += 1.0
        if mode == POSITION_MODE:
            state[S_BLEND + j] += a_pos - a_force
            mode = FORCE_MODE
        else:
            state[S_BLEND + j] += a_force - a_pos
            mode = POSITION_MODE
        state[S_MODE + j] = mode
    if tb <= 0.0:
        state[S_BLEND + j] = 0.0
    blend = state[S_BLEND + j]
    a = (a_force if mode == FORCE_MODE else a_pos) + blend

    # Updates for the next period.
    if mode == FORCE_MODE:
        # (16): homogeneous part exactly, forcing term by explicit Euler, then projection.
        k1s, k2s = gains[G_K1S + j], gains[G_K2S + j]
        decay = math.sqrt(state[S_GAMMA + j] / gamma) * math.exp(-0.5 * gains[G_ALPHA] * dt)
        e1 = sigma / gains[G_SCALE]
        e2 = sigma_dot / (gains[G_SCALE] * gains[G_WN + j])
        drive = gains[G_RHO] * (gains[G_P12 + j] * e1 + gains[G_P22 + j] * e2) / gamma
        k1 = k1s + (k1 - k1s) * decay + dt * drive * k1s * e1
        k2 = k2s + (k2 - k2s) * decay + dt * drive * k2s * e2
        state[S_K1 + j] = min(max(k1, k1s), gains[G_KMAX] * k1s)
        state[S_K2 + j] = min(max(k2, k2s), gains[G_K2MAX + j])
        state[S_E_NEXT + j] = 0.0
    else:
        # ∫e dt is advanced by the kernel once τ is known (anti-windup, module docstring).
        state[S_E_NEXT + j] = e
        state[S_RE_TIME + j] += dt
    state[S_GAMMA + j] = gamma
    if tb > 0.0:
        state[S_BLEND + j] = blend * math.exp(-dt / tb)

    internals[0 + j] = mode
    internals[2 + j] = delta
    internals[4 + j] = sigma
    internals[6 + j] = fc
    internals[8 + j] = gamma
    internals[10 + j] = state[S_K1 + j]
    internals[12 + j] = state[S_K2 + j]
    internals[14 + j] = blend
    internals[16 + j] = a
    return a


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def hybrid_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    if state[S_INIT] == 0.0:
        for j in range(2):
            f = aux[AUX_FORCE + j]
            state[S_F_PREV + j] = f
            state[S_FDOT + j] = 0.0
            fr = aux[AUX_FORCE_REF + j]
            w = gains[G_BAND]
            state[S_REF_RATE_PREV + j] = fr * aux[AUX_FORCE_REF_RATE + j] / math.sqrt(fr * fr
                                                                                      + w * w)
            state[S_REF_ACC + j] = 0.0
            state[S_GAMMA + j] = constraint_gamma(f, gains[G_FUP + j], gains[G_FLO + j],
                                                  gains[G_GMIN])
        state[S_INIT] = 1.0
    a1 = _joint(0, dt, q[0], qd[0], ref[0], ref[2], ref[4], aux[AUX_FORCE],
                aux[AUX_FORCE_REF], aux[AUX_FORCE_REF_RATE], gains, state, internals)
    a2 = _joint(1, dt, q[1], qd[1], ref[1], ref[3], ref[5], aux[AUX_FORCE + 1],
                aux[AUX_FORCE_REF + 1], aux[AUX_FORCE_REF_RATE + 1], gains, state, internals)
    m11, m12, m22, h, g1, g2 = model_entries(q[0], q[1], nominal)
    tau[0] = (m11 * a1 + m12 * a2 + h * qd[1] * qd[0] + h * (qd[0] + qd[1]) * qd[1] + g1
              + nominal[P_B1] * qd[0] - aux[AUX_FORCE])
    tau[1] = (m12 * a1 + m22 * a2 - h * qd[0] * qd[0] + g2 + nominal[P_B2] * qd[1]
              - aux[AUX_FORCE + 1])
    # The integral of (11), with conditional integration against the actuator limit: while
    # |τ_j| exceeds it and e_j would push τ_j further out, ∫e_j holds (module docstring).
    # The integral enters a_j with the law's sign, and τ_j grows with a_j (M0 is positive
    # definite, m_jj > 0), so "further out" is sign(e_j)·sign(law) = sign(τ_j).
    law = -1.0 if gains[G_SIGN] != 0.0 else 1.0
    for j in range(2):
        e = state[S_E_NEXT + j]
        lim = gains[G_TLIM + j]
        if lim > 0.0 and abs(tau[j]) > lim and law * e * tau[j] > 0.0:
            continue
        state[S_INT + j] += e * dt
    # Saturation-aware command: with the actuator's limits known the law asks for no more
    # than the actuator gives (module docstring, "Anti-windup of (11)"); the integral's
    # condition above was judged on the law's own demand.
    for j in range(2):
        lim = gains[G_TLIM + j]
        if lim > 0.0:
            tau[j] = min(max(tau[j], -lim), lim)


def make(gains: HybridGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, hybrid_kernel, INTERNALS, pack_gains,
                              make_state)


def spec() -> ControllerSpec:
    """The catalogue entry."""
    return ControllerSpec(NAME, HybridGains, make,
                          "hybrid position–force: PID (11) handing over to constrained "
                          "adaptive force control (14)–(18) (paper 002)")
