"""The simulator bridge's per-period arithmetic compiled: one call per reading.

:class:`~exocore.bridges.simulated.SimulatorBridge` keeps the device's behaviour (its faults,
its link, its torque-enable line); this module does the arithmetic that runs every period,
over flat float64 arrays, so a reading costs one compiled call instead of a few dozen numpy
calls on two-element arrays:

* :func:`read_rigid` (:attr:`PeriodKernels.read`) — advance the plant over every whole
  control period elapsed (RK4, the torque held, the hard stops and the plant faults — spasm,
  tremor — at each stage time), say which faults are active at the new plant time (a bit per
  kind, :func:`fault_bit`), and when none of those acting on the reading or the link is
  (:data:`READING_FAULTS`), write the reading: the true angles plus this reading's encoder
  noise, rounded to counts;
* :func:`step_disturbed_rigid` (:attr:`PeriodKernels.step_disturbed`) — one period with an
  external disturbance's stage values (the disturbance is a Python object, evaluated by the
  bridge);
* :func:`settle_rigid` (:attr:`PeriodKernels.settle`) — integrate unpowered until the leg is
  at rest on its stops.

Bit for bit the arithmetic of the straightforward implementation, operation by operation and
in its order (``tests/exocore/bridges/test_simulated_fast_path.py`` keeps that implementation
as the oracle and compares the two over seeded torques and fault schedules). Compiled without
fused multiply-adds: the oracle rounds ``STOP_STIFFNESS·over + STOP_DAMPING·v`` one operation
at a time, a fused one rounds once. The RK4 step is :func:`rk4_rigid` (or a plug-in plant's
stepper, :func:`stepper_for`) called, not inlined, so it keeps its own compile options
(:data:`~exocore.kernel_options.KERNEL_OPTIONS`) and its results.

Array layout. Everything a period reads is in one float64 array ``s`` (:func:`pack_state`;
:func:`state_views` gives the bridge its parts as views), so a reading passes one array to
the kernel, not six — each array argument costs about 0.1 µs of dispatch from Python:

* scalars: plant time [s], period [s], the held torque command (2) [N·m], the encoder
  quantum [rad] (0: no rounding), a flag for hard stops, the stops lo₁, lo₂, hi₁, hi₂ [rad],
  the RK4 stage inputs (3 rows, t, t + h/2, t + h, of U_WIDTH in the plant input layout of
  :mod:`exocore.models.joint_effects`) [N·m], then the sizes n_x (plant state), n_p (plant
  parameters), n_f (faults) as floats, and a flag for a series elastic plant;
* then the plant state x (n_x), the RK4 scratch (5 × n_x), the plant parameters (n_p), the
  fault table (n_f × F_COLS) and the encoder noise of NOISE_BLOCK readings (NOISE_BLOCK × 2)
  [rad].

A rigid plant takes everything as its joint's torque (U_JOINT): the held command, less the
hard stops' push, plus a spasm or tremor. A series elastic plant (``motor_side``) takes the
command on its motor (U_ACTUATOR) and the rest on its link (U_DISTURBANCE), beyond the
spring: the hard stops are the link's, and a spasm is the patient's muscle on the link.

A fault table row is its kind (the index in :data:`FAULT_KINDS`), start [s], end = start +
duration [s], magnitude, joint; a fault is active at t when start ≤ t < end, as
:meth:`FaultInjection.active` says.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba import types

from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.joint_effects import U_ACTUATOR, U_DISTURBANCE, U_JOINT
from exocore.models.rk4 import rk4_step
from exocore.models.two_link import rigid_deriv
from exocore.validation import ConfigError

STOP_STIFFNESS = 300.0  # [N·m/rad] simulated hard stop
STOP_DAMPING = 3.0  # [N·m·s/rad]

FAULT_KINDS = ("encoder_freeze", "nan", "dropped_link", "slow_replies", "spasm",
               "stalled_loop", "estop_button", "reading_offset", "tremor")

TREMOR_HZ = 2.0  # [Hz] the simulated tremor (slow enough for a hold to brake it, never still)
#: [rad/s] 2π·TREMOR_HZ, grouped as the tremor's torque is written (2·π first, then ·f).
TREMOR_OMEGA = 2 * math.pi * TREMOR_HZ

KIND_SPASM = FAULT_KINDS.index("spasm")
KIND_TREMOR = FAULT_KINDS.index("tremor")
#: The active-fault bits of the faults that act on the reading or the link (every kind but
#: the plant's own, spasm and tremor): while none is active the kernel writes the reading.
READING_FAULTS = sum(1 << i for i in range(len(FAULT_KINDS))) & ~(
    (1 << KIND_SPASM) | (1 << KIND_TREMOR))

#: KERNEL_OPTIONS (cache, numpy's error model) without contraction, see the module docstring.
SIM_KERNEL_OPTIONS: dict[str, Any] = {**KERNEL_OPTIONS, "fastmath": False}

#: Readings' worth of encoder noise drawn at once (see SimulatorBridge._noise).
NOISE_BLOCK = 1024

# --- state offsets (see the module docstring) -------------------------------------------
S_T = 0  # [s] plant time
S_DT = 1  # [s] control period
S_TAU = 2  # [N·m] held command, 2
S_QUANTUM = 4  # [rad] per encoder count; 0: no rounding
S_HAS_STOPS = 5  # 1.0: hard stops act
S_STOPS = 6  # [rad] lo₁, lo₂, hi₁, hi₂
S_U = 10  # [N·m] RK4 stage inputs, 3 × U_WIDTH row-major, each row in the plant input layout
S_NX = 28  # n_x, the plant state's size
S_NP = 29  # n_p, the plant parameters' size
S_NF = 30  # n_f, the number of faults
S_MOTOR = 31  # 1.0: the command drives a motor behind a spring (a series elastic plant)
S_X = 32  # the plant state; the blocks after it start where the sizes say

#: A stage row: the plant input layout of :mod:`exocore.models.joint_effects` — the joint's
#: total torque (U_JOINT, what a rigid plant reads), the actuator's (U_ACTUATOR) and the
#: link's external torque (U_DISTURBANCE), two each.
U_WIDTH = 6

# --- fault table columns ------------------------------------------------------------------
F_KIND = 0
F_START = 1
F_END = 2
F_MAGNITUDE = 3
F_JOINT = 4
F_COLS = 5


def fault_bit(kind: str) -> int:
    """The bit of ``kind`` in the active-fault mask :func:`read_rigid` returns."""
    return 1 << FAULT_KINDS.index(kind)


def fault_table(faults: Sequence[Any]) -> np.ndarray:
    """The fault table of :class:`~exocore.bridges.simulated.FaultInjection` s, in order.
    The end is ``start + duration`` as :meth:`FaultInjection.active` computes it."""
    table = np.zeros((len(faults), F_COLS))
    for i, f in enumerate(faults):
        table[i] = (FAULT_KINDS.index(f.kind), f.start, f.start + f.duration, f.magnitude,
                    f.joint)
    return table


def pack_state(x0: np.ndarray, dt: float, quantum: float,
               stops: tuple[tuple[float, float], tuple[float, float]] | None,
               plant: np.ndarray, faults: Sequence[Any], motor_side: bool = False
               ) -> np.ndarray:
    """A fresh state array (see the module docstring): plant time 0, no torque held, the
    noise block zero (the bridge draws it on its first reading)."""
    x = np.asarray(x0, dtype=np.float64)
    if x.ndim != 1 or x.size < 4:
        raise ConfigError("x0", f"a plant state [q₁, q₂, q̇₁, q̇₂, …], got shape {x.shape}")
    p = np.asarray(plant, dtype=np.float64)
    table = fault_table(faults)
    n_x, n_p, n_f = x.size, p.size, table.shape[0]
    s = np.zeros(S_X + 6 * n_x + n_p + F_COLS * n_f + 2 * NOISE_BLOCK)
    s[S_DT] = dt
    s[S_QUANTUM] = quantum
    if stops is not None:
        s[S_HAS_STOPS] = 1.0
        s[S_STOPS:S_STOPS + 4] = (stops[0][0], stops[0][1], stops[1][0], stops[1][1])
    s[S_NX], s[S_NP], s[S_NF] = n_x, n_p, n_f
    s[S_MOTOR] = 1.0 if motor_side else 0.0
    v = state_views(s)
    v.x[:] = x
    v.plant[:] = p
    v.faults[:] = table
    return s


class StateViews(NamedTuple):
    """The parts of a state array, as views of it."""

    x: np.ndarray  # plant state (n_x,)
    tau: np.ndarray  # [N·m] held command (2,)
    plant: np.ndarray  # plant parameters (n_p,)
    faults: np.ndarray  # fault table (n_f, F_COLS)
    noise: np.ndarray  # [rad] encoder noise (NOISE_BLOCK, 2)


def state_views(s: np.ndarray) -> StateViews:
    n_x, n_p, n_f = int(s[S_NX]), int(s[S_NP]), int(s[S_NF])
    p0 = S_X + 6 * n_x
    f0 = p0 + n_p
    z0 = f0 + F_COLS * n_f
    return StateViews(s[S_X:S_X + n_x], s[S_TAU:S_TAU + 2], s[p0:f0],
                      s[f0:z0].reshape((n_f, F_COLS)),
                      s[z0:z0 + 2 * NOISE_BLOCK].reshape((NOISE_BLOCK, 2)))


# --- the RK4 period stepper ------------------------------------------------------------------
_f8 = types.float64
_i8 = types.int64
_a1 = types.float64[::1]
_a2 = types.float64[:, ::1]
_RK4_SIG = types.void(_f8, _f8, _a1, _a1, _a1, _a1, _a1, _a2)


@nb.njit(_RK4_SIG, **KERNEL_OPTIONS)
def rk4_rigid(t: float, h: float, x: np.ndarray, u0: np.ndarray, u_mid: np.ndarray,
              u_end: np.ndarray, p: np.ndarray, work: np.ndarray) -> None:
    """One classical RK4 step of the rigid plant over [t, t + h], input u0, u_mid, u_end at
    the stage times; ``work`` (5, n_x) is scratch. A module-level function, not a closure
    over the plant: numba's cache keys a closure by its captured dispatcher, which differs
    in every process, so a closure was compiled again at every import."""
    rk4_step(rigid_deriv, t, h, x, u0, u_mid, u_end, p, work[0], work[1], work[2], work[3],
             work[4])


def _rk4_source(plant):  # type: ignore[no-untyped-def]
    def rk4_period(t, h, x, u0, u_mid, u_end, p, work):  # type: ignore[no-untyped-def]
        """One classical RK4 step of the plant over [t, t + h], input u0, u_mid, u_end at
        the stage times; ``work`` (5, n_x) is scratch."""
        rk4_step(plant, t, h, x, u0, u_mid, u_end, p, work[0], work[1], work[2], work[3],
                 work[4])
    return rk4_period


#: Calling a kernel that takes the plant as a first-class function costs ~150 µs of type
#: dispatch per call from Python — a sixth of the period — so each plant gets a stepper that
#: calls it directly.
_STEPPERS: dict[Any, Any] = {rigid_deriv: rk4_rigid}


def stepper_for(plant_deriv: Any) -> Any:
    """A compiled RK4 period stepper for ``plant_deriv`` (compiled on first use)."""
    if plant_deriv not in _STEPPERS:
        _STEPPERS[plant_deriv] = nb.njit(_RK4_SIG)(_rk4_source(plant_deriv))
    return _STEPPERS[plant_deriv]


# --- one period -------------------------------------------------------------------------------
@nb.njit(inline="always")
def _blocks(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                    np.ndarray]:
    """x, the RK4 scratch, the plant parameters, the fault table, the noise block (views)."""
    n_x, n_p, n_f = int(s[S_NX]), int(s[S_NP]), int(s[S_NF])
    w0 = S_X + n_x
    p0 = w0 + 5 * n_x
    f0 = p0 + n_p
    z0 = f0 + F_COLS * n_f
    return (s[S_X:w0], s[w0:p0].reshape((5, n_x)), s[p0:f0],
            s[f0:z0].reshape((n_f, F_COLS)), s[z0:z0 + 2 * NOISE_BLOCK].reshape((NOISE_BLOCK, 2)))


@nb.njit(inline="always")
def active_mask(t: float, faults: np.ndarray) -> int:
    """The kinds of fault active at plant time ``t``, a bit each (:func:`fault_bit`)."""
    mask = 0
    for i in range(faults.shape[0]):
        if faults[i, F_START] <= t < faults[i, F_END]:
            mask |= 1 << int(faults[i, F_KIND])
    return mask


@nb.njit(inline="always")
def _link_slot(s: np.ndarray, k: int, j: int) -> int:
    """Where stage ``k``'s torque from outside the actuator on joint ``j`` goes (a hard
    stop, a spasm, a tremor, a disturbance): a rigid plant's joint torque, where it adds to
    the command; a series elastic plant's link, beyond the spring (the motor's is the
    command alone)."""
    return S_U + U_WIDTH * k + (U_DISTURBANCE if s[S_MOTOR] != 0.0 else U_JOINT) + j


@nb.njit(inline="always")
def _step(stepper: Any, t: float, dt: float, x: np.ndarray, p: np.ndarray, work: np.ndarray,
          s: np.ndarray) -> None:
    """One RK4 period of the plant, its stage rows as its inputs."""
    stepper(t, dt, x, s[S_U:S_U + U_WIDTH], s[S_U + U_WIDTH:S_U + 2 * U_WIDTH],
            s[S_U + 2 * U_WIDTH:S_U + 3 * U_WIDTH], p, work)


@nb.njit(inline="always")
def _hold_torque(torque_on: bool, s: np.ndarray) -> None:
    """Every stage's input: the command held over the period (nothing with torque off) —
    the joint's torque of a rigid plant; a series elastic plant's motor torque, its link's
    external torque starting from zero."""
    motor = s[S_MOTOR] != 0.0
    for k in range(3):
        row = S_U + U_WIDTH * k
        for j in range(2):
            held = s[S_TAU + j] if torque_on else 0.0
            if motor:
                s[row + U_ACTUATOR + j] = held
                s[row + U_DISTURBANCE + j] = 0.0
            else:
                s[row + U_JOINT + j] = held


@nb.njit(inline="always")
def _add_stops(s: np.ndarray) -> None:
    """The hard stops' torque (on the state at the period's start, held over the period)
    subtracted from every stage's input on the link (:func:`_link_slot`)."""
    if s[S_HAS_STOPS] == 0.0:
        return
    for j in range(2):
        q, v = s[S_X + j], s[S_X + 2 + j]
        lo, hi = s[S_STOPS + j], s[S_STOPS + 2 + j]
        over = q - hi if q > hi else q - lo if q < lo else 0.0
        if over != 0.0:
            push = STOP_STIFFNESS * over + STOP_DAMPING * v
            for k in range(3):
                s[_link_slot(s, k, j)] -= push


@nb.njit(inline="always")
def _finish_period(stepper: Any, s: np.ndarray) -> None:
    """Stops, the plant faults at the stage times (in the order injected), one RK4 step;
    the plant time moves on by the period."""
    x, work, p, faults, _ = _blocks(s)
    t, dt = s[S_T], s[S_DT]
    t_mid, t_end = t + 0.5 * dt, t + dt
    _add_stops(s)
    for i in range(faults.shape[0]):
        kind = int(faults[i, F_KIND])
        if kind != KIND_SPASM and kind != KIND_TREMOR:
            continue
        start, end = faults[i, F_START], faults[i, F_END]
        mag, j = faults[i, F_MAGNITUDE], int(faults[i, F_JOINT])
        for k in range(3):
            tk = t if k == 0 else t_mid if k == 1 else t_end
            if start <= tk < end:
                if kind == KIND_SPASM:
                    s[_link_slot(s, k, j)] += mag
                else:
                    s[_link_slot(s, k, j)] += mag * math.sin(TREMOR_OMEGA * (tk - start))
    _step(stepper, t, dt, x, p, work, s)
    s[S_T] = t_end


@nb.njit(inline="always")
def _read_body(stepper: Any, target: float, steps: int, torque_on: bool, noise_i: int,
               s: np.ndarray, q: np.ndarray) -> int:
    if steps < 0:
        steps = int(np.floor((target - s[S_T]) / s[S_DT] + 1e-6))
    for _ in range(steps):
        _hold_torque(torque_on, s)
        _finish_period(stepper, s)
    x, _, _, faults, noise = _blocks(s)
    mask = active_mask(s[S_T], faults)
    if (mask & READING_FAULTS) == 0:
        q0, q1 = x[0], x[1]
        if noise_i >= 0:
            q0, q1 = q0 + noise[noise_i, 0], q1 + noise[noise_i, 1]
        qn = s[S_QUANTUM]
        if qn > 0.0:
            q0, q1 = qn * np.floor(q0 / qn + 0.5), qn * np.floor(q1 / qn + 0.5)
        q[0], q[1] = q0, q1
    return mask


@nb.njit(inline="always")
def _step_disturbed_body(stepper: Any, torque_on: bool, s: np.ndarray, d: np.ndarray) -> None:
    _hold_torque(torque_on, s)
    for k in range(3):
        for j in range(2):
            s[_link_slot(s, k, j)] += d[k, j]
    _finish_period(stepper, s)


@nb.njit(inline="always")
def _settle_body(stepper: Any, max_steps: int, still: float, s: np.ndarray) -> None:
    x, work, p, _, _ = _blocks(s)
    dt = s[S_DT]
    quiet = 0
    for _ in range(max_steps):
        for i in range(3 * U_WIDTH):
            s[S_U + i] = 0.0
        _add_stops(s)
        _step(stepper, 0.0, dt, x, p, work, s)
        # max(|v₁|, |v₂|) < still, NaN included (a NaN speed is not still)
        quiet = quiet + 1 if abs(x[2]) < still and abs(x[3]) < still else 0
        if quiet >= 200:
            break


_READ_SIG = _i8(_f8, _i8, types.boolean, _i8, _a1, _a1)
_STEP_SIG = types.void(types.boolean, _a1, _a2)
_SETTLE_SIG = types.void(_i8, _f8, _a1)


@nb.njit(_READ_SIG, **SIM_KERNEL_OPTIONS)
def read_rigid(target: float, steps: int, torque_on: bool, noise_i: int, s: np.ndarray,
               q: np.ndarray) -> int:
    """Advance the plant to ``target`` [s] of plant time (every whole period elapsed, or
    ``steps`` periods when ``steps`` ≥ 0) and return the active-fault mask there. When it
    holds none of :data:`READING_FAULTS`, write the reading into ``q``: x₁,₂ + the noise
    block's row ``noise_i`` (none when ``noise_i`` < 0), rounded to the nearest count,
    ``quantum·floor(v/quantum + 0.5)`` (non-finite values pass through)."""
    return _read_body(rk4_rigid, target, steps, torque_on, noise_i, s, q)


@nb.njit(_STEP_SIG, **SIM_KERNEL_OPTIONS)
def step_disturbed_rigid(torque_on: bool, s: np.ndarray, d: np.ndarray) -> None:
    """One period with the disturbance's values ``d`` (3 × 2, at t, t + h/2, t + h) added to
    the held command."""
    _step_disturbed_body(rk4_rigid, torque_on, s, d)


@nb.njit(_SETTLE_SIG, **SIM_KERNEL_OPTIONS)
def settle_rigid(max_steps: int, still: float, s: np.ndarray) -> None:
    """Integrate unpowered (no disturbance, no faults; the plant time stays) for at most
    ``max_steps`` periods, until both speeds stayed below ``still`` [rad/s] for 200."""
    _settle_body(rk4_rigid, max_steps, still, s)


class PeriodKernels(NamedTuple):
    """The compiled calls of one plant's stepper (see the module docstring)."""

    read: Any
    step_disturbed: Any
    settle: Any


def _compile_kernels(stepper: Any) -> PeriodKernels:
    """The kernels for a plug-in plant's stepper: a closure over it, not cached on disk, and
    each compiled on its first call (a bridge that never settles or has no disturbance
    never compiles those)."""
    options = {**SIM_KERNEL_OPTIONS, "cache": False}

    def read(target, steps, torque_on, noise_i, s, q):  # type: ignore[no-untyped-def]
        return _read_body(stepper, target, steps, torque_on, noise_i, s, q)

    def step_disturbed(torque_on, s, d):  # type: ignore[no-untyped-def]
        _step_disturbed_body(stepper, torque_on, s, d)

    def settle(max_steps, still, s):  # type: ignore[no-untyped-def]
        _settle_body(stepper, max_steps, still, s)

    return PeriodKernels(nb.njit(**options)(read), nb.njit(**options)(step_disturbed),
                         nb.njit(**options)(settle))


_KERNELS: dict[Any, PeriodKernels] = {
    rk4_rigid: PeriodKernels(read_rigid, step_disturbed_rigid, settle_rigid)}


def kernels_for(stepper: Any) -> PeriodKernels:
    """The period kernels calling ``stepper`` (a :func:`stepper_for` result)."""
    if stepper not in _KERNELS:
        _KERNELS[stepper] = _compile_kernels(stepper)
    return _KERNELS[stepper]
