"""A session's preview: the exact configuration simulated on the patient's model, judged.

The offline simulator (:func:`exocore.session.run_session`) runs the same session the
runtime would run (patient model, routine fitted into the effective ROM, controller and
gains, sensor model); the preview then sets what it predicts against the limits the
runtime's supervisor will enforce (:func:`exocore.runtime.session_runtime.safety_limits`:
the stricter of actuator and patient torque caps, the effective ROM plus its braking zone,
the tracking-error limit):

* peak |commanded torque| per joint against the actuator's limit and the patient's cap;
* the angles reached (clinical degrees) against the effective ROM, and the share of it used;
* predicted tracking (RMS and max error), and the session's metrics in the core's schema.

Every exceeded limit is listed; the preview passes when none is. Why judge the command
(before saturation) rather than the applied torque: the simulator saturates at the
actuator, so a plan that needs more than the cap would look compliant after saturation
while in fact it cannot track — or, with the supervisor's torque limit, would fault.

This module is the one place to delegate to a core preview function once the controller
lab provides one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from exocore.runtime.session_runtime import RuntimeConfig, safety_limits
from exocore.session import run_session

#: A command within this fraction above a limit is rounding, not a violation.
_TOLERANCE = 1e-9


def preview(runtime: RuntimeConfig) -> dict[str, Any]:
    result = run_session(runtime.session)
    plan = result.plan
    device = plan.device
    limits = safety_limits(plan, runtime.limits)
    joints: dict[str, dict[str, Any]] = {}
    violations: list[dict[str, Any]] = []
    for lp in plan.legs:
        res = result.results[lp.leg]
        upto = max(res.completed, 2)
        if res.diverged:
            violations.append({"leg": lp.leg, "limit": "simulation",
                               "message": f"the simulated {lp.leg} leg diverged at "
                                          f"t = {res.t[min(res.completed, res.t.size - 1)]:.3f} s"})
        q_clin = np.degrees(device.to_clinical(res.x[:upto, 0:2]))
        eff_low = np.degrees(device.to_clinical(lp.rom_low))
        eff_high = np.degrees(device.to_clinical(lp.rom_high))
        hard_low = np.degrees(device.to_clinical(np.asarray(limits.rom_low)))
        hard_high = np.degrees(device.to_clinical(np.asarray(limits.rom_high)))
        err = np.abs(res.error[:upto])
        for j, spec in enumerate(device.joints):
            name = f"{lp.leg}_{spec.name}" if len(plan.legs) > 1 else spec.name
            peak = float(np.max(np.abs(res.tau_cmd[:upto, j])))
            cap = float(limits.torque_limit[j])
            lo, hi = sorted((float(eff_low[j]), float(eff_high[j])))
            hlo, hhi = sorted((float(hard_low[j]), float(hard_high[j])))
            reached = (float(q_clin[:, j].min()), float(q_clin[:, j].max()))
            rms = math.degrees(float(np.sqrt(np.mean(res.error[:upto, j] ** 2))))
            worst = math.degrees(float(err[:, j].max()))
            joints[name] = {
                "leg": lp.leg, "joint": spec.name,
                "peak_torque_nm": peak, "actuator_limit_nm": spec.torque_limit,
                "patient_cap_nm": cap, "torque_use": peak / cap if cap > 0 else math.inf,
                "reached_deg": list(reached), "effective_rom_deg": [lo, hi],
                "hard_limits_deg": [hlo, hhi],
                "rom_use": (reached[1] - reached[0]) / (hi - lo) if hi > lo else 0.0,
                "tracking_rms_deg": rms, "tracking_max_deg": worst,
            }
            if peak > cap * (1 + _TOLERANCE):
                violations.append({"leg": lp.leg, "joint": spec.name, "limit": "torque",
                                   "value": peak, "allowed": cap, "unit": "N·m",
                                   "message": f"{name}: predicted peak torque {peak:.2f} N·m "
                                              f"exceeds the cap {cap:.2f} N·m"})
            if reached[0] < hlo - 1e-6 or reached[1] > hhi + 1e-6:
                violations.append({"leg": lp.leg, "joint": spec.name, "limit": "rom",
                                   "value": list(reached), "allowed": [hlo, hhi], "unit": "°",
                                   "message": f"{name}: predicted motion {reached[0]:.1f}…"
                                              f"{reached[1]:.1f}° leaves {hlo:.1f}…{hhi:.1f}°"})
            allowed_err = math.degrees(limits.tracking_error)
            if worst > allowed_err:
                violations.append({"leg": lp.leg, "joint": spec.name, "limit": "tracking",
                                   "value": worst, "allowed": allowed_err, "unit": "°",
                                   "message": f"{name}: predicted tracking error {worst:.1f}° "
                                              f"exceeds the supervisor's {allowed_err:.1f}°"})
    return {"passed": not violations, "violations": violations, "joints": joints,
            "duration_s": float(plan.duration), "metrics": result.metrics}
