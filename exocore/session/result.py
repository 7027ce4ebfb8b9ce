"""Running a plan and what it gives back: :func:`simulate_plan` (every leg's recorded samples),
:func:`run_session` (those plus the metrics) and :class:`SessionResult`, whose
:meth:`~SessionResult.summary` is the JSON document the CLI prints and the API returns.
"""


from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from exocore.metrics import leg_metrics, metrics_document, window_mask
from exocore.models.sea import SeaParams
from exocore.routines.force_reference import (
    aux_reference,
)
from exocore.routines.reference_kernel import session_reference
from exocore.session.config import (
    PAPER_PROTOCOLS,
    SessionConfig,
    nominal_is_exoskeleton,
)
from exocore.session.plan import (
    SessionPlan,
    build_session,
)
from exocore.simulator import (
    SimulationConfig,
    SimulationResult,
    simulate,
)


@dataclass(frozen=True, slots=True)
class SessionResult:
    plan: SessionPlan
    results: dict[str, SimulationResult]  # by leg
    metrics: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """The JSON document the CLI prints and the API returns."""
        cfg = self.plan.config
        legs = {}
        for lp in self.plan.legs:
            r = self.results[lp.leg]
            legs[lp.leg] = {
                "plant": lp.plant.to_dict(),
                "controller": lp.controller.describe(),
                "nominal_signs": lp.nominal_signs,
                "x0": lp.x0.tolist(),
                "effective_rom_model": {"low": lp.rom_low.tolist(), "high": lp.rom_high.tolist()},
                "lead_in": lp.trajectory.lead_in,
                "routine_duration": lp.trajectory.routine.duration,
                "lead_out": lp.trajectory.lead_out,
                "samples": int(r.t.size),
                "completed": r.completed,
                "diverged": r.diverged,
                "plant_kind": lp.plant_kind,
                "state_names": list(r.state_names),
            }
            if lp.user is not None:
                legs[lp.leg]["user"] = {
                    "behaviour": cfg.user,
                    "exoskeleton_links": lp.user.exo.to_dict(),
                    "leg": lp.user.user.leg.to_dict(),
                    "cuffs": asdict(lp.user.user.cuffs),
                }
        return {
            "config": cfg.to_dict(),
            "device": self.plan.device.name,
            "joints": list(self.plan.device.joint_names),
            "protocol": PAPER_PROTOCOLS[cfg.routine] if cfg.paper_conditions else None,
            "disturbance": (self.plan.disturbance.describe() if self.plan.disturbance
                            else {"kind": "none"}),
            "duration": self.plan.duration,
            "plant": {"kind": cfg.plant, "user": cfg.user,
                      "sea": (asdict(cfg.sea or SeaParams()) if cfg.plant == "sea" else None),
                      "measure": cfg.sensor.measure,
                      "friction": cfg.effects.friction.enabled,
                      "backlash": cfg.effects.backlash.enabled,
                      "delays": asdict(cfg.delays),
                      "force_reference": cfg.force_reference},
            "legs": legs,
            "metrics": self.metrics,
        }


def simulate_plan(plan: SessionPlan) -> dict[str, SimulationResult]:
    """Every leg's recorded samples: reference, closed loop, recording (no metrics)."""
    cfg = plan.config
    results: dict[str, SimulationResult] = {}
    sim = SimulationConfig(dt=cfg.dt, substeps=cfg.substeps, seed=cfg.seed, sensor=cfg.sensor,
                           delays=cfg.delays)
    for i, lp in enumerate(plan.legs):
        n = round(lp.trajectory.duration / cfg.dt) + 1
        t = np.arange(n) * cfg.dt
        # One compiled pass (routines/reference_kernel.py); the papers' runs keep the NumPy
        # reference bit for bit (the two differ by an ulp during the gait's ramp, see there).
        ref = (lp.trajectory.evaluate(t) if cfg.paper_conditions
               else session_reference(lp.trajectory, t))
        aux = None if lp.force_reference is None else aux_reference(lp.force_reference, t)
        # Each leg's sensor noise is its own seeded stream. A controller modelling the
        # exoskeleton's own links has the ESO told the measured interaction torque (the
        # user's input to that model); every other run is the simulator's default.
        results[lp.leg] = simulate(lp.simulated_plant, lp.controller, ref, lp.x0,
                                   plan.device.torque_limits, replace(sim, seed=cfg.seed + i),
                                   plan.disturbance, aux_reference=aux,
                                   eso_interaction=lp.user is not None
                                   and nominal_is_exoskeleton(cfg))
    return results


def interaction_metrics(plan: SessionPlan, results: dict[str, SimulationResult]
                        ) -> dict[str, Any]:
    """Interaction torque (human on exoskeleton) per joint over the metrics window:
    ``peak`` = max |F|, ``rms`` = √mean F², ``mean`` = mean F [N·m] — of the true torque
    (what the cuffs carry), not the measured one."""
    joints: dict[str, dict[str, float]] = {}
    for lp in plan.legs:
        res = results[lp.leg]
        prefix = f"{lp.leg}_" if len(plan.legs) > 1 else ""
        upto = max(res.completed, 2)
        m = window_mask(res.t[:upto], *plan.window)
        f = res.interaction[:upto][m]
        for j, name in enumerate(plan.device.joint_names):
            col = f[:, j] if f.size else np.zeros(1)
            joints[f"{prefix}{name}"] = {
                "peak": float(np.abs(col).max()),
                "rms": float(math.sqrt(float(np.mean(col ** 2)))),
                "mean": float(col.mean()),
            }
    return {"what": "interaction torque, human on exoskeleton, per joint (model coordinates)",
            "units": {"peak": "N·m", "rms": "N·m", "mean": "N·m"}, "joints": joints}


def run_session(config: SessionConfig | SessionPlan) -> SessionResult:
    """Simulate every leg of a session and compute its metrics."""
    plan = config if isinstance(config, SessionPlan) else build_session(config)
    cfg = plan.config
    results = simulate_plan(plan)
    joints: dict[str, dict[str, float]] = {}
    for lp in plan.legs:
        res = results[lp.leg]
        prefix = f"{lp.leg}_" if len(plan.legs) > 1 else ""
        dev_lo, dev_hi = plan.device.model_rom()
        upto = max(res.completed, 2)
        joints.update(leg_metrics(
            res.t[:upto], res.error[:upto], res.tau_cmd[:upto], res.q[:upto],
            plan.device.torque_limits, dev_lo, dev_hi, cfg.rom_margin,
            plan.device.joint_names, plan.window, prefix))
    metrics = metrics_document(joints, plan.window, plan.window_name, cfg.rom_margin)
    if cfg.user != "none":
        metrics["interaction"] = interaction_metrics(plan, results)
    return SessionResult(plan, results, metrics)

