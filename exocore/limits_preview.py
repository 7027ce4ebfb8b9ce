"""The limits a session configuration would violate, known before it runs (the server's preview).

:func:`preview_limits` takes a :class:`~exocore.session.SessionConfig` (and, optionally, the
torque caps a clinician set for this patient) and returns every limit the session would break,
each as a :class:`LimitViolation` (field, value, limit, unit, message). It is pure: no clock,
no files; the same configuration gives the same answer.

Two parts. The *static* checks below (inverse dynamics along the reference, ROM clearance)
cost ~1/20 of a simulation and need no controller. The *rehearsal* (``closed_loop=True``,
the default) then runs the exact configuration — patient model, routine, controller and
gains, sensors and observer, seed — through the offline simulator
(:func:`exocore.session.run_session`) and judges what the controller would do on that leg
against the actuator, the patient's caps, the braking margin and the clinical targets. A
caller that has already simulated the configuration (the server's preview, the sweep) passes
its :class:`~exocore.session.SessionResult` as ``rehearsal`` and nothing is run twice.

What it checks, and how:

* **refused** — the configuration cannot be built at all (:func:`exocore.session.build_session`
  raises): a patient the device cannot fit, a ROM with no room once the braking margin is kept
  free, … The violation names the field the refusal names.
* **saturation** — the *predicted peak torque* per joint against the actuator's limit. The
  prediction is the inverse dynamics of the patient's own (lumped, true) model along the whole
  session trajectory (lead-in, routine, lead-out),

      τ(t) = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d) + B q̇_d          (paper 001 eq. 4)

  plus the bound of a known disturbance (paper 001's d(t): 0.72 / 0.55 N·m). It is what any
  controller must deliver on average to follow the reference; a controller that tracks adds
  transients on top, so a prediction above the limit is a saturation the run *will* have
  (the sweep's worst patient, 110 kg at 1.56 m with 22.8 % model error, is predicted here at
  about the 25.8 N·m its ANTSMC run commanded, against the 20 N·m actuators).
  Decision: the prediction uses the true patient model, not the controller's nominal one —
  the actuator carries the real leg, whatever the controller believes. Spasms, a resisting
  or intending virtual user, friction and the SEA springs' transients are not predicted
  (they are stated in :attr:`PreviewResult.not_predicted`).
* **patient_cap** — the same predicted peak against the caps the clinician set for this
  patient (``patient_torque_caps``, N·m per joint, e.g. after a fracture).
* **rom_margin** — the reference's closest approach to each end of the patient's ROM
  (patient ∩ device) against the braking margin ``rom_margin`` that must stay free. The
  routine is fitted inside the margins by construction, so this catches a measured start pose
  inside the braking zone (the lead-in starts there) and paper-condition runs, whose
  trajectories are the papers' own.

Rehearsal checks (``closed_loop=True`` or a ``rehearsal`` given), over the session's metrics
window, per joint the worse leg:

* **tracking** — MAE above :data:`MAE_TARGET` (0.5°), **chattering** — the commanded
  torque's total variation per second above :data:`CHATTER_TARGET` (250 N·m/s): the clinical
  targets. Decision: these are violations, not warnings. A default controller
  cannot meet them on every plausible patient — the clinical ANTSMC misses them on legs
  with ≥ 20 % model error, where the gain its adaptation would need to track the error
  makes its torque chatter (README, "Report card") — and a patient the controller cannot
  track smoothly must be known before the session, not found out by the patient. Neither
  is a safety limit (the supervisor's tracking-error limit is far wider):
  :attr:`PreviewResult.safe` is true when only these are violated, and the caller decides
  whether they block a start.
* **saturation** / **patient_cap** — the rehearsal's peak *commanded* torque reaching the
  actuator limit (or the patient's cap), reported when the static prediction did not
  already flag that joint: the controller's transients come on top of the inverse dynamics.
  A command at the limit counts — a law that clips its own command at the actuator limit
  (the hybrid) is then saturated, not compliant.
* **rom_margin** — the leg went deeper than :data:`ROM_DEPTH_FRACTION` of the braking margin
  into it (the sweep's failure criterion), when the reference itself did not.
* **divergence** — the rehearsal's state went non-finite.

The static checks evaluate the trajectory every :data:`PREVIEW_STEP` (5 ms): the references
are C² and slow (≤ 30 °/s lead-ins, ≥ 1 s cycles), so the sampled peak is within a fraction
of a percent of the continuous one and they cost ~1/20 of a simulation; the rehearsal costs
one simulation (``closed_loop=False`` skips it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from exocore.metrics import window_mask
from exocore.models.two_link import TwoLinkParams
from exocore.routines.reference_kernel import session_reference
from exocore.session.config import SessionConfig
from exocore.session.plan import SessionPlan, build_session
from exocore.session.result import SessionResult, run_session
from exocore.validation import ConfigError, check_pair

PREVIEW_STEP = 5e-3  # [s] reference sampling of the preview
#: Peak of paper 001's disturbance d(t) = [0.72 sin 10t sin t, 0.55 sin 25t cos 2t] [N·m].
PAPER_DISTURBANCE_PEAK = (0.72, 0.55)
#: Predictions within this fraction of a limit are reported as warnings (``near``), not
#: violations: the controller's transients come on top of the prediction.
NEAR_FRACTION = 0.9

#: The clinical targets a rehearsal is judged against (the report card's rule reads the same
#: numbers).
MAE_TARGET = math.radians(0.5)  # [rad]
CHATTER_TARGET = 250.0  # [N·m/s]
#: A run fails its ROM margin when a joint goes deeper than this share of the braking margin
#: into it (the rehearsal's and the sweep's criterion). The reference stops at the margin's
#: edge (the routine is fitted inside it), so any tracking error near an end touches it;
#: beyond half of it the supervisor's braking distance is no longer there.
ROM_DEPTH_FRACTION = 0.5

Kind = Literal["refused", "saturation", "patient_cap", "rom_margin", "tracking",
               "chattering", "divergence"]
#: Kinds that are safety limits (the actuator, the patient's caps, the braking margin, a
#: configuration that cannot be built or a loop that diverges) and kinds that are the clinical
#: targets (quality, not safety): :attr:`PreviewResult.safe` ignores the latter, so a caller
#: can refuse a start on the first and only warn on the second.
SAFETY_KINDS = ("refused", "saturation", "patient_cap", "rom_margin", "divergence")
TARGET_KINDS = ("tracking", "chattering")


@dataclass(frozen=True, slots=True)
class LimitViolation:
    """One limit the configuration would break (``severity = "violation"``) or come close to
    (``"warning"``: above :data:`NEAR_FRACTION` of it)."""

    kind: Kind
    field: str  # the configuration field or joint it concerns, e.g. "torque.hip"
    value: float  # predicted value (SI; NaN for a refusal)
    limit: float  # the limit it is compared with (SI; NaN for a refusal)
    unit: str
    message: str
    severity: Literal["violation", "warning"] = "violation"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "field": self.field,
                "value": None if math.isnan(self.value) else self.value,
                "limit": None if math.isnan(self.limit) else self.limit,
                "unit": self.unit, "message": self.message, "severity": self.severity}


@dataclass(frozen=True, slots=True)
class PreviewResult:
    """Every violation and warning, and the predictions they were judged on."""

    violations: tuple[LimitViolation, ...]
    joints: tuple[str, ...] = ()
    predicted_peak_torque: tuple[float, ...] = ()  # [N·m] per joint
    torque_limits: tuple[float, ...] = ()  # [N·m] actuator, per joint
    rom_clearance: tuple[float, ...] = ()  # [rad] closest approach to a ROM end, per joint
    not_predicted: tuple[str, ...] = field(default_factory=tuple)
    #: The rehearsal's figures per joint (worse leg; empty without a rehearsal): MAE [rad],
    #: chattering [N·m/s], peak commanded torque [N·m], deepest into the braking margin [rad].
    rehearsed: bool = False
    rehearsal_mae: tuple[float, ...] = ()
    rehearsal_chattering: tuple[float, ...] = ()
    rehearsal_peak_torque: tuple[float, ...] = ()
    rehearsal_rom_depth: tuple[float, ...] = ()

    @property
    def ok(self) -> bool:
        """True when no limit is violated (warnings allowed)."""
        return not any(v.severity == "violation" for v in self.violations)

    @property
    def safe(self) -> bool:
        """True when no *safety* limit (:data:`SAFETY_KINDS`) is violated; a session may miss
        the clinical targets (:data:`TARGET_KINDS`) and still be safe."""
        return not any(v.severity == "violation" and v.kind in SAFETY_KINDS
                       for v in self.violations)

    def kinds(self) -> tuple[str, ...]:
        """The kinds of the violations (not warnings), in order, without repeats."""
        out: list[str] = []
        for v in self.violations:
            if v.severity == "violation" and v.kind not in out:
                out.append(v.kind)
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "safe": self.safe,
                "violations": [v.to_dict() for v in self.violations],
                "joints": list(self.joints),
                "predicted_peak_torque": list(self.predicted_peak_torque),
                "torque_limits": list(self.torque_limits),
                "rom_clearance": list(self.rom_clearance),
                "not_predicted": list(self.not_predicted),
                "rehearsed": self.rehearsed,
                "rehearsal_mae": list(self.rehearsal_mae),
                "rehearsal_chattering": list(self.rehearsal_chattering),
                "rehearsal_peak_torque": list(self.rehearsal_peak_torque),
                "rehearsal_rom_depth": list(self.rehearsal_rom_depth)}


def inverse_dynamics(params: TwoLinkParams, ref: np.ndarray) -> np.ndarray:
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) + B q̇ along a reference (N, 6) → (N, 2) [N·m]
    (the model of :mod:`exocore.models.two_link`, reflected inertia and damping included)."""
    q1, q2, v1, v2, a1, a2 = (ref[:, i] for i in range(6))
    p = params
    beta = q2 + p.alpha
    cb, sb = np.cos(beta), np.sin(beta)
    phi1 = q1 + p.base_pitch
    k = p.m2 * p.l1 * p.lc2
    m22 = p.I2 + p.m2 * p.lc2 ** 2
    m12 = m22 + k * cb
    m11 = p.I1 + p.m1 * p.lc1 ** 2 + m22 + p.m2 * p.l1 ** 2 + 2.0 * k * cb + p.Jr1
    h = -k * sb
    g2 = p.g * p.m2 * p.lc2 * np.sin(phi1 + beta)
    g1 = p.g * (p.m1 * p.lc1 + p.m2 * p.l1) * np.sin(phi1) + g2
    tau1 = m11 * a1 + m12 * a2 + h * v2 * v1 + h * (v1 + v2) * v2 + g1 + p.b1 * v1
    tau2 = m12 * a1 + (m22 + p.Jr2) * a2 - h * v1 * v1 + g2 + p.b2 * v2
    return np.stack([tau1, tau2], axis=1)


def _not_predicted(config: SessionConfig) -> tuple[str, ...]:
    out = []
    if config.disturbance == "spasm":
        out.append("spasm disturbance pulses (random)")
    if config.disturbance == "table":
        out.append("the tabulated disturbance is added at its sampled peak")
    if config.user not in ("none", "follow"):
        out.append(f"the virtual user's own torque ({config.user})")
    if config.plant == "sea":
        out.append("series-elastic spring transients")
    if config.effects.friction.enabled:
        out.append("joint friction")
    return tuple(out)


def preview_plan(plan: SessionPlan,
                 patient_torque_caps: tuple[float, float] | None = None, *,
                 rehearsal: SessionResult | None = None) -> PreviewResult:
    """:func:`preview_limits` of an already built plan: the static checks, and the rehearsal
    checks when ``rehearsal`` (this plan's :func:`~exocore.session.run_session` result) is
    given — the sweep passes the run it has just made."""
    cfg = plan.config
    caps = (None if patient_torque_caps is None
            else check_pair("patient_torque_caps", patient_torque_caps, 0.0, 500.0, "N·m"))
    if rehearsal is not None and rehearsal.plan is not plan and rehearsal.plan.config != cfg:
        raise ConfigError("rehearsal", "the rehearsal was run for a different configuration")
    device = plan.device
    names = device.joint_names
    limits = device.torque_limits
    n = max(2, math.ceil(plan.duration / PREVIEW_STEP) + 1)
    t = np.linspace(0.0, plan.duration, n)
    dist_peak = np.zeros(2)
    if cfg.disturbance == "paper":
        dist_peak = np.array(PAPER_DISTURBANCE_PEAK)
    elif cfg.disturbance == "table" and plan.disturbance is not None:
        dist_peak = np.abs(plan.disturbance.evaluate(t)).max(axis=0)
    peaks = np.zeros(2)
    clearance = np.full(2, np.inf)
    rom_lo, rom_hi = _patient_rom(cfg, plan)
    for lp in plan.legs:
        ref = session_reference(lp.trajectory, t)
        # The actuator acts against the disturbance's worst sign: add its bound.
        tau = np.abs(inverse_dynamics(lp.plant, ref)).max(axis=0) + dist_peak
        peaks = np.maximum(peaks, tau)
        q = ref[:, 0:2]
        clearance = np.minimum(clearance, np.minimum(q.min(axis=0) - rom_lo,
                                                     rom_hi - q.max(axis=0)))
    out: list[LimitViolation] = []
    for j, name in enumerate(names):
        out.extend(_against(peaks[j], float(limits[j]), "saturation", f"torque.{name}",
                            f"{name}: the session needs a predicted {peaks[j]:.1f} N·m, "
                            f"the actuator gives {limits[j]:.1f} N·m"))
        if caps is not None:
            out.extend(_against(peaks[j], caps[j], "patient_cap",
                                f"patient_torque_caps[{j}]",
                                f"{name}: the session needs a predicted {peaks[j]:.1f} N·m, "
                                f"above this patient's cap of {caps[j]:.1f} N·m"))
        if clearance[j] < cfg.rom_margin - 1e-9:
            out.append(LimitViolation(
                "rom_margin", f"rom.{name}", float(clearance[j]), cfg.rom_margin, "rad",
                f"{name}: the reference comes within {math.degrees(clearance[j]):.1f}° of the "
                f"end of the range of motion; {math.degrees(cfg.rom_margin):.1f}° must stay "
                "free for braking"))
    static = PreviewResult(tuple(out), names, tuple(float(x) for x in peaks),
                           tuple(float(x) for x in limits),
                           tuple(float(x) for x in clearance), _not_predicted(cfg))
    if rehearsal is None:
        return static
    return _judge_rehearsal(static, plan, rehearsal, caps)


def rehearsal_figures(result: SessionResult) -> dict[str, dict[str, float]]:
    """Per device joint, the worse leg's ``mae``, ``chattering``, ``torque_peak`` (from the
    session's metrics) and ``rom_depth`` (:func:`rom_depth`) — SI; what the rehearsal is
    judged on and the sweep's rows keep."""
    names = result.plan.device.joint_names
    depth = rom_depth(result)
    out: dict[str, dict[str, float]] = {}
    for j, name in enumerate(names):
        legs = [m for key, m in result.metrics["joints"].items()
                if key == name or key.endswith(f"_{name}")]
        out[name] = {k: max(float(m[k]) for m in legs)
                     for k in ("mae", "rmse", "max_abs", "torque_peak", "saturation_fraction",
                               "chattering")}
        out[name]["rom_depth"] = float(depth[j])
    return out


def rom_depth(result: SessionResult) -> np.ndarray:
    """[rad] per joint: the deepest any leg went into the braking margin over the metrics
    window (0 if never)."""
    plan = result.plan
    lo, hi = plan.device.model_rom()
    margin = plan.config.rom_margin
    depth = np.zeros(2)
    for r in result.results.values():
        upto = max(r.completed, 2)
        m = window_mask(r.t[:upto], *plan.window)
        q = r.q[:upto][m]
        if q.size:
            depth = np.maximum(depth, np.maximum(lo + margin - q.min(axis=0),
                                                 q.max(axis=0) - (hi - margin)))
    return np.maximum(depth, 0.0)


def _judge_rehearsal(static: PreviewResult, plan: SessionPlan, result: SessionResult,
                     caps: tuple[float, float] | None) -> PreviewResult:
    """The static result with the rehearsal's violations and figures added (module
    docstring, "Rehearsal checks")."""
    cfg = plan.config
    names = plan.device.joint_names
    limits = plan.device.torque_limits
    out = list(static.violations)
    flagged = {(v.kind, v.field) for v in out if v.severity == "violation"}
    for leg, r in result.results.items():
        if r.diverged:
            t_stop = float(r.t[min(max(r.completed - 1, 0), r.t.size - 1)])
            out.append(LimitViolation(
                "divergence", f"leg.{leg}", t_stop, float(plan.duration), "s",
                f"{leg} leg: the rehearsal's state went non-finite at t = {t_stop:.3f} s"))
    fig = rehearsal_figures(result)
    margin = cfg.rom_margin
    for j, name in enumerate(names):
        f = fig[name]
        lim = float(limits[j])
        if f["torque_peak"] >= lim and ("saturation", f"torque.{name}") not in flagged:
            out.append(LimitViolation(
                "saturation", f"torque.{name}", f["torque_peak"], lim, "N·m",
                f"{name}: in the rehearsal the controller commands {f['torque_peak']:.1f} N·m, "
                f"the actuator gives {lim:.1f} N·m"))
        if caps is not None and f["torque_peak"] > caps[j] and (
                ("patient_cap", f"patient_torque_caps[{j}]") not in flagged):
            out.append(LimitViolation(
                "patient_cap", f"patient_torque_caps[{j}]", f["torque_peak"], caps[j], "N·m",
                f"{name}: in the rehearsal the controller commands {f['torque_peak']:.1f} N·m, "
                f"above this patient's cap of {caps[j]:.1f} N·m"))
        if f["rom_depth"] > ROM_DEPTH_FRACTION * margin and (
                ("rom_margin", f"rom.{name}") not in flagged):
            out.append(LimitViolation(
                "rom_margin", f"rom.{name}", f["rom_depth"], ROM_DEPTH_FRACTION * margin, "rad",
                f"{name}: in the rehearsal the leg goes {math.degrees(f['rom_depth']):.1f}° "
                f"into the {math.degrees(margin):.1f}° braking margin (more than "
                f"{100 * ROM_DEPTH_FRACTION:.0f} % of it)"))
        if f["mae"] > MAE_TARGET:
            out.append(LimitViolation(
                "tracking", f"mae.{name}", f["mae"], MAE_TARGET, "rad",
                f"{name}: the rehearsal tracks to {math.degrees(f['mae']):.2f}° MAE, above "
                f"the clinical target of {math.degrees(MAE_TARGET):.1f}°"))
        if f["chattering"] > CHATTER_TARGET:
            out.append(LimitViolation(
                "chattering", f"chattering.{name}", f["chattering"], CHATTER_TARGET, "N·m/s",
                f"{name}: the rehearsal's torque chatters at {f['chattering']:.0f} N·m/s, above "
                f"the clinical target of {CHATTER_TARGET:.0f} N·m/s (a vibration the patient "
                "feels)"))
    return replace(static, violations=tuple(out), rehearsed=True,
                   rehearsal_mae=tuple(fig[n]["mae"] for n in names),
                   rehearsal_chattering=tuple(fig[n]["chattering"] for n in names),
                   rehearsal_peak_torque=tuple(fig[n]["torque_peak"] for n in names),
                   rehearsal_rom_depth=tuple(fig[n]["rom_depth"] for n in names))


def _against(value: float, limit: float, kind: Kind, name: str,
             message: str) -> list[LimitViolation]:
    if value > limit:
        return [LimitViolation(kind, name, float(value), float(limit), "N·m", message)]
    if value > NEAR_FRACTION * limit:
        return [LimitViolation(kind, name, float(value), float(limit), "N·m",
                               message.replace("the session needs", "close to the limit: the "
                                               "session needs"), "warning")]
    return []


def _patient_rom(cfg: SessionConfig, plan: SessionPlan) -> tuple[np.ndarray, np.ndarray]:
    """Patient ROM ∩ device ROM in model coordinates (no margin removed)."""
    lo, hi = [], []
    for i, j in enumerate(plan.device.joints):
        p = cfg.patient
        cmin = j.rom_min if p.rom_min is None or cfg.paper_conditions else max(j.rom_min,
                                                                               p.rom_min[i])
        cmax = j.rom_max if p.rom_max is None or cfg.paper_conditions else min(j.rom_max,
                                                                               p.rom_max[i])
        a, b = j.model_rom(cmin, cmax)
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def preview_limits(config: SessionConfig,
                   patient_torque_caps: tuple[float, float] | None = None, *,
                   closed_loop: bool = True,
                   rehearsal: SessionResult | None = None) -> PreviewResult:
    """The limits ``config`` would violate (module docstring); never raises for a
    configuration the session refuses — that is reported as a ``refused`` violation.

    ``closed_loop`` (default) rehearses the configuration in the offline simulator — about
    one simulation's cost — unless ``rehearsal``, that simulation's result, is given;
    ``closed_loop=False`` runs the static checks only (inverse dynamics, ROM clearance)."""
    try:
        plan = build_session(config)
    except ConfigError as err:
        nan = float("nan")
        return PreviewResult((LimitViolation("refused", err.field, nan, nan, "", str(err)),))
    if rehearsal is None and closed_loop:
        rehearsal = run_session(plan)
    return preview_plan(plan, patient_torque_caps, rehearsal=rehearsal)


__all__ = ["CHATTER_TARGET", "MAE_TARGET", "ROM_DEPTH_FRACTION", "SAFETY_KINDS", "TARGET_KINDS",
           "LimitViolation",
           "PreviewResult", "inverse_dynamics", "preview_limits", "preview_plan",
           "rehearsal_figures", "rom_depth"]
