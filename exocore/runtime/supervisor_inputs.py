"""One leg's period facts written straight into the compiled supervisor's input array.

The loop used to build a :class:`~exocore.supervisor.SupervisorInput` (a frozen dataclass of
tuples) every period and hand it to the Python supervisor; packing that dataclass into the
kernel's array costs five times the kernel itself. :func:`write_leg_input` writes the same
values — the same floats, computed by the same compiled model functions — into the array
:func:`exocore.supervisor_kernel.supervise_kernel` reads, in one compiled call: what
:func:`exocore.supervisor_kernel.pack_input` would give for the dataclass the loop built.

Two joints (one leg), the layout of :mod:`exocore.supervisor_kernel`.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import acceleration, row_accelerations, row_stiffness
from exocore.supervisor import SupervisorInput
from exocore.supervisor_kernel import (
    I_BRIDGE_OK,
    I_CALIBRATED,
    I_DT,
    I_HAS_QDD_BIAS,
    I_HAS_QDD_MODEL,
    I_HAS_QDD_ROW,
    I_HAS_REST_INERTIA,
    I_HAS_REST_STIFFNESS,
    I_HEARTBEAT_AGE,
    I_HEARTBEAT_REQUIRED,
    I_LATENESS,
    I_MISSED_DEADLINE,
    I_Q,
    I_Q_REDUNDANT,
    I_Q_REF,
    I_QD,
    I_QD_REF,
    I_QDD_BIAS,
    I_QDD_MODEL,
    I_QDD_ROW,
    I_RECORDER_OVERFLOW,
    I_REST_INERTIA,
    I_REST_STIFFNESS,
    I_T,
    I_TAU_CMD,
    I_TRACKING,
    input_at,
    input_size,
)

#: The input array's size for one leg.
LEG_INPUT_SIZE = input_size(2)
# First index of each per-joint block for two joints (compile-time constants of the kernel).
_Q, _QD = input_at(I_Q, 2, 0), input_at(I_QD, 2, 0)
_Q_REF, _QD_REF = input_at(I_Q_REF, 2, 0), input_at(I_QD_REF, 2, 0)
_TAU_CMD = input_at(I_TAU_CMD, 2, 0)
_QDD_MODEL, _QDD_BIAS = input_at(I_QDD_MODEL, 2, 0), input_at(I_QDD_BIAS, 2, 0)
_QDD_ROW = input_at(I_QDD_ROW, 2, 0)
_REST_STIFFNESS, _REST_INERTIA = input_at(I_REST_STIFFNESS, 2, 0), input_at(I_REST_INERTIA, 2, 0)
_Q_REDUNDANT = input_at(I_Q_REDUNDANT, 2, 0)

_f8 = types.float64
_b1 = types.boolean
_arr = types.float64[::1]


@nb.njit(types.void(_arr, _f8, _f8, _b1, _b1, _b1, _b1, _b1, _b1, _f8, _f8, _b1, _arr, _arr,
                    _arr, _arr, _arr, _arr, _arr, _arr, _arr), **KERNEL_OPTIONS)
def write_leg_input(x: np.ndarray, t: float, dt: float, tracking: bool, bridge_ok: bool,
                    missed: bool, heartbeat_required: bool, overflow: bool, calibrated: bool,
                    lateness: float, heartbeat_age: float, judged: bool, q: np.ndarray,
                    qd: np.ndarray, qdd: np.ndarray, ref: np.ndarray, tau_cmd: np.ndarray,
                    tau_sent: np.ndarray, obs: np.ndarray, p: np.ndarray,
                    q_redundant: np.ndarray) -> None:
    """Write one period's supervisor input into ``x``.

    ``q_redundant`` is the reading's second position per joint (NaN where a joint has no
    second sensor: :attr:`~exocore.bridges.base.BridgeReading.q_redundant`).

    ``ref`` is the loop's reference [q (2), q̇ (2), q̈ (2)]; ``obs`` the observer's state,
    whose entries 4–5 are its model-error estimate (``qdd_bias``). When ``judged`` (torque
    on, past one frozen window since it came on) the frozen-reading check's model terms are
    computed from the nominal model ``p`` under the torque sent last period: q̈ of the full
    solution, each joint's own row with the other's observed q̈, and each joint's gravity
    stiffness and inertia; otherwise they are absent (NaN, flag 0), as ``None`` in
    :class:`~exocore.supervisor.SupervisorInput`.
    """
    x[I_T] = t
    x[I_DT] = dt
    x[I_TRACKING] = 1.0 if tracking else 0.0
    x[I_BRIDGE_OK] = 1.0 if bridge_ok else 0.0
    x[I_MISSED_DEADLINE] = 1.0 if missed else 0.0
    x[I_HEARTBEAT_REQUIRED] = 1.0 if heartbeat_required else 0.0
    x[I_RECORDER_OVERFLOW] = 1.0 if overflow else 0.0
    x[I_CALIBRATED] = 1.0 if calibrated else 0.0
    x[I_LATENESS] = lateness
    x[I_HEARTBEAT_AGE] = heartbeat_age
    for j in range(2):
        x[_Q + j] = q[j]
        x[_QD + j] = qd[j]
        x[_Q_REF + j] = ref[j]
        x[_QD_REF + j] = ref[2 + j]
        x[_TAU_CMD + j] = tau_cmd[j]
        x[_QDD_BIAS + j] = obs[4 + j]
        x[_Q_REDUNDANT + j] = q_redundant[j]
    x[I_HAS_QDD_BIAS] = 1.0
    flag = 1.0 if judged else 0.0
    x[I_HAS_QDD_MODEL] = flag
    x[I_HAS_QDD_ROW] = flag
    x[I_HAS_REST_STIFFNESS] = flag
    x[I_HAS_REST_INERTIA] = flag
    if judged:
        a1, a2 = acceleration(q[0], q[1], qd[0], qd[1], tau_sent[0], tau_sent[1], p)
        r1, r2 = row_accelerations(q[0], q[1], qd[0], qd[1], qdd[0], qdd[1], tau_sent[0],
                                   tau_sent[1], p)
        k1, k2, m11, m22 = row_stiffness(q[0], q[1], p)
        x[_QDD_MODEL], x[_QDD_MODEL + 1] = a1, a2
        x[_QDD_ROW], x[_QDD_ROW + 1] = r1, r2
        x[_REST_STIFFNESS], x[_REST_STIFFNESS + 1] = k1, k2
        x[_REST_INERTIA], x[_REST_INERTIA + 1] = m11, m22
    else:
        for j in range(2):
            x[_QDD_MODEL + j] = np.nan
            x[_QDD_ROW + j] = np.nan
            x[_REST_STIFFNESS + j] = np.nan
            x[_REST_INERTIA + j] = np.nan


def leg_input(x: np.ndarray) -> SupervisorInput:
    """The :class:`~exocore.supervisor.SupervisorInput` a one-leg input array holds (what the
    oracle supervisor reads on the Python path): the inverse of
    :func:`exocore.supervisor_kernel.pack_input` for two joints, absent model terms (flag 0)
    as None."""
    def pair(at: int) -> tuple[float, float]:
        return (float(x[at]), float(x[at + 1]))

    def optional(flag: int, at: int) -> tuple[float, float] | None:
        return pair(at) if x[flag] != 0.0 else None

    return SupervisorInput(
        t=float(x[I_T]), dt=float(x[I_DT]), q=pair(_Q), qd=pair(_QD), q_ref=pair(_Q_REF),
        qd_ref=pair(_QD_REF), tau_cmd=pair(_TAU_CMD), tracking=x[I_TRACKING] != 0.0,
        bridge_ok=x[I_BRIDGE_OK] != 0.0, missed_deadline=x[I_MISSED_DEADLINE] != 0.0,
        lateness=float(x[I_LATENESS]), heartbeat_age=float(x[I_HEARTBEAT_AGE]),
        heartbeat_required=x[I_HEARTBEAT_REQUIRED] != 0.0,
        recorder_overflow=x[I_RECORDER_OVERFLOW] != 0.0, calibrated=x[I_CALIBRATED] != 0.0,
        qdd_model=optional(I_HAS_QDD_MODEL, _QDD_MODEL),
        qdd_bias=optional(I_HAS_QDD_BIAS, _QDD_BIAS),
        qdd_row=optional(I_HAS_QDD_ROW, _QDD_ROW),
        rest_stiffness=optional(I_HAS_REST_STIFFNESS, _REST_STIFFNESS),
        rest_inertia=optional(I_HAS_REST_INERTIA, _REST_INERTIA),
        q_redundant=pair(_Q_REDUNDANT))
