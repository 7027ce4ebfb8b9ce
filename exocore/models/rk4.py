"""One classical Runge–Kutta (RK4) step of a plant, shared by the offline simulator
(:mod:`exocore.simulator`) and the simulator bridge (:mod:`exocore.bridges.simulated`) so
the two integrate alike and cannot drift apart.

The plant is ``deriv(t, x, u, p, dx)`` (:data:`exocore.models.joint_effects.PLANT_DERIV_SIG`);
the input is held piecewise: ``u0`` at t, ``u_mid`` at both stages at t + h/2, ``u_end`` at
t + h (a zero-order-hold torque with a disturbance and the plant's own inputs sampled at the
stage times).

``inline="always"``: Numba inlines the step into each caller before compiling it, so every
caller keeps its own compile options (the simulator's kernels contract a·b + c into fused
multiply-adds, a bridge's stepper for a plug-in plant does not) and its results stay bit for
bit what they were when each caller had its own copy of the loop.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np


@nb.njit(inline="always")
def rk4_step(plant: Any, t: float, h: float, x: np.ndarray, u0: np.ndarray,
             u_mid: np.ndarray, u_end: np.ndarray, p: np.ndarray, k1: np.ndarray,
             k2: np.ndarray, k3: np.ndarray, k4: np.ndarray, xs: np.ndarray) -> None:
    """Advance ``x`` in place over [t, t + h]; ``k1``–``k4`` hold the stage derivatives
    afterwards (k4 is the derivative at t + h on the predicted state), ``xs`` is scratch."""
    n = x.shape[0]
    plant(t, x, u0, p, k1)
    for j in range(n):
        xs[j] = x[j] + 0.5 * h * k1[j]
    plant(t + 0.5 * h, xs, u_mid, p, k2)
    for j in range(n):
        xs[j] = x[j] + 0.5 * h * k2[j]
    plant(t + 0.5 * h, xs, u_mid, p, k3)
    for j in range(n):
        xs[j] = x[j] + h * k3[j]
    plant(t + h, xs, u_end, p, k4)
    for j in range(n):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
