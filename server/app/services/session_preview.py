"""A session's preview: the limits the core says the configuration would violate, and the
exact configuration simulated on the patient's model.

Two sources, each for what it can know:

* **the core's limits** — :func:`exocore.limits_preview.preview_limits` (the one definition of
  "the limits a configuration would violate", shared with the CLI and the controller lab):
  a refused configuration, the predicted peak torque per joint (inverse dynamics of the
  patient's true model along the whole session trajectory, plus the disturbance's bound)
  against the actuator (``saturation``) and the patient's caps (``patient_cap``), and the
  reference's clearance from the ROM ends against the braking margin (``rom_margin``).
  Its warnings (within 90 % of a limit) are listed apart and do not fail the preview;
* **the closed loop** — :func:`exocore.session.run_session` runs what the runtime would run
  (controller and gains, sensor model, nominal-model error, at the period the session's bridge
  runs at: :func:`exocore.runtime.session_runtime.rehearsal_session`) and shows what only a
  closed loop shows: the simulated commanded torque, the angles reached (clinical degrees)
  against the effective ROM (device ∩ measured, ``effective_rom_deg``, as the patient page
  shows it) and the usable ROM inside it (less the braking margin ``rom_margin_deg`` at each
  end, ``usable_rom_deg``: what the routine is fitted into) and the share of the usable ROM
  used, the tracking error (RMS and max) and the session's metrics. It adds a violation where
  the runtime's supervisor (:func:`exocore.runtime.session_runtime.safety_limits`) would stop
  the session and the core's preview cannot say so: a tracking error beyond the supervisor's
  limit, motion beyond the hard ROM ends. The core judges that same run too (its
  ``rehearsal``): divergence and commanded saturation are its violations, and a miss of the
  clinical targets (MAE above 0.5°, chattering above 250 N·m/s) its warning here.

Decision (README "Server and REST API"): torque and ROM-margin verdicts are the core's
alone, so the server and ``exoconsole`` never disagree on them; the simulated commanded
peak is reported beside the core's predicted peak (``peak_torque_nm`` and
``predicted_peak_torque_nm``), not judged a second time. A patient cap no stricter than
the actuator's is the actuator's limit (already ``saturation``), so the core's duplicate
``patient_cap`` verdict for it is dropped. The preview passes when no violation is listed.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from exocore.limits_preview import TARGET_KINDS, LimitViolation, PreviewResult, preview_limits
from exocore.models.device import DeviceSpec
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    bridge_period,
    rehearsal_session,
    safety_limits,
)
from exocore.session import SessionResult, run_session
from exocore.validation import ConfigError

#: The core's kinds under the ``limit`` names the API has always used.
_LIMIT_OF_KIND = {"saturation": "torque", "patient_cap": "torque", "rom_margin": "rom",
                  "refused": "refused", "divergence": "simulation", "tracking": "tracking",
                  "chattering": "chattering"}


def effective_rom(device: DeviceSpec, rom_min: Any, rom_max: Any
                  ) -> list[tuple[float, float]]:
    """Per joint of ``device``, the effective ROM: the device's ROM ∩ the patient's measured
    one (``rom_min``/``rom_max`` per joint, clinical radians, or None for the device's),
    clinical radians. The one definition the patient page (through the progress) and the
    preview show; the planning keeps the braking margin free inside it (the usable ROM)."""
    out = []
    for i, j in enumerate(device.joints):
        lo = j.rom_min if rom_min is None else max(j.rom_min, float(rom_min[i]))
        hi = j.rom_max if rom_max is None else min(j.rom_max, float(rom_max[i]))
        out.append((float(lo), float(hi)))
    return out


def _joint_of(v: LimitViolation, joints: tuple[str, ...]) -> str | None:
    """The joint a core verdict concerns (``torque.knee``, ``rom.ankle``,
    ``patient_torque_caps[1]``), or None."""
    m = re.fullmatch(r"(?:torque|rom)\.(\w+)", v.field)
    if m and m.group(1) in joints:
        return m.group(1)
    m = re.fullmatch(r"patient_torque_caps\[(\d)\]", v.field)
    if m and int(m.group(1)) < len(joints):
        return joints[int(m.group(1))]
    return None


def _core_item(v: LimitViolation, joints: tuple[str, ...]) -> dict[str, Any]:
    d = v.to_dict()
    # The core's ``limit`` (the number) is the API's ``allowed``; ``limit`` names the kind.
    return {"source": "core", **d, "allowed": d["limit"], "limit": _LIMIT_OF_KIND[v.kind],
            "joint": _joint_of(v, joints)}


def core_limits(runtime: RuntimeConfig, rehearsal: SessionResult | None = None
                ) -> tuple[PreviewResult, list[dict[str, Any]], list[dict[str, Any]]]:
    """The core's verdict on ``runtime``'s session and the patient's caps: (result,
    violations, warnings) as API items. ``rehearsal`` is the closed-loop simulation of that
    very session when the caller has run it (the core judges it instead of running its own);
    without it only the core's static checks run.

    Decision: a miss of the clinical targets (:data:`exocore.limits_preview.TARGET_KINDS`: tracking
    MAE above 0.5°, chattering above 250 N·m/s) is served as a warning, not a violation. It
    makes the configuration recognisable before it runs without refusing a
    hardware start the therapist may still want; safety limits stay violations."""
    caps = runtime.limits.torque_cap
    result = preview_limits(rehearsal_session(runtime), caps,
                            closed_loop=rehearsal is not None, rehearsal=rehearsal)
    joints = result.joints
    violations: list[dict[str, Any]] = []
    warnings: list[dict[str, Any]] = []
    for v in result.violations:
        if v.kind == "patient_cap" and caps is not None and result.torque_limits:
            j = joints.index(_joint_of(v, joints) or joints[0])
            if caps[j] >= result.torque_limits[j]:
                continue  # the actuator's own limit: reported as saturation
        blocking = v.severity == "violation" and v.kind not in TARGET_KINDS
        (violations if blocking else warnings).append(_core_item(v, joints))
    return result, violations, warnings


def preview(runtime: RuntimeConfig) -> dict[str, Any]:
    try:
        # at the bridge's period: what the loop will run, not the session's nominal 1 kHz
        result: SessionResult | None = run_session(rehearsal_session(runtime))
    except ConfigError:
        result = None  # the core reports the refusal, naming the field
    core, violations, warnings = core_limits(runtime, result)
    base: dict[str, Any] = {"warnings": warnings, "not_predicted": list(core.not_predicted),
                            "joints": {}, "duration_s": 0.0, "metrics": {},
                            "period_s": bridge_period(runtime)}
    if "refused" in core.kinds() or result is None:
        return {"passed": False, "violations": violations, **base}
    plan = result.plan
    device = plan.device
    limits = safety_limits(plan, runtime.limits)
    margin_deg = 0.0 if plan.config.paper_conditions else math.degrees(plan.config.rom_margin)
    predicted = dict(zip(core.joints, core.predicted_peak_torque, strict=True))
    clearance = dict(zip(core.joints, core.rom_clearance, strict=True))
    joints: dict[str, dict[str, Any]] = {}
    for lp in plan.legs:
        res = result.results[lp.leg]
        upto = max(res.completed, 2)
        # A diverged leg is the core's ``divergence`` violation (judged on this very run).
        q_clin = np.degrees(device.to_clinical(res.x[:upto, 0:2]))
        usable_low = np.degrees(device.to_clinical(lp.rom_low))
        usable_high = np.degrees(device.to_clinical(lp.rom_high))
        hard_low = np.degrees(device.to_clinical(np.asarray(limits.rom_low)))
        hard_high = np.degrees(device.to_clinical(np.asarray(limits.rom_high)))
        err = np.abs(res.error[:upto])
        for j, spec in enumerate(device.joints):
            name = f"{lp.leg}_{spec.name}" if len(plan.legs) > 1 else spec.name
            peak = float(np.max(np.abs(res.tau_cmd[:upto, j])))
            cap = float(limits.torque_limit[j])
            lo, hi = sorted((float(usable_low[j]), float(usable_high[j])))
            hlo, hhi = sorted((float(hard_low[j]), float(hard_high[j])))
            reached = (float(q_clin[:, j].min()), float(q_clin[:, j].max()))
            rms = math.degrees(float(np.sqrt(np.mean(res.error[:upto, j] ** 2))))
            worst = math.degrees(float(err[:, j].max()))
            pred = predicted.get(spec.name, math.nan)
            joints[name] = {
                "leg": lp.leg, "joint": spec.name,
                "peak_torque_nm": peak, "predicted_peak_torque_nm": pred,
                "actuator_limit_nm": spec.torque_limit,
                "patient_cap_nm": cap, "torque_use": pred / cap if cap > 0 else math.inf,
                # effective: device ∩ measured, as the patient page shows it; usable: less
                # the braking margin at each end, what the routine is fitted into.
                "reached_deg": list(reached), "effective_rom_deg": [hlo, hhi],
                "usable_rom_deg": [lo, hi], "rom_margin_deg": margin_deg,
                "hard_limits_deg": [hlo, hhi],
                "rom_clearance_deg": math.degrees(clearance.get(spec.name, math.nan)),
                "rom_use": (reached[1] - reached[0]) / (hi - lo) if hi > lo else 0.0,
                "tracking_rms_deg": rms, "tracking_max_deg": worst,
            }
            if reached[0] < hlo - 1e-6 or reached[1] > hhi + 1e-6:
                violations.append({"source": "simulation", "leg": lp.leg, "joint": spec.name,
                                   "limit": "rom", "value": list(reached),
                                   "allowed": [hlo, hhi], "unit": "°",
                                   "message": f"{name}: simulated motion {reached[0]:.1f}…"
                                              f"{reached[1]:.1f}° leaves {hlo:.1f}…{hhi:.1f}°"})
            allowed_err = math.degrees(limits.tracking_error)
            if worst > allowed_err:
                violations.append({"source": "simulation", "leg": lp.leg, "joint": spec.name,
                                   "limit": "tracking", "value": worst,
                                   "allowed": allowed_err, "unit": "°",
                                   "message": f"{name}: simulated tracking error {worst:.1f}° "
                                              f"exceeds the supervisor's {allowed_err:.1f}°"})
    return {"passed": not violations, "violations": violations, **base, "joints": joints,
            "duration_s": float(plan.duration), "metrics": result.metrics}
