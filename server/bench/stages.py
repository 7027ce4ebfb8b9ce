"""``exoconsole bench --json``'s per-stage breakdown of one simulated leg.

Stages (seconds for the whole session, median of ``runs``): ``reference`` (the compiled
session reference, :mod:`exocore.routines.reference_kernel`) and, for comparison,
``reference_numpy`` (the NumPy path it replaced — the "before" figure in the same run);
``controller``, ``sensor_observer`` and ``plant``, each replayed alone over the run's recorded
inputs (:mod:`exocore.stage_replays`); ``loop``, the simulator's whole compiled loop;
``recording``, what the loop costs beyond those three replays (writing every sample, ring
buffers, saturation). The replays run outside the loop, so their sum may exceed or fall short
of the loop by what the interleaving hides or adds; ``recording`` is clipped at 0.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from exocore.models.two_link import rigid_deriv
from exocore.routines.reference_kernel import session_reference
from exocore.session import SessionPlan
from exocore.simulator import ESTIMATORS, SimulationConfig, observer_gains, simulate
from exocore.stage_replays import replay_controller, replay_plant, replay_sensor


def _median_time(fn: Callable[[], Any], runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def stage_breakdown(plan: SessionPlan, runs: int) -> dict[str, float]:
    """Seconds per stage of the plan's first leg (module docstring)."""
    cfg = plan.config
    lp = plan.legs[0]
    dt = cfg.dt
    n = round(lp.trajectory.duration / dt) + 1
    t = np.arange(n) * dt
    sim = SimulationConfig(dt=dt, substeps=cfg.substeps, seed=cfg.seed, sensor=cfg.sensor,
                           delays=cfg.delays)
    ref = session_reference(lp.trajectory, t)
    limits = plan.device.torque_limits

    def loop() -> Any:
        return simulate(lp.simulated_plant, lp.controller, ref, lp.x0, limits, replace(sim),
                        plan.disturbance)

    res = loop()  # also the recorded inputs of the replays
    c = lp.controller
    sensor = cfg.sensor
    rng = np.random.default_rng(cfg.seed)
    noise = (rng.normal(0.0, sensor.position_noise, (n, 2)) if sensor.position_noise > 0
             else np.zeros((n, 2)))
    obs_gain = observer_gains(sensor.observer_bandwidth, dt)
    estimator = ESTIMATORS.index(sensor.estimator)
    if lp.compiled is None:
        deriv, params, n_in = rigid_deriv, lp.plant.to_array(), 0
    else:
        deriv, params = lp.compiled.deriv, np.ascontiguousarray(lp.compiled.params)
        n_in = 0 if lp.compiled.inputs is None else lp.compiled.inputs.width
    x_true = np.ascontiguousarray(res.x[:, 0:2])
    tau_cmd = np.ascontiguousarray(res.tau_cmd)
    tau = np.ascontiguousarray(res.tau)
    measured = np.ascontiguousarray(res.measured)
    acc = np.ascontiguousarray(res.acceleration)
    out = {
        "reference_s": _median_time(lambda: session_reference(lp.trajectory, t), runs),
        "reference_numpy_s": _median_time(lambda: lp.trajectory.evaluate(t), runs),
        "controller_s": _median_time(lambda: replay_controller(
            c.kernel, c.gains_array(), c.nominal_array(), c.initial_state(), measured, acc,
            ref, dt), runs),
        "sensor_observer_s": _median_time(lambda: replay_sensor(
            estimator, x_true, noise, tau_cmd, sensor.quantum, obs_gain, dt,
            c.nominal_array()), runs),
        "plant_s": _median_time(lambda: replay_plant(deriv, params, lp.x0, tau, dt, n_in),
                                runs),
        "loop_s": _median_time(loop, runs),
    }
    out["recording_s"] = max(0.0, out["loop_s"] - out["controller_s"]
                             - out["sensor_observer_s"] - out["plant_s"])
    out["session_s"] = out["reference_s"] + out["loop_s"]
    out["session_numpy_reference_s"] = out["reference_numpy_s"] + out["loop_s"]
    return out


__all__ = ["stage_breakdown"]
