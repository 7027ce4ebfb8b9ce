"""The steady period compiled: one leg's decision in one numba call, its sample in another.

The steady period is the one almost every period is: the session active (lead-in, routine,
lead-out), no stop under way, no command applied, the bridge read without error or e-stop,
the reference at full rate. For it, :class:`~exocore.runtime.loop.ControlLoop` calls

* :func:`steady_decide` (through the controller's own compiled wrapper,
  :func:`steady_decide_for`): the observer, the reference from the trajectory block, the
  controller, the supervisor's input and the supervisor, the torque to send and the
  period's sample row in the flight history — the same kernels the Python path calls, on the
  same arrays, in the same order;
* then, after writing the bridge, :func:`publish_sample`: the row's compute time, the row
  into the lossless ring and the latest-sample slot, and the status block.

Everything else — commands, state changes, the stop sequence, faults and their messages, the
bridge's I/O, notes — stays in Python, exactly as before: :func:`steady_decide` changes
nothing when the period turns out not to be steady (it tells the loop why, by its return
code), and the Python path finishes a period in which it latched a fault or the phase moved
on.

The loop's per-period vectors are views of one float64 array (``V_*`` slots) so the kernels
take few arguments: numba's dispatch from Python costs about 0.1 µs per argument.

Why a wrapper per controller: a controller kernel passed as a first-class function costs
~300 µs of type dispatch per call from Python; each wrapper calls its controller directly
(the pattern of :mod:`exocore.bridges.simulated_kernel`). A controller without a wrapper runs
the Python path.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba import types
from numba.core.extending import intrinsic

from exocore.controllers.aitsmc import aitsmc_kernel
from exocore.controllers.antsmc import antsmc_kernel
from exocore.controllers.hybrid import hybrid_kernel
from exocore.controllers.pd import pd_kernel
from exocore.controllers.smc import smc_kernel
from exocore.controllers.thosmc import thosmc_kernel
from exocore.runtime.channels import ALIVE, FAULT, FAULT_JOINT, PERIOD, STATE, TORQUE_ON
from exocore.runtime.reference_timing import (
    T_BLOCK_T0,
    T_DURATION,
    T_RATE,
    T_RATE_FROM,
    T_RATE_TO,
    T_STOPPING,
    T_TAU,
    T_WINDOW_T0,
    T_WINDOW_T1,
)
from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.runtime.supervisor_inputs import LEG_INPUT_SIZE, write_leg_input
from exocore.simulator import observer_update
from exocore.supervisor_kernel import (
    L_FROZEN_WINDOW,
    S_FAULT,
    S_FAULT_JOINT,
    S_TAU_PREV,
    SUPERVISOR_KERNEL_OPTIONS,
    state_at,
    supervise_kernel,
)

# --- the loop's per-period vector: slots of one float64 array ----------------------------------
V_Y = 0  # (2) [rad] this period's reading
V_TAU_MEAS = 2  # (2) [N·m] the torque the device reports
V_Q = 4  # (2) [rad] what the controller sees
V_QD = 6  # (2) [rad/s] estimated
V_QDD = 8  # (2) [rad/s²] estimated
V_REF = 10  # (6) the reference [q_d, q̇_d, q̈_d]
V_TAU_CMD = 16  # (2) [N·m] the controller's (or hold law's) command
V_TAU_SENT = 18  # (2) [N·m] the torque sent
V_SUP_TAU = 20  # (2) [N·m] the supervisor's torque
V_TAU_BEFORE = 22  # (2) [N·m] the torque sent last period, as this period's supervisor saw it
V_OBS = 24  # (6) the observer's state
V_AUX = 30  # (8) the controller's aux input (N_AUX)
V_DT = 38  # [s] the control period
V_HEARTBEAT_REQUIRED = 39  # 1.0: a real-time session (the supervisor requires heartbeats)
V_N_INT = 40  # the controller internals recorded per sample
V_TORQUE_ON_AT = 41  # [s] session time torque was last switched on
V_SUP_IN = 42  # (LEG_INPUT_SIZE) the supervisor's input
V_Q_REDUNDANT = V_SUP_IN + LEG_INPUT_SIZE  # (2) [rad] this period's second position reading
N_VEC = V_Q_REDUNDANT + 2

# --- what steady_decide returns ------------------------------------------------------------
#: Not a steady period's reference (the block does not hold τ): nothing was changed; refill
#: the block (:meth:`ReferenceTiming.refill`) and call again.
NEED_BLOCK = -1
#: Bits of a steady period's code.
OBSERVED = 1  # the observer ran (the reading was finite): it is no longer on its first step
NEW_FAULT = 2  # the supervisor latched a fault this period: the Python path takes over
PHASE_MOVED = 4  # the session's phase moves on after this period (Python's phase events)

#: State codes the phase rule needs (exocore.lifecycle.STATES order).
_LEAD_IN, _RUNNING, _PAUSED, _LEAD_OUT, _FINISHED, _STOPPED = 1, 2, 3, 4, 5, 6

_TAU_PREV = state_at(S_TAU_PREV, 2, 0)

_f8 = types.float64
_i8 = types.int64
_b1 = types.boolean
_a1 = types.float64[::1]
_a2 = types.float64[:, ::1]
_SAMPLES = nb.from_dtype(SAMPLE_DTYPE)[::1]
_I8 = types.int64[::1]


def _fence(typingctx: Any) -> Any:
    """A release fence: the stores before it (a sample) are visible before those after it
    (its published index) — to the compiler too, which otherwise may reorder them."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        builder.fence("release")
        return context.get_dummy_value()
    return types.void(), codegen


_store_fence: Any = intrinsic(_fence)


@nb.njit(inline="always")
def _phase_code(state: int, s: np.ndarray) -> int:
    """:meth:`ReferenceTiming.phase` on the state code: the state after this period."""
    tau = s[T_TAU]
    if s[T_STOPPING] != 0.0 or state == _PAUSED:
        if s[T_STOPPING] != 0.0 and tau >= s[T_DURATION]:
            return _STOPPED
        return state
    if state == _LEAD_IN and tau >= s[T_WINDOW_T0]:
        state = _RUNNING
    if state == _RUNNING and tau > s[T_WINDOW_T1] + 1e-9:
        state = _LEAD_OUT
    if state == _LEAD_OUT and tau >= s[T_DURATION]:
        return _FINISHED
    return state


@nb.njit(inline="always")
def _decide_body(controller: Any, t: float, lateness: float, missed: bool,
                 heartbeat_age: float, first: bool, wall: float, k: int, state: int,
                 reading_q: np.ndarray, reading_tau: np.ndarray,
                 reading_q_redundant: np.ndarray, c_state: np.ndarray,
                 block: np.ndarray, v: np.ndarray, obs_gain: np.ndarray, gains: np.ndarray,
                 nominal: np.ndarray, internals: np.ndarray, limits: np.ndarray,
                 sup: np.ndarray, timing: np.ndarray, ring_header: np.ndarray,
                 rows: np.ndarray, pos: np.ndarray) -> int:
    """The steady period's decision (:class:`~exocore.runtime.loop.ControlLoop`'s
    ``_decide`` after the read, and its sample row at the flight history's head
    ``pos[0]``); its return code in the module docstring. Inlined into each wrapper,
    compiled without contraction, so the reference time's τ + r·T rounds as Python's does;
    the kernels it calls keep their own options."""
    dt = v[V_DT]
    # The reference first: a block that does not hold τ changes nothing (Python refills it).
    if not (timing[T_RATE] == 1.0 and timing[T_RATE_FROM] == timing[T_RATE_TO]):
        return NEED_BLOCK
    tau = timing[T_TAU]
    i = round((tau - timing[T_BLOCK_T0]) / dt)
    if not (0 <= i < block.shape[0] and abs(timing[T_BLOCK_T0] + i * dt - tau) < 1e-9):
        return NEED_BLOCK
    code = 0
    y = v[V_Y:V_Y + 2]
    q = v[V_Q:V_Q + 2]
    qd = v[V_QD:V_QD + 2]
    qdd = v[V_QDD:V_QDD + 2]
    ref = v[V_REF:V_REF + 6]
    tau_cmd = v[V_TAU_CMD:V_TAU_CMD + 2]
    tau_sent = v[V_TAU_SENT:V_TAU_SENT + 2]
    obs = v[V_OBS:V_OBS + 6]
    q_redundant = v[V_Q_REDUNDANT:V_Q_REDUNDANT + 2]
    for j in range(2):
        y[j] = reading_q[j]
        v[V_TAU_MEAS + j] = reading_tau[j]
        q_redundant[j] = reading_q_redundant[j]
    if np.isfinite(y[0]) and np.isfinite(y[1]):
        observer_update(2, first, y, obs, obs_gain, dt, tau_sent, nominal, q, qd, qdd)
        code |= OBSERVED
    for j in range(2):
        q[j] = y[j]
    for j in range(6):
        ref[j] = block[i, j]
    timing[T_TAU] = tau + timing[T_RATE] * dt
    controller(t, dt, q, qd, qdd, ref, v[V_AUX:V_AUX + 8], gains, nominal, c_state,
               tau_cmd, internals)
    judged = t - v[V_TORQUE_ON_AT] >= limits[L_FROZEN_WINDOW]
    x = v[V_SUP_IN:V_SUP_IN + LEG_INPUT_SIZE]
    write_leg_input(x, t, dt, True, True, missed, v[V_HEARTBEAT_REQUIRED] != 0.0,
                    ring_header[3] != 0, True, lateness, heartbeat_age, judged, q, qd, qdd,
                    ref, tau_cmd, tau_sent, obs, nominal, q_redundant)
    v[V_TAU_BEFORE] = sup[_TAU_PREV]
    v[V_TAU_BEFORE + 1] = sup[_TAU_PREV + 1]
    was_clear = sup[S_FAULT] == 0.0
    supervise_kernel(limits, sup, x, sup, v[V_SUP_TAU:V_SUP_TAU + 2])
    if was_clear and sup[S_FAULT] != 0.0:
        return code | NEW_FAULT
    # Torque on and the bridge read: what the bridge is written this period.
    tau_sent[0] = v[V_SUP_TAU]
    tau_sent[1] = v[V_SUP_TAU + 1]
    if _phase_code(state, timing) != state:
        return code | PHASE_MOVED
    r = rows[pos[0]]
    r.t = t
    r.wall = wall
    r.period = k
    r.state = state
    r.fault = int(sup[S_FAULT])
    r.stop_phase = 0
    r.torque_on = 1
    for j in range(2):
        r.q[j] = q[j]
        r.qd[j] = qd[j]
        r.q_ref[j] = ref[j]
        r.qd_ref[j] = ref[2 + j]
        r.tau_cmd[j] = tau_cmd[j]
        r.tau[j] = tau_sent[j]
        r.tau_meas[j] = v[V_TAU_MEAS + j]
    for j in range(int(v[V_N_INT])):
        r.internals[j] = internals[j]
    r.lateness = lateness
    return code


_DECIDE_SIG = _i8(_f8, _f8, _b1, _f8, _b1, _f8, _i8, _i8, _a1, _a1, _a1, _a1, _a2, _a1, _a1,
                  _a1, _a1, _a1, _a1, _a1, _a1, _I8, _SAMPLES, _I8)


# One cached wrapper per built-in controller (module-level functions, so numba's disk cache
# keys them by their source, not by a dispatcher captured anew in every process).
@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_pd(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                  reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                  gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(pd_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_smc(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                   reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                   gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(smc_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_thosmc(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                      reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                      gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(thosmc_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_antsmc(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                      reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                      gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(antsmc_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_aitsmc(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                      reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                      gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(aitsmc_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


@nb.njit(_DECIDE_SIG, **SUPERVISOR_KERNEL_OPTIONS)
def steady_decide_hybrid(t, lateness, missed, heartbeat_age, first, wall, k, state,  # type: ignore[no-untyped-def]
                      reading_q, reading_tau, reading_q_redundant, c_state, block, v, obs_gain,
                      gains, nominal, internals, limits, sup, timing, ring_header, rows, pos):
    return _decide_body(hybrid_kernel, t, lateness, missed, heartbeat_age, first, wall, k, state,
                        reading_q, reading_tau, reading_q_redundant, c_state, block, v,
                        obs_gain, gains, nominal, internals, limits, sup, timing, ring_header,
                        rows, pos)


_WRAPPERS: dict[Any, Any] = {
    pd_kernel: steady_decide_pd, smc_kernel: steady_decide_smc,
    thosmc_kernel: steady_decide_thosmc, antsmc_kernel: steady_decide_antsmc,
    aitsmc_kernel: steady_decide_aitsmc, hybrid_kernel: steady_decide_hybrid}


def steady_decide_for(controller_kernel: Any) -> Any | None:
    """The compiled steady decision calling ``controller_kernel``, or None (no wrapper:
    the loop runs its Python path)."""
    return _WRAPPERS.get(controller_kernel)


@nb.njit(types.void(_SAMPLES, _I8, _f8, _SAMPLES, _I8, _SAMPLES, _I8, _I8, _i8, _i8, _a1),
         **SUPERVISOR_KERNEL_OPTIONS)
def publish_sample(rows: np.ndarray, pos: np.ndarray, compute: float, ring: np.ndarray,
                   ring_header: np.ndarray, latest: np.ndarray, latest_seq: np.ndarray,
                   status: np.ndarray, k: int, state: int, sup: np.ndarray) -> None:
    """The steady period's sample (the flight history's row ``pos[0]``, written by the
    decision) with its ``compute`` [s], into the lossless ring
    (:meth:`~exocore.runtime.channels.SampleRing.push`: a full ring sets its overflow flag
    and keeps nothing), the latest-sample slot
    (:meth:`~exocore.runtime.channels.LatestSample.publish`) and the status block, as
    :meth:`ControlLoop._record` does; then the history's head moves on."""
    head = pos[0]
    rows[head].compute = compute
    w = ring_header[0]
    capacity = ring.shape[0]
    if w - ring_header[1] >= capacity:
        ring_header[3] = 1
    else:
        ring[w % capacity] = rows[head]
        _store_fence()
        ring_header[0] = w + 1  # published after the record is written
    latest_seq[0] += 1
    _store_fence()
    latest[0] = rows[head]
    _store_fence()
    latest_seq[0] += 1
    status[ALIVE] += 1
    status[STATE] = state
    status[FAULT] = int(sup[S_FAULT])
    status[FAULT_JOINT] = int(sup[S_FAULT_JOINT])
    status[PERIOD] = k
    status[TORQUE_ON] = 1
    n = rows.shape[0]
    pos[0] = (head + 1) % n
    if pos[1] < n:
        pos[1] += 1


__all__ = ["NEED_BLOCK", "NEW_FAULT", "N_VEC", "OBSERVED", "PHASE_MOVED", "V_AUX", "V_DT",
           "V_HEARTBEAT_REQUIRED", "V_N_INT", "V_OBS", "V_Q", "V_QD", "V_QDD", "V_Q_REDUNDANT",
           "V_REF", "V_SUP_IN", "V_SUP_TAU", "V_TAU_BEFORE", "V_TAU_CMD", "V_TAU_MEAS",
           "V_TAU_SENT", "V_TORQUE_ON_AT", "V_Y", "publish_sample", "steady_decide_for"]
