"""Each stage of the simulator's loop replayed on its own, for the benchmark's breakdown.

The simulator's loop (:func:`exocore.simulator._run_loop`) interleaves the sensor model and
observer, the controller, the recording and the RK4 plant at every sample, so it cannot be
timed stage by stage without a clock inside it. Instead each stage is *replayed* here, compiled
the same way, over the inputs the full run recorded: the controller over the measurements and
references it saw, the sensor model and observer over the true positions and the commanded
torques, the plant over the applied torques. ``server.bench.stages`` times each replay (the
clock stays out of :mod:`exocore`); the recording's share is what remains of the whole loop.
Each replay returns a checksum so the compiler cannot drop the work.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import types

from exocore.controllers.base import CONTROLLER_FN, N_AUX
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.joint_effects import U_ACTUATOR, U_INPUT, U_JOINT
from exocore.models.rk4 import rk4_step
from exocore.simulator import PLANT_FN, observer_update

_a1 = types.float64[::1]
_a2 = types.float64[:, ::1]


@nb.njit(types.float64(CONTROLLER_FN, _a1, _a1, _a1, _a2, _a2, _a2, types.float64),
         **KERNEL_OPTIONS)
def replay_controller(controller, gains, nominal, state, measured, acc, ref, dt):  # type: ignore[no-untyped-def]
    """The controller at every sample of a recorded run (its own state evolving)."""
    q = np.empty(2)
    qd = np.empty(2)
    qdd = np.empty(2)
    r = np.empty(6)
    aux = np.zeros(N_AUX)
    tau = np.zeros(2)
    internals = np.zeros(16)
    total = 0.0
    for k in range(ref.shape[0]):
        for j in range(2):
            q[j] = measured[k, j]
            qd[j] = measured[k, 2 + j]
            qdd[j] = acc[k, j]
        for j in range(6):
            r[j] = ref[k, j]
        controller(k * dt, dt, q, qd, qdd, r, aux, gains, nominal, state, tau, internals)
        total += tau[0] + tau[1]
    return total


@nb.njit(types.float64(types.int64, _a2, _a2, _a2, types.float64, _a1, types.float64, _a1),
         **KERNEL_OPTIONS)
def replay_sensor(estimator, x, noise, tau, quantum, obs_gain, dt, nominal):  # type: ignore[no-untyped-def]
    """Encoder (noise, quantisation) and observer at every sample of a recorded run."""
    y = np.empty(2)
    obs = np.zeros(6)
    q = np.empty(2)
    qd = np.empty(2)
    qdd = np.empty(2)
    tp = np.zeros(2)
    total = 0.0
    for k in range(x.shape[0]):
        for j in range(2):
            v = x[k, j] + noise[k, j]
            if quantum > 0.0:
                v = quantum * math.floor(v / quantum + 0.5)
            y[j] = v
        if estimator > 0:
            observer_update(estimator, k == 0, y, obs, obs_gain, dt, tp, nominal, q, qd, qdd)
        else:
            q[0], q[1] = y[0], y[1]
        tp[0], tp[1] = tau[k, 0], tau[k, 1]
        total += q[0] + qd[1]
    return total


@nb.njit(types.float64(PLANT_FN, _a1, _a1, _a2, types.float64, types.int64), **KERNEL_OPTIONS)
def replay_plant(plant, params, x0, tau, dt, n_input):  # type: ignore[no-untyped-def]
    """The plant's RK4 (one step per period, the torque held) over recorded torques."""
    nx = x0.shape[0]
    x = x0.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xs = np.empty(nx)
    u = np.zeros(U_INPUT + n_input)
    for k in range(tau.shape[0]):
        for j in range(2):
            u[U_ACTUATOR + j] = tau[k, j]
            u[U_JOINT + j] = tau[k, j]
        # The same RK4 step as the simulator and the simulator bridge (torque held).
        rk4_step(plant, k * dt, dt, x, u, u, u, params, k1, k2, k3, k4, xs)
    return x[0]


__all__ = ["replay_controller", "replay_plant", "replay_sensor"]
