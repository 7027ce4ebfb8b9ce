"""The safety supervisor compiled: :mod:`exocore.supervisor` as numba kernels over flat arrays.

:mod:`exocore.supervisor` is the specification and the oracle: every rule, its order and its
reasons are written there, and this module does the same arithmetic in the same order on
float64 arrays, bit for bit (the property test of
``tests/exocore/supervisor/test_supervisor_kernel.py`` compares the two on NaN, ±inf, subnormal
and bit-identical readings over runs of periods). The kernels allocate nothing and read no
clock, so the control loop can call them every period:

* :func:`shape_torque_kernel` — :func:`exocore.supervisor.shape_torque`;
* :func:`supervise_kernel` — :func:`exocore.supervisor.supervise` (its fault checks are
  ``_first_fault``'s; the frozen-reading rule is its own kernel, :func:`frozen_watch_kernel`,
  shaped as ``_frozen_watch``, and so is the redundant sensors' rule,
  :func:`disagreeing_joint_kernel`, shaped as ``_disagreeing_joint``);
* :func:`acknowledge_kernel` — :func:`exocore.supervisor.acknowledge`.

:func:`pack_limits`, :func:`pack_state`, :func:`unpack_state` and :func:`pack_input` convert
between the dataclasses and the arrays. Any number of joints n ≥ 1; n is read from the size
of the limits array (``(limits.size − N_LIMIT_SCALARS) / N_LIMIT_JOINT``), and the state and
input arrays must be packed for the same n.

Array layouts. Each array holds its scalars first, at the fixed offsets named ``L_*``,
``S_*`` and ``I_*`` below, then one block of n values per per-joint field: field ``k`` of
joint ``j`` is at ``N_*_SCALARS + k·n + j`` (:func:`limit_at`, :func:`state_at`,
:func:`input_at`), so no offset depends on n.

* limits (``N_LIMIT_SCALARS + N_LIMIT_JOINT·n``): braking_zone, tracking_error,
  tracking_time, speed_fault_factor, plausible_margin, stuck_time, stuck_speed,
  bridge_error_budget, overrun_budget, stall_time, heartbeat_timeout, frozen_travel,
  frozen_window, frozen_tissue_stiffness, then the rest stage's slowest pendulum
  ω_min² = (2π·frozen_rest_frequency)² [1/s²] (not the frequency: :func:`pack_limits`
  computes it as the oracle does, with Python's ``**``, which is the C library's ``pow`` and
  differs from a compiled x·x in the last bit for about one value in a thousand),
  disagree_periods, disagree_time; then per joint rom_low, rom_high, max_speed,
  torque_limit, torque_rate, redundancy_tolerance (NaN: no second sensor).
* state (``N_STATE_SCALARS + N_STATE_JOINT·n``): tracking_since, stuck_since,
  bridge_errors, overruns, fault, fault_joint, detected; then per joint tau_prev, q_prev,
  changed_at, predicted_speed, predicted_travel, model_bias, rest_accel, window_accel,
  disagree_count. The counters, the joint and
  the fault codes (:class:`~exocore.lifecycle.Fault` values) are integers stored as floats,
  exact up to 2⁵³.
* input (``N_INPUT_SCALARS + N_INPUT_JOINT·n``): t, dt, tracking, bridge_ok,
  missed_deadline, heartbeat_required, recorder_overflow, calibrated (flags: 1.0 true,
  0.0 false), lateness, heartbeat_age, has_qdd_model, has_qdd_bias, has_qdd_row,
  has_rest_stiffness, has_rest_inertia (flags); then per joint q, qd, q_ref, qd_ref, tau_cmd,
  qdd_model, qdd_bias, qdd_row, rest_stiffness, rest_inertia (these five NaN when
  absent), q_redundant (NaN where a joint has no second sensor, and every joint's when the
  input has none).

A packed state always has n values per joint field. A :class:`SupervisorState` whose
q_prev or frozen-watch tuples have another length (a fresh default state has pairs) packs
them as NaN per joint, which is what the oracle's ``_fit`` reads them as; its tau_prev packs
as zeros per joint if it is all zeros (a fresh state: no torque sent yet) and is refused
otherwise (the oracle would read a torque that belongs to no joint of this leg).

Compiled without fused multiply-adds: the oracle rounds τ_prev ± ṙ·dt and the frozen
watch's v + a·dt, x + v·dt and its pendulum's terms one operation at a time, a fused one
rounds once and differs in the last bit. Everything else is
:data:`~exocore.kernel_options.KERNEL_OPTIONS`.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.lifecycle import Fault
from exocore.supervisor import (
    FROZEN_GAP_WINDOWS,
    FROZEN_MOVING_WINDOWS,
    FROZEN_REST_SPEED,
    SafetyLimits,
    SupervisorInput,
    SupervisorState,
)
from exocore.validation import ConfigError

#: KERNEL_OPTIONS (cache, numpy's error model) without contraction, see the module docstring.
SUPERVISOR_KERNEL_OPTIONS: dict[str, Any] = {**KERNEL_OPTIONS, "fastmath": False}

# --- limits: scalars, then per-joint blocks ---------------------------------------------------
L_BRAKING_ZONE = 0
L_TRACKING_ERROR = 1
L_TRACKING_TIME = 2
L_SPEED_FAULT_FACTOR = 3
L_PLAUSIBLE_MARGIN = 4
L_STUCK_TIME = 5
L_STUCK_SPEED = 6
L_BRIDGE_ERROR_BUDGET = 7
L_OVERRUN_BUDGET = 8
L_STALL_TIME = 9
L_HEARTBEAT_TIMEOUT = 10
L_FROZEN_TRAVEL = 11
L_FROZEN_WINDOW = 12
L_FROZEN_TISSUE_STIFFNESS = 13
L_FROZEN_REST_W2 = 14  # [1/s²] (2π·frozen_rest_frequency)², see the module docstring
L_DISAGREE_PERIODS = 15
L_DISAGREE_TIME = 16
N_LIMIT_SCALARS = 17
# per-joint blocks (block k of joint j at N_LIMIT_SCALARS + k·n + j)
L_ROM_LOW = 0
L_ROM_HIGH = 1
L_MAX_SPEED = 2
L_TORQUE_LIMIT = 3
L_TORQUE_RATE = 4
L_REDUNDANCY_TOLERANCE = 5
N_LIMIT_JOINT = 6

# --- state ------------------------------------------------------------------------------------
S_TRACKING_SINCE = 0
S_STUCK_SINCE = 1
S_BRIDGE_ERRORS = 2
S_OVERRUNS = 3
S_FAULT = 4
S_FAULT_JOINT = 5
S_DETECTED = 6
N_STATE_SCALARS = 7
S_TAU_PREV = 0
S_Q_PREV = 1
S_CHANGED_AT = 2
S_PREDICTED_SPEED = 3
S_PREDICTED_TRAVEL = 4
S_MODEL_BIAS = 5
S_REST_ACCEL = 6
S_WINDOW_ACCEL = 7
S_DISAGREE_COUNT = 8
N_STATE_JOINT = 9

# --- input ------------------------------------------------------------------------------------
I_T = 0
I_DT = 1
I_TRACKING = 2
I_BRIDGE_OK = 3
I_MISSED_DEADLINE = 4
I_HEARTBEAT_REQUIRED = 5
I_RECORDER_OVERFLOW = 6
I_CALIBRATED = 7
I_LATENESS = 8
I_HEARTBEAT_AGE = 9
I_HAS_QDD_MODEL = 10
I_HAS_QDD_BIAS = 11
I_HAS_QDD_ROW = 12
I_HAS_REST_STIFFNESS = 13
I_HAS_REST_INERTIA = 14
N_INPUT_SCALARS = 15
I_Q = 0
I_QD = 1
I_Q_REF = 2
I_QD_REF = 3
I_TAU_CMD = 4
I_QDD_MODEL = 5
I_QDD_BIAS = 6
I_QDD_ROW = 7
I_REST_STIFFNESS = 8
I_REST_INERTIA = 9
I_Q_REDUNDANT = 10
N_INPUT_JOINT = 11

# The fault codes the kernels set (Fault's values; numba freezes module globals as constants).
FAULT_NONE = int(Fault.NONE)
FAULT_TRACKING = int(Fault.TRACKING)
FAULT_SENSOR_NAN = int(Fault.SENSOR_NAN)
FAULT_SENSOR_RANGE = int(Fault.SENSOR_RANGE)
FAULT_SENSOR_STUCK = int(Fault.SENSOR_STUCK)
FAULT_BRIDGE = int(Fault.BRIDGE)
FAULT_OVERRUN = int(Fault.OVERRUN)
FAULT_STALL = int(Fault.STALL)
FAULT_HEARTBEAT = int(Fault.HEARTBEAT)
FAULT_RECORDER_OVERFLOW = int(Fault.RECORDER_OVERFLOW)
FAULT_OVERSPEED = int(Fault.OVERSPEED)
FAULT_CONTROL_NAN = int(Fault.CONTROL_NAN)
FAULT_SENSOR_DISAGREE = int(Fault.SENSOR_DISAGREE)


def limit_at(block: int, n: int, j: int) -> int:
    """Index of joint ``j``'s value of per-joint limit ``block`` (``L_ROM_LOW`` …)."""
    return N_LIMIT_SCALARS + block * n + j


def state_at(block: int, n: int, j: int) -> int:
    """Index of joint ``j``'s value of per-joint state field ``block`` (``S_TAU_PREV`` …)."""
    return N_STATE_SCALARS + block * n + j


def input_at(block: int, n: int, j: int) -> int:
    """Index of joint ``j``'s value of per-joint input field ``block`` (``I_Q`` …)."""
    return N_INPUT_SCALARS + block * n + j


def limits_size(n: int) -> int:
    return N_LIMIT_SCALARS + N_LIMIT_JOINT * n


def state_size(n: int) -> int:
    return N_STATE_SCALARS + N_STATE_JOINT * n


def input_size(n: int) -> int:
    return N_INPUT_SCALARS + N_INPUT_JOINT * n


def joints_of_limits(limits: np.ndarray) -> int:
    """The number of joints a packed limits array is for."""
    return (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT


def joints_of_state(state: np.ndarray) -> int:
    """The number of joints a packed state array is for."""
    return (state.size - N_STATE_SCALARS) // N_STATE_JOINT


# --- packing (Python side) --------------------------------------------------------------------
def pack_limits(limits: SafetyLimits) -> np.ndarray:
    """``limits`` as the flat float64 array the kernels read (layout in the module docstring)."""
    scalars = (limits.braking_zone, limits.tracking_error, limits.tracking_time,
               limits.speed_fault_factor, limits.plausible_margin, limits.stuck_time,
               limits.stuck_speed, limits.bridge_error_budget, limits.overrun_budget,
               limits.stall_time, limits.heartbeat_timeout, limits.frozen_travel,
               limits.frozen_window, limits.frozen_tissue_stiffness,
               # The oracle's expression, evaluated by Python as the oracle evaluates it.
               (2.0 * math.pi * limits.frozen_rest_frequency) ** 2,
               limits.disagree_periods, limits.disagree_time)
    return np.array([*scalars, *limits.rom_low, *limits.rom_high, *limits.max_speed,
                     *limits.torque_limit, *limits.torque_rate, *limits.redundancy_tolerance],
                    dtype=np.float64)


def _per_joint(values: tuple[float, ...], n: int) -> tuple[float, ...]:
    """The oracle's ``_fit``: ``values`` if it has one per joint, else NaN per joint."""
    return values if len(values) == n else (math.nan,) * n


def pack_state(state: SupervisorState, n: int) -> np.ndarray:
    """``state`` as a flat float64 state array for ``n`` joints (layout and the handling of a
    fresh default state's pairs in the module docstring)."""
    if n < 1:
        raise ConfigError("n", f"a supervisor state needs at least one joint, got {n}")
    tau_prev = state.tau_prev
    if len(tau_prev) != n:
        if any(v != 0.0 for v in tau_prev):
            raise ConfigError("tau_prev", f"tau_prev needs one value per joint ({n}), got "
                                          f"{len(tau_prev)}")
        tau_prev = (0.0,) * n
    out = np.empty(state_size(n), dtype=np.float64)
    out[S_TRACKING_SINCE] = state.tracking_since
    out[S_STUCK_SINCE] = state.stuck_since
    out[S_BRIDGE_ERRORS] = state.bridge_errors
    out[S_OVERRUNS] = state.overruns
    out[S_FAULT] = int(state.fault)
    out[S_FAULT_JOINT] = state.fault_joint
    out[S_DETECTED] = int(state.detected)
    for block, values in ((S_TAU_PREV, tau_prev), (S_Q_PREV, state.q_prev),
                          (S_CHANGED_AT, state.changed_at),
                          (S_PREDICTED_SPEED, state.predicted_speed),
                          (S_PREDICTED_TRAVEL, state.predicted_travel),
                          (S_MODEL_BIAS, state.model_bias),
                          (S_REST_ACCEL, state.rest_accel),
                          (S_WINDOW_ACCEL, state.window_accel)):
        start = state_at(block, n, 0)
        out[start:start + n] = _per_joint(values, n)
    counts = state.disagree_count if len(state.disagree_count) == n else (0,) * n
    start = state_at(S_DISAGREE_COUNT, n, 0)
    out[start:start + n] = counts
    return out


def _ints(x: float, field: str) -> int:
    if not (math.isfinite(x) and x == int(x)):
        raise ConfigError(field, f"{field} = {x!r} in a packed state is not an integer")
    return int(x)


def unpack_state(state: np.ndarray) -> SupervisorState:
    """The :class:`SupervisorState` a flat state array holds (every tuple n values)."""
    n = joints_of_state(state)
    if n < 1 or state.size != state_size(n):
        raise ConfigError("state", f"a packed state has {N_STATE_SCALARS} + "
                                   f"{N_STATE_JOINT}·n values, got {state.size}")

    def block(k: int) -> tuple[float, ...]:
        start = state_at(k, n, 0)
        return tuple(float(v) for v in state[start:start + n])

    return SupervisorState(
        tau_prev=block(S_TAU_PREV), tracking_since=float(state[S_TRACKING_SINCE]),
        stuck_since=float(state[S_STUCK_SINCE]), q_prev=block(S_Q_PREV),
        bridge_errors=_ints(state[S_BRIDGE_ERRORS], "bridge_errors"),
        overruns=_ints(state[S_OVERRUNS], "overruns"),
        fault=Fault(_ints(state[S_FAULT], "fault")),
        fault_joint=_ints(state[S_FAULT_JOINT], "fault_joint"),
        changed_at=block(S_CHANGED_AT), predicted_speed=block(S_PREDICTED_SPEED),
        predicted_travel=block(S_PREDICTED_TRAVEL), model_bias=block(S_MODEL_BIAS),
        detected=Fault(_ints(state[S_DETECTED], "detected")),
        rest_accel=block(S_REST_ACCEL), window_accel=block(S_WINDOW_ACCEL),
        disagree_count=tuple(_ints(v, "disagree_count") for v in block(S_DISAGREE_COUNT)))


def pack_input(u: SupervisorInput, out: np.ndarray | None = None) -> np.ndarray:
    """``u`` as a flat float64 input array (into ``out`` if given, sized for ``len(u.q)``
    joints); every per-joint tuple needs one value per joint."""
    n = len(u.q)
    if n < 1:
        raise ConfigError("q", "q needs one value per joint (at least one)")
    if out is None:
        out = np.empty(input_size(n), dtype=np.float64)
    elif out.shape != (input_size(n),) or out.dtype != np.float64:
        raise ConfigError("out", f"out needs {input_size(n)} float64 values for {n} joints")
    out[I_T] = u.t
    out[I_DT] = u.dt
    out[I_TRACKING] = 1.0 if u.tracking else 0.0
    out[I_BRIDGE_OK] = 1.0 if u.bridge_ok else 0.0
    out[I_MISSED_DEADLINE] = 1.0 if u.missed_deadline else 0.0
    out[I_HEARTBEAT_REQUIRED] = 1.0 if u.heartbeat_required else 0.0
    out[I_RECORDER_OVERFLOW] = 1.0 if u.recorder_overflow else 0.0
    out[I_CALIBRATED] = 1.0 if u.calibrated else 0.0
    out[I_LATENESS] = u.lateness
    out[I_HEARTBEAT_AGE] = u.heartbeat_age
    out[I_HAS_QDD_MODEL] = 0.0 if u.qdd_model is None else 1.0
    out[I_HAS_QDD_BIAS] = 0.0 if u.qdd_bias is None else 1.0
    out[I_HAS_QDD_ROW] = 0.0 if u.qdd_row is None else 1.0
    out[I_HAS_REST_STIFFNESS] = 0.0 if u.rest_stiffness is None else 1.0
    out[I_HAS_REST_INERTIA] = 0.0 if u.rest_inertia is None else 1.0
    nans = (math.nan,) * n
    for block, name, values in ((I_Q, "q", u.q), (I_QD, "qd", u.qd),
                                (I_Q_REF, "q_ref", u.q_ref), (I_QD_REF, "qd_ref", u.qd_ref),
                                (I_TAU_CMD, "tau_cmd", u.tau_cmd),
                                (I_QDD_MODEL, "qdd_model",
                                 nans if u.qdd_model is None else u.qdd_model),
                                (I_QDD_BIAS, "qdd_bias",
                                 nans if u.qdd_bias is None else u.qdd_bias),
                                (I_QDD_ROW, "qdd_row",
                                 nans if u.qdd_row is None else u.qdd_row),
                                (I_REST_STIFFNESS, "rest_stiffness",
                                 nans if u.rest_stiffness is None else u.rest_stiffness),
                                (I_REST_INERTIA, "rest_inertia",
                                 nans if u.rest_inertia is None else u.rest_inertia),
                                (I_Q_REDUNDANT, "q_redundant",
                                 nans if u.q_redundant is None else u.q_redundant)):
        if len(values) != n:
            raise ConfigError(name, f"{name} needs one value per joint ({n}, as q)")
        start = input_at(block, n, 0)
        out[start:start + n] = values
    return out


# --- kernels ----------------------------------------------------------------------------------
_arr = types.float64[::1]


@nb.njit(types.void(_arr, _arr, _arr, _arr, _arr, types.float64, _arr),
         **SUPERVISOR_KERNEL_OPTIONS)
def shape_torque_kernel(limits: np.ndarray, q: np.ndarray, qd: np.ndarray,
                        tau_cmd: np.ndarray, tau_prev: np.ndarray, dt: float,
                        out: np.ndarray) -> None:
    """:func:`exocore.supervisor.shape_torque` into ``out`` (n values each)."""
    n = (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT
    for j in range(n):
        out[j] = 0.0
    if not (dt > 0.0 and math.isfinite(dt)):
        return
    w = limits[L_BRAKING_ZONE]
    for j in range(n):
        t = tau_cmd[j]
        qj, vj = q[j], qd[j]
        if not (math.isfinite(t) and math.isfinite(qj) and math.isfinite(vj)):
            continue
        step = limits[N_LIMIT_SCALARS + L_TORQUE_RATE * n + j] * dt
        lo, hi = tau_prev[j] - step, tau_prev[j] + step
        t = lo if t < lo else hi if t > hi else t  # (1) rate
        lim = limits[N_LIMIT_SCALARS + L_TORQUE_LIMIT * n + j]
        t = -lim if t < -lim else lim if t > lim else t  # (2) magnitude
        if t > 0.0:  # (3) ROM
            d = limits[N_LIMIT_SCALARS + L_ROM_HIGH * n + j] - qj
            if d <= 0.0:
                t = 0.0
            elif d < w:
                t *= d / w
        elif t < 0.0:
            d = qj - limits[N_LIMIT_SCALARS + L_ROM_LOW * n + j]
            if d <= 0.0:
                t = 0.0
            elif d < w:
                t *= d / w
        if abs(vj) > limits[N_LIMIT_SCALARS + L_MAX_SPEED * n + j] and (
                (t > 0.0 and vj > 0.0) or (t < 0.0 and vj < 0.0)):  # (4) speed
            t = 0.0
        out[j] = t


@nb.njit(types.int64(_arr, _arr, _arr, _arr), **SUPERVISOR_KERNEL_OPTIONS)
def frozen_watch_kernel(limits: np.ndarray, state_in: np.ndarray, u: np.ndarray,
                        state_out: np.ndarray) -> int:
    """``exocore.supervisor._frozen_watch``: the frozen joint or −1; writes changed_at,
    predicted speed, travel, bias, rest acceleration and window sum into ``state_out``
    (which may be ``state_in``).

    The rule and its reasons are the oracle's docstring; this is its loop, line for line.
    """
    n = (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT
    t, dt = u[I_T], u[I_DT]
    has_model = u[I_HAS_QDD_MODEL] != 0.0
    has_bias = u[I_HAS_QDD_BIAS] != 0.0
    has_row = u[I_HAS_QDD_ROW] != 0.0
    has_pendulum = u[I_HAS_REST_STIFFNESS] != 0.0 and u[I_HAS_REST_INERTIA] != 0.0
    tracking = u[I_TRACKING] != 0.0
    slowest = limits[L_FROZEN_REST_W2]
    tissue = limits[L_FROZEN_TISSUE_STIFFNESS]
    window = limits[L_FROZEN_WINDOW]
    frozen = -1
    gap = u[I_LATENESS] >= dt
    for j in range(n):
        q = u[N_INPUT_SCALARS + I_Q * n + j]
        prev = state_in[N_STATE_SCALARS + S_Q_PREV * n + j]
        since = state_in[N_STATE_SCALARS + S_CHANGED_AT * n + j]
        speed = state_in[N_STATE_SCALARS + S_PREDICTED_SPEED * n + j]
        travel = state_in[N_STATE_SCALARS + S_PREDICTED_TRAVEL * n + j]
        bias = state_in[N_STATE_SCALARS + S_MODEL_BIAS * n + j]
        rest = state_in[N_STATE_SCALARS + S_REST_ACCEL * n + j]
        summed = state_in[N_STATE_SCALARS + S_WINDOW_ACCEL * n + j]
        if gap:
            since = t + FROZEN_GAP_WINDOWS * window
        if not has_model or not tracking or q != prev or not (
                limits[N_LIMIT_SCALARS + L_ROM_LOW * n + j] < q
                < limits[N_LIMIT_SCALARS + L_ROM_HIGH * n + j]) \
                or not math.isnan(limits[N_LIMIT_SCALARS + L_REDUNDANCY_TOLERANCE * n + j]) \
                or t < since:
            since = since if t < since else t
            speed, travel = u[N_INPUT_SCALARS + I_QD * n + j], 0.0
            bias = u[N_INPUT_SCALARS + I_QDD_BIAS * n + j] if has_bias else 0.0
            rest, summed = math.nan, 0.0
        else:
            a = u[N_INPUT_SCALARS + I_QDD_MODEL * n + j] + bias
            a_row = u[N_INPUT_SCALARS + I_QDD_ROW * n + j] if has_row else a
            judged = True
            if math.isnan(rest):
                moving = abs(speed) > FROZEN_REST_SPEED \
                    and abs(travel) >= 0.5 * limits[L_FROZEN_TRAVEL] \
                    and t - since <= FROZEN_MOVING_WINDOWS * window
                if not t - since <= window and not moving:
                    rest = summed / (t - since)
                    speed, travel = 0.0, 0.0
                    judged = False
                else:
                    summed += a_row * dt
                    speed += a * dt
                    travel += speed * dt
            else:
                w2 = slowest
                inertia = u[N_INPUT_SCALARS + I_REST_INERTIA * n + j]
                if has_pendulum and inertia > 0.0:
                    k = u[N_INPUT_SCALARS + I_REST_STIFFNESS * n + j]
                    # Python's max(a, b) is b only if b > a: written out so that the
                    # operand kept on a tie (±0) is the oracle's.
                    w = (k + tissue) / inertia
                    w2 = w if w > w2 else w2
                # Python's min(a, b) is b only if b < a; max(a, b) b only if b > a.
                stiffest = (0.8 / dt) * (0.8 / dt)
                w2 = stiffest if stiffest < w2 else w2
                damping = 2.0 * math.sqrt(w2) if w2 > 0.0 else 0.0
                speed += ((a_row - rest) - w2 * travel - damping * speed) * dt
                travel += speed * dt
            if judged and abs(travel) > limits[L_FROZEN_TRAVEL] and frozen < 0:
                frozen = j
        state_out[N_STATE_SCALARS + S_CHANGED_AT * n + j] = since
        state_out[N_STATE_SCALARS + S_PREDICTED_SPEED * n + j] = speed
        state_out[N_STATE_SCALARS + S_PREDICTED_TRAVEL * n + j] = travel
        state_out[N_STATE_SCALARS + S_MODEL_BIAS * n + j] = bias
        state_out[N_STATE_SCALARS + S_REST_ACCEL * n + j] = rest
        state_out[N_STATE_SCALARS + S_WINDOW_ACCEL * n + j] = summed
    return frozen


@nb.njit(types.int64(_arr, _arr, _arr, _arr), **SUPERVISOR_KERNEL_OPTIONS)
def disagreeing_joint_kernel(limits: np.ndarray, state_in: np.ndarray, u: np.ndarray,
                             state_out: np.ndarray) -> int:
    """``exocore.supervisor._disagreeing_joint``: the first joint whose two position
    sensors disagree for long enough, or −1; writes each joint's periods in a row of
    disagreement into ``state_out`` (which may be ``state_in``). A NaN second reading (an
    input without one packs NaN per joint) on a joint with a tolerance disagrees, as in the
    oracle, but ends the run by ``disagree_periods`` alone; a NaN tolerance is no second
    sensor."""
    n = (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT
    dt = u[I_DT]
    found = -1
    for j in range(n):
        tol = limits[N_LIMIT_SCALARS + L_REDUNDANCY_TOLERANCE * n + j]
        count = state_in[N_STATE_SCALARS + S_DISAGREE_COUNT * n + j]
        red = u[N_INPUT_SCALARS + I_Q_REDUNDANT * n + j]
        if math.isnan(tol) or abs(u[N_INPUT_SCALARS + I_Q * n + j] - red) <= tol:
            count = 0.0
        else:
            count += 1.0
            if found < 0 and (count >= limits[L_DISAGREE_PERIODS]
                              or (math.isfinite(red)
                                  and (count + 1.0) * dt > limits[L_DISAGREE_TIME])):
                found = j
        state_out[N_STATE_SCALARS + S_DISAGREE_COUNT * n + j] = count
    return found


@nb.njit(types.UniTuple(types.int64, 2)(_arr, _arr, _arr, _arr), **SUPERVISOR_KERNEL_OPTIONS)
def _first_fault(limits: np.ndarray, state_in: np.ndarray, u: np.ndarray,
                 state_out: np.ndarray) -> tuple[int, int]:
    """``exocore.supervisor._first_fault``: (fault code, joint); writes the counters, timers
    and frozen watch into ``state_out``, whose frozen watch already holds ``state_in``'s."""
    n = (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT
    t, dt = u[I_T], u[I_DT]
    tracking = u[I_TRACKING] != 0.0
    bridge_ok = u[I_BRIDGE_OK] != 0.0
    bridge_errors = 0.0 if bridge_ok else state_in[S_BRIDGE_ERRORS] + 1.0
    overruns = state_in[S_OVERRUNS] + 1.0 if u[I_MISSED_DEADLINE] != 0.0 else 0.0
    tracking_since = state_in[S_TRACKING_SINCE]
    stuck_since = state_in[S_STUCK_SINCE]
    # What an early return leaves: the counters of this period, the timers of the last.
    state_out[S_BRIDGE_ERRORS] = bridge_errors
    state_out[S_OVERRUNS] = overruns
    state_out[S_TRACKING_SINCE] = tracking_since
    state_out[S_STUCK_SINCE] = stuck_since

    if u[I_RECORDER_OVERFLOW] != 0.0:
        return FAULT_RECORDER_OVERFLOW, -1
    if bridge_errors > limits[L_BRIDGE_ERROR_BUDGET]:
        return FAULT_BRIDGE, -1
    lateness = u[I_LATENESS]
    if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0
            and math.isfinite(lateness) and lateness <= limits[L_STALL_TIME]):
        return FAULT_STALL, -1
    if overruns > limits[L_OVERRUN_BUDGET]:
        return FAULT_OVERRUN, -1
    age = u[I_HEARTBEAT_AGE]
    if u[I_HEARTBEAT_REQUIRED] != 0.0 and not (math.isfinite(age)
                                               and age <= limits[L_HEARTBEAT_TIMEOUT]):
        return FAULT_HEARTBEAT, -1
    if not bridge_ok or u[I_CALIBRATED] == 0.0:
        return FAULT_NONE, -1
    margin = limits[L_PLAUSIBLE_MARGIN]
    for j in range(n):
        q = u[N_INPUT_SCALARS + I_Q * n + j]
        if not (math.isfinite(q) and math.isfinite(u[N_INPUT_SCALARS + I_QD * n + j])):
            return FAULT_SENSOR_NAN, j
        lo = limits[N_LIMIT_SCALARS + L_ROM_LOW * n + j] - margin
        hi = limits[N_LIMIT_SCALARS + L_ROM_HIGH * n + j] + margin
        if not lo <= q <= hi:
            return FAULT_SENSOR_RANGE, j
    disagreeing = disagreeing_joint_kernel(limits, state_in, u, state_out)
    if disagreeing >= 0:
        return FAULT_SENSOR_DISAGREE, disagreeing
    for j in range(n):
        if not (math.isfinite(u[N_INPUT_SCALARS + I_Q_REF * n + j])
                and math.isfinite(u[N_INPUT_SCALARS + I_QD_REF * n + j])
                and math.isfinite(u[N_INPUT_SCALARS + I_TAU_CMD * n + j])):
            return FAULT_CONTROL_NAN, j
    for block, present in ((I_QDD_MODEL, u[I_HAS_QDD_MODEL] != 0.0),
                           (I_QDD_BIAS, u[I_HAS_QDD_BIAS] != 0.0),
                           (I_QDD_ROW, u[I_HAS_QDD_ROW] != 0.0),
                           (I_REST_STIFFNESS, u[I_HAS_REST_STIFFNESS] != 0.0),
                           (I_REST_INERTIA, u[I_HAS_REST_INERTIA] != 0.0)):
        if present:
            for j in range(n):
                if not math.isfinite(u[N_INPUT_SCALARS + block * n + j]):
                    return FAULT_SENSOR_NAN, -1
    for j in range(n):
        if tracking and abs(u[N_INPUT_SCALARS + I_QD * n + j]) > (
                limits[L_SPEED_FAULT_FACTOR] * limits[N_LIMIT_SCALARS + L_MAX_SPEED * n + j]):
            return FAULT_OVERSPEED, j
    frozen_joint = frozen_watch_kernel(limits, state_in, u, state_out)
    if frozen_joint >= 0:
        return FAULT_SENSOR_STUCK, frozen_joint
    # Stuck: bit-identical readings on every joint whose reference moves.
    first_moving = -1
    all_equal = True
    for j in range(n):
        if abs(u[N_INPUT_SCALARS + I_QD_REF * n + j]) >= limits[L_STUCK_SPEED]:
            if first_moving < 0:
                first_moving = j
            if u[N_INPUT_SCALARS + I_Q * n + j] != state_in[N_STATE_SCALARS + S_Q_PREV * n + j]:
                all_equal = False
    if tracking and first_moving >= 0 and all_equal:
        stuck_since = t if math.isnan(stuck_since) else stuck_since
        state_out[S_STUCK_SINCE] = stuck_since
        if t - stuck_since >= limits[L_STUCK_TIME]:
            return FAULT_SENSOR_STUCK, first_moving
    else:
        state_out[S_STUCK_SINCE] = math.nan
    worst = 0
    worst_err = -1.0
    for j in range(n):  # the first joint of the largest error, as max() picks it
        err = abs(u[N_INPUT_SCALARS + I_Q_REF * n + j] - u[N_INPUT_SCALARS + I_Q * n + j])
        if j == 0 or err > worst_err:
            worst, worst_err = j, err
    if tracking and worst_err > limits[L_TRACKING_ERROR]:
        tracking_since = t if math.isnan(tracking_since) else tracking_since
        state_out[S_TRACKING_SINCE] = tracking_since
        if t - tracking_since >= limits[L_TRACKING_TIME]:
            return FAULT_TRACKING, worst
    else:
        state_out[S_TRACKING_SINCE] = math.nan
    return FAULT_NONE, -1


@nb.njit(types.int64(_arr, _arr, _arr, _arr, _arr), **SUPERVISOR_KERNEL_OPTIONS)
def supervise_kernel(limits: np.ndarray, state_in: np.ndarray, u: np.ndarray,
                     state_out: np.ndarray, tau_out: np.ndarray) -> int:
    """:func:`exocore.supervisor.supervise`: the torque to send into ``tau_out`` (n), the new
    state into ``state_out`` (which may be ``state_in``: updated in place); returns the fault
    code this period's inputs showed (the new state's ``detected``)."""
    n = (limits.size - N_LIMIT_SCALARS) // N_LIMIT_JOINT
    latched = state_in[S_FAULT]
    latched_joint = state_in[S_FAULT_JOINT]
    watch = N_STATE_SCALARS + S_CHANGED_AT * n
    end = N_STATE_SCALARS + N_STATE_JOINT * n
    for k in range(watch, end):  # the frozen watch carries over unless judged (a no-op in place)
        state_out[k] = state_in[k]
    detected, joint = _first_fault(limits, state_in, u, state_out)
    fault = float(detected)
    fault_joint = float(joint)
    if latched != FAULT_NONE:
        fault, fault_joint = latched, latched_joint
    tau_at = N_STATE_SCALARS + S_TAU_PREV * n
    q_at = N_STATE_SCALARS + S_Q_PREV * n
    if u[I_BRIDGE_OK] != 0.0:
        q0 = N_INPUT_SCALARS + I_Q * n
        shape_torque_kernel(limits, u[q0:q0 + n], u[q0 + n:q0 + 2 * n],
                            u[N_INPUT_SCALARS + I_TAU_CMD * n:N_INPUT_SCALARS + I_TAU_CMD * n + n],
                            state_in[tau_at:tau_at + n], u[I_DT], tau_out)
        for j in range(n):
            state_out[tau_at + j] = tau_out[j]
            state_out[q_at + j] = u[q0 + j]
    else:
        # Held: the device keeps what it was last sent (the oracle's reason).
        for j in range(n):
            tau_out[j] = state_in[tau_at + j]
            state_out[tau_at + j] = tau_out[j]
            state_out[q_at + j] = state_in[q_at + j]
    state_out[S_FAULT] = fault
    state_out[S_FAULT_JOINT] = fault_joint
    state_out[S_DETECTED] = float(detected)
    return detected


@nb.njit(types.void(_arr), **SUPERVISOR_KERNEL_OPTIONS)
def acknowledge_kernel(state: np.ndarray) -> None:
    """:func:`exocore.supervisor.acknowledge` in place: the latched fault, every counter and
    timer cleared; the last torque sent and the last reading kept."""
    n = (state.size - N_STATE_SCALARS) // N_STATE_JOINT
    state[S_TRACKING_SINCE] = math.nan
    state[S_STUCK_SINCE] = math.nan
    state[S_BRIDGE_ERRORS] = 0.0
    state[S_OVERRUNS] = 0.0
    state[S_FAULT] = FAULT_NONE
    state[S_FAULT_JOINT] = -1.0
    state[S_DETECTED] = FAULT_NONE
    for k in range(N_STATE_SCALARS + S_CHANGED_AT * n, N_STATE_SCALARS + S_DISAGREE_COUNT * n):
        state[k] = math.nan
    for k in range(N_STATE_SCALARS + S_DISAGREE_COUNT * n, N_STATE_SCALARS + N_STATE_JOINT * n):
        state[k] = 0.0
