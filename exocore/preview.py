"""The limits a session configuration would violate, known before it runs (the server's preview).

:func:`preview_limits` takes a :class:`~exocore.session.SessionConfig` (and, optionally, the
torque caps a clinician set for this patient) and returns every limit the session would break,
each as a :class:`LimitViolation` (field, value, limit, unit, message) — without simulating
the closed loop. It is pure: no clock, no files; the same configuration gives the same answer.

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

The trajectory is evaluated every :data:`PREVIEW_STEP` (5 ms): the references are C² and slow
(≤ 30 °/s lead-ins, ≥ 1 s cycles), so the sampled peak is within a fraction of a percent of
the continuous one and the preview costs ~1/20 of a simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from exocore.models.two_link import TwoLinkParams
from exocore.routines.compiled import session_reference
from exocore.session.config import SessionConfig
from exocore.session.plan import SessionPlan, build_session
from exocore.validation import ConfigError, check_pair

PREVIEW_STEP = 5e-3  # [s] reference sampling of the preview
#: Peak of paper 001's disturbance d(t) = [0.72 sin 10t sin t, 0.55 sin 25t cos 2t] [N·m].
PAPER_DISTURBANCE_PEAK = (0.72, 0.55)
#: Predictions within this fraction of a limit are reported as warnings (``near``), not
#: violations: the controller's transients come on top of the prediction.
NEAR_FRACTION = 0.9

Kind = Literal["refused", "saturation", "patient_cap", "rom_margin"]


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

    @property
    def ok(self) -> bool:
        """True when no limit is violated (warnings allowed)."""
        return not any(v.severity == "violation" for v in self.violations)

    def kinds(self) -> tuple[str, ...]:
        """The kinds of the violations (not warnings), in order, without repeats."""
        out: list[str] = []
        for v in self.violations:
            if v.severity == "violation" and v.kind not in out:
                out.append(v.kind)
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "violations": [v.to_dict() for v in self.violations],
                "joints": list(self.joints),
                "predicted_peak_torque": list(self.predicted_peak_torque),
                "torque_limits": list(self.torque_limits),
                "rom_clearance": list(self.rom_clearance),
                "not_predicted": list(self.not_predicted)}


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
                 patient_torque_caps: tuple[float, float] | None = None) -> PreviewResult:
    """:func:`preview_limits` of an already built plan (the sweep has one per patient)."""
    cfg = plan.config
    caps = (None if patient_torque_caps is None
            else check_pair("patient_torque_caps", patient_torque_caps, 0.0, 500.0, "N·m"))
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
    return PreviewResult(tuple(out), names, tuple(float(x) for x in peaks),
                         tuple(float(x) for x in limits), tuple(float(x) for x in clearance),
                         _not_predicted(cfg))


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
                   patient_torque_caps: tuple[float, float] | None = None) -> PreviewResult:
    """The limits ``config`` would violate (module docstring); never raises for a
    configuration the session refuses — that is reported as a ``refused`` violation."""
    try:
        plan = build_session(config)
    except ConfigError as err:
        nan = float("nan")
        return PreviewResult((LimitViolation("refused", err.field, nan, nan, "", str(err)),))
    return preview_plan(plan, patient_torque_caps)


__all__ = ["LimitViolation", "PreviewResult", "inverse_dynamics", "preview_limits",
           "preview_plan"]
