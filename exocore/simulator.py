"""Fixed-rate closed-loop simulator: controller at 1 kHz with zero-order hold, RK4 plant.

One compiled loop serves every controller and plant: both are first-class numba functions
(``CONTROLLER_SIG`` of :mod:`exocore.controllers.base`, ``PLANT_DERIV_SIG`` of
:mod:`exocore.models.two_link`).
Everything the loop needs is computed before it starts — the reference at every control
sample (routines are analytic and vectorised), the disturbance and the plant's own inputs at
every RK4 stage time, the sensor noise from a seeded generator — so the loop does no
allocation, no Python and no I/O, and a given seed gives the same run bit for bit.

Plants: the rigid two-link model (``plant`` = :class:`TwoLinkParams`, the default), or any
:class:`~exocore.models.joint_effects.CompiledPlant` — a flexible-joint SEA
(:mod:`exocore.models.sea`), the exoskeleton coupled to a virtual user
(:mod:`exocore.models.virtual_user`), a plant with friction/backlash
(:mod:`exocore.models.joint_effects`). Their state size is free; the controller always sees
two positions and two velocities: x[0:2], x[2:4] (the link encoders) or, with
``SensorConfig.measure = "motor"``, the motor encoders of a flexible-joint plant. The plant
receives u = [τ + d, τ, d, inputs…] (layout ``U_*`` of :mod:`exocore.models.joint_effects`).

Per control sample k (t = k·dt):

1. measure: q_m = quantise(q + noise); q̇ and q̈ from the sensor model —
   ``ideal``: q̇ + noise and the plant's acceleration at the end of the previous period (a
   perfect tachometer and accelerometer, the papers' simulation conditions);
   ``observer``: a third-order linear tracking observer on q_m; ``eso``: the same observer
   with the controller's nominal model and the applied torque in its prediction (an
   extended-state observer) — both are what a 12-bit encoder alone gives on hardware, see
   :func:`observer_update`; a plant with an interaction-torque output (a virtual user) has
   it measured (+ ``force_noise``) into the controller's aux[AUX_FORCE:AUX_FORCE+2];
   with a sensing delay of n_s periods the controller receives the raw sample of k − n_s
   (the first sample until then) — the observers run on the delayed encoder readings.
   With ``eso_interaction`` (off by default) the ESO's prediction input is τ_sat + F, F the
   measured interaction torque the controller received at the previous sample: for a
   controller whose nominal model is the exoskeleton's own links (the hybrid with a user,
   :func:`exocore.session.nominal_is_exoskeleton`), F is an input of that model,
   M0 q̈ + C0 q̇ + g0 = τ + F, not a model error for ẑ to chase — told only τ, the ESO lagged
   the cuff mode of the light links by the observer's bandwidth and the hybrid diverged
   even with a passive user (tests/exocore/models/test_virtual_user.py,
   tests/exocore/session/test_session_plants.py);
2. control: τ_cmd = controller(t, q_m, q̇, q̈, ref_k, aux_k); τ_sat = clip(τ_cmd, ±τ_max);
   with an actuation delay of n_a periods the torque applied over period k is τ_sat of
   k − n_a (zero before the first command arrives); the ESO is told τ_sat (what the
   controller knows it commanded), not the delayed torque;
3. record the sample (true state, measurement, reference, τ_cmd, applied τ, controller
   internals, true and measured interaction torque);
4. integrate the plant over [t, t + dt] with τ held, the disturbance d(t) and the plant's
   inputs at each stage, in ``substeps`` classical RK4 steps.

With no delay, no output and the rigid plant this is exactly the original loop (bit for bit:
the ring buffers of length one pass the values through unchanged).

A non-finite state ends the run early (``completed`` < N) rather than filling the record
with NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numba as nb
import numpy as np
from numba import types

from exocore.config import check_fields, param
from exocore.controllers.base import AUX_FORCE, CONTROLLER_FN, N_AUX, Controller
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.joint_effects import (
    PLANT_OUTPUT_SIG,
    U_ACTUATOR,
    U_DISTURBANCE,
    U_INPUT,
    U_JOINT,
    CompiledPlant,
    Delays,
    InputSignal,
    no_output,
)
from exocore.models.rk4 import rk4_step
from exocore.models.two_link import (
    N_STATE,
    PLANT_DERIV_SIG,
    TwoLinkParams,
    acceleration,
    rigid_deriv,
)
from exocore.validation import ConfigError

#: Estimator names; the compiled loop takes the index (0 ideal, 1 observer, 2 eso).
ESTIMATORS = ("ideal", "observer", "eso")
#: Which encoders the controller reads on a plant that has both (e.g. a SEA).
MEASURES = ("link", "motor")


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """How the controller sees the plant."""

    position_noise: float = param(0.0, 0.0, 0.1, "rad",
                                  "standard deviation of additive position noise")
    velocity_noise: float = param(0.0, 0.0, 10.0, "rad/s",
                                  "standard deviation of velocity noise (ideal estimator)")
    encoder_bits: int = param(0, 0, 24, "", "encoder resolution; 0: no quantisation, 12: AMT203 "
                                            "(2π/4096 rad per count)")
    estimator: Literal["ideal", "observer", "eso"] = param(
        "ideal", doc="velocity/acceleration estimate: exact, model-free tracking observer, or "
                     "extended-state observer (nominal model + applied torque)")
    observer_bandwidth: float = param(50.0, 1.0, 2000.0, "rad/s",
                                      "triple pole of the observer")
    # "link": the controller reads x[0:2], x[2:4] (the link encoders; every plant has them);
    # "motor": the motor encoders of a flexible-joint plant (θ, θ̇ at its motor_offset).
    measure: Literal["link", "motor"] = param(
        "link", doc="encoders read: the links', or the motors' of series elastic joints")
    force_noise: float = param(0.0, 0.0, 100.0, "N·m",
                               "standard deviation of the measured interaction torque")

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def quantum(self) -> float:
        """Encoder resolution [rad]; 0 when not quantised."""
        return 0.0 if self.encoder_bits == 0 else 2.0 * math.pi / 2**self.encoder_bits


@dataclass(frozen=True, slots=True)
class SimulationConfig:
    dt: float = param(1e-3, 1e-5, 0.02, "s", "control period (1 kHz)")
    substeps: int = param(1, 1, 100, "", "RK4 steps per control period")
    seed: int = param(0, 0, 2**63 - 1, "", "seed of the sensor noise")
    sensor: SensorConfig = param(factory=SensorConfig, doc="how the controller sees the plant")
    delays: Delays = param(factory=Delays, doc="sensing / actuation, whole periods")

    def __post_init__(self) -> None:
        check_fields(self)


class Disturbance(Protocol):
    """External joint torque d(t) [N·m] added to the plant input."""

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...  # (N,) → (N, 2)

    def describe(self) -> dict[str, Any]: ...


def observer_gains(bandwidth: float, dt: float) -> np.ndarray:
    """Gains L of the discrete observer x̂ ← A x̂ + L (y − C A x̂), x = [q, q̇, q̈].

    A is the constant-acceleration model over dt; the error dynamics (I − L C) A get a
    triple pole at z = exp(−bandwidth·dt) (Ackermann's formula on the pair (A, C A)).
    """
    A = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Cr = np.array([[1.0, 0.0, 0.0]]) @ A
    obs = np.vstack([Cr, Cr @ A, Cr @ A @ A])
    z = math.exp(-bandwidth * dt)
    I3 = np.eye(3)
    phi = (A - z * I3) @ (A - z * I3) @ (A - z * I3)
    # (I − L C) A = A − L (C A): observer for the pair (A, Cr).
    return np.asarray(phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0])), dtype=np.float64)


@nb.njit(types.void(types.int64, types.boolean, types.float64[::1], types.float64[::1],
                    types.float64[::1], types.float64, types.float64[::1], types.float64[::1],
                    types.float64[::1], types.float64[::1], types.float64[::1]),
          **KERNEL_OPTIONS)
def observer_update(mode: int, first: bool, y: np.ndarray, obs: np.ndarray, gain: np.ndarray,
                    dt: float, tau_prev: np.ndarray, nominal: np.ndarray, q: np.ndarray,
                    qd: np.ndarray, qdd: np.ndarray) -> None:
    """One step of the position-only state observer, per joint; writes q̂, q̂̇, q̂̈.

    ``obs`` = [q̂1, q̂2, v̂1, v̂2, ẑ1, ẑ2]. Mode 1 (``observer``): model-free, ẑ is the
    acceleration itself (constant-acceleration model). Mode 2 (``eso``): an extended-state
    observer whose prediction uses the nominal model with the torque applied over the last
    period, q̈ = M0⁻¹(τ − C0 q̇ − g0) + ẑ, and ẑ is the lumped model error; the acceleration
    it reports follows the torque at once instead of lagging by the observer's bandwidth.
    Both have the same linear error dynamics, a triple pole at exp(−ω dt). ``tau_prev`` is
    the joint torque over the last period as far as the caller knows it: τ_sat, or
    τ_sat + F when the model is the exoskeleton's own links and F the user's torque on them
    (:func:`simulate`'s ``eso_interaction``).
    """
    if first:
        for j in range(2):
            obs[j] = y[j]
            obs[2 + j] = 0.0
            obs[4 + j] = 0.0
        qdd[0], qdd[1] = 0.0, 0.0
    else:
        a1 = 0.0
        a2 = 0.0
        if mode == 2:
            a1, a2 = acceleration(obs[0], obs[1], obs[2], obs[3], tau_prev[0], tau_prev[1],
                                  nominal)
        for j in range(2):
            a = (a1 if j == 0 else a2) + obs[4 + j]
            p_ = obs[j] + dt * obs[2 + j] + 0.5 * dt * dt * a
            v_ = obs[2 + j] + dt * a
            innov = y[j] - p_
            obs[j] = p_ + gain[0] * innov
            obs[2 + j] = v_ + gain[1] * innov
            obs[4 + j] = obs[4 + j] + gain[2] * innov
        # The reported acceleration: the model's over the last period (evaluated at the
        # period's start, which saves a second model evaluation) + the corrected ẑ.
        qdd[0], qdd[1] = a1 + obs[4], a2 + obs[5]
    q[0], q[1] = obs[0], obs[1]
    qd[0], qd[1] = obs[2], obs[3]


_f8 = types.float64
_a1 = types.float64[::1]
_a2 = types.float64[:, ::1]
_i8 = types.int64
PLANT_FN = types.FunctionType(PLANT_DERIV_SIG)
OUTPUT_FN = types.FunctionType(PLANT_OUTPUT_SIG)

_LOOP_SIG = types.int64(
    CONTROLLER_FN, PLANT_FN, OUTPUT_FN, _a1, _a1, _a1, _a1, _a1, _a2, _a2, _a2, _a2,
    _a2, _a2, _a2, _a1, _f8, _i8, _a1, _f8, _i8, _i8, _i8, types.boolean, _i8, _i8,
    types.boolean, _a2, _a2, _a2, _a2, _a2, _a2, _a2, _a2,
)

# Columns of one raw sensor sample in the sensing-delay ring buffer.
_S_POS, _S_VEL, _S_ACC, _S_FORCE, _S_WIDTH = 0, 2, 4, 6, 8


# nogil: a whole session's simulation is one call (about a second for a 600 s session);
# holding the GIL that long in the console's server (a preview, a change's preview) kept the
# heartbeats it forwards to running loops from going, and a loop stops the leg after 1 s
# without one. Released, the rest of the process runs beside it.
@nb.njit(_LOOP_SIG, nogil=True, **KERNEL_OPTIONS)
def _run_loop(controller, plant, output, gains, nominal, ctrl_state, plant_p, x0, ref,  # type: ignore[no-untyped-def]
              aux_ref, dist, plant_in, pos_noise, vel_noise, force_noise, tau_limit, quantum,
              estimator, obs_gain, dt, substeps, pos_off, vel_off, has_output, sense_delay,
              act_delay, eso_interaction, out_x, out_meas, out_tau_cmd, out_tau, out_int,
              out_acc, out_force, out_force_meas):
    n = ref.shape[0]
    nx = x0.shape[0]
    n_in = plant_in.shape[1]
    x = x0.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xs = np.empty(nx)
    u = np.zeros(U_INPUT + n_in)  # plant input, layout of exocore.models.joint_effects
    u_mid = np.zeros(U_INPUT + n_in)  # … at the RK4 stages at t + h/2
    u_end = np.zeros(U_INPUT + n_in)  # … at t + h
    q = np.empty(2)
    qd = np.empty(2)
    qdd = np.zeros(2)
    tau = np.zeros(2)
    tau_app = np.zeros(2)  # torque applied over the current period
    obs = np.zeros(6)  # observer state, see observer_update
    ym = np.zeros(2)  # measured positions (as the controller receives them)
    tau_prev = np.zeros(2)  # torque the controller commanded (saturated) last period
    # With ``eso_interaction``: the measured interaction torque of the previous sample (what
    # the controller's aux held) and the ESO's input τ_sat + F built from it.
    force_prev = np.zeros(2)
    eso_in = np.zeros(2)
    acc_now = np.zeros(2)  # the ideal accelerometer's reading at the current sample
    y_out = np.zeros(2)  # the plant's interaction torque
    ref_buf = np.zeros(6)
    aux = np.zeros(N_AUX)
    n_int = out_int.shape[1]
    int_buf = np.zeros(n_int)
    # Ring buffers of the delays: raw sensor samples and saturated commands.
    n_sense = sense_delay + 1
    sense_buf = np.zeros((n_sense, _S_WIDTH))
    n_act = act_delay + 1
    act_buf = np.zeros((n_act, 2))
    ws = 0  # slot the current raw sample goes to
    wa = 0  # slot the current command goes to
    h = dt / substeps
    # Acceleration of the resting initial state, for the ideal sensor's first sample.
    for j in range(n_in):
        u[U_INPUT + j] = plant_in[0, j]
    plant(0.0, x, u, plant_p, k1)
    acc_now[0], acc_now[1] = k1[vel_off], k1[vel_off + 1]
    for k in range(n):
        t = k * dt
        # 1. The raw sample of this instant …
        slot = ws
        for j in range(2):
            y = x[pos_off + j] + pos_noise[k, j]
            if quantum > 0.0:
                y = quantum * math.floor(y / quantum + 0.5)
            sense_buf[slot, _S_POS + j] = y
            sense_buf[slot, _S_VEL + j] = x[vel_off + j] + vel_noise[k, j]
            sense_buf[slot, _S_ACC + j] = acc_now[j]
        if has_output:
            output(t, x, plant_p, y_out)
            for j in range(2):
                out_force[k, j] = y_out[j]
                sense_buf[slot, _S_FORCE + j] = y_out[j] + force_noise[k, j]
        # … and the one the controller receives, ``sense_delay`` periods old (the first
        # sample until there is an older one): the oldest slot of the ring, the one written
        # next (index arithmetic by comparison: an integer division per sample would cost
        # more than the rest of the bookkeeping).
        seen = 0
        if k >= sense_delay:
            seen = ws + 1
            if seen == n_sense:
                seen = 0
        ws += 1
        if ws == n_sense:
            ws = 0
        for j in range(2):
            ym[j] = sense_buf[seen, _S_POS + j]
        if estimator == 0:
            for j in range(2):
                q[j] = ym[j]
                qd[j] = sense_buf[seen, _S_VEL + j]
                qdd[j] = sense_buf[seen, _S_ACC + j]
        elif eso_interaction and estimator == 2:
            # The nominal model is the exoskeleton's own links, on which the user acts: the
            # joint torque over the last period was τ_sat + F, not τ_sat alone.
            for j in range(2):
                eso_in[j] = tau_prev[j] + force_prev[j]
            observer_update(estimator, k == 0, ym, obs, obs_gain, dt, eso_in, nominal,
                            q, qd, qdd)
        else:
            observer_update(estimator, k == 0, ym, obs, obs_gain, dt, tau_prev, nominal,
                            q, qd, qdd)
        # The controller reads and writes small reused buffers: passing row views (ref[k],
        # out_int[k]) costs a reference-count round trip per view, per step.
        for j in range(6):
            ref_buf[j] = ref[k, j]
        for j in range(N_AUX):
            aux[j] = aux_ref[k, j]
        if has_output:
            for j in range(2):
                aux[AUX_FORCE + j] = sense_buf[seen, _S_FORCE + j]
                out_force_meas[k, j] = aux[AUX_FORCE + j]
                force_prev[j] = aux[AUX_FORCE + j]
        controller(t, dt, q, qd, qdd, ref_buf, aux, gains, nominal, ctrl_state, tau, int_buf)
        for j in range(n_int):
            out_int[k, j] = int_buf[j]
        for j in range(nx):
            out_x[k, j] = x[j]
        aslot = wa
        for j in range(2):
            out_meas[k, j] = q[j]
            out_meas[k, 2 + j] = qd[j]
            out_acc[k, j] = qdd[j]
            out_tau_cmd[k, j] = tau[j]
            lim = tau_limit[j]
            sat = min(max(tau[j], -lim), lim)
            tau_prev[j] = sat
            act_buf[aslot, j] = sat
        # 2. The torque applied over this period: the command of ``act_delay`` periods ago
        # (none before the first one arrives).
        if k >= act_delay:
            oldest = wa + 1
            if oldest == n_act:
                oldest = 0
            for j in range(2):
                tau_app[j] = act_buf[oldest, j]
        wa += 1
        if wa == n_act:
            wa = 0
        for j in range(2):
            out_tau[k, j] = tau_app[j]
            u[U_ACTUATOR + j] = tau_app[j]
            u_mid[U_ACTUATOR + j] = tau_app[j]
            u_end[U_ACTUATOR + j] = tau_app[j]
        # 3. RK4 with the torque held, d(t) and the plant's inputs at each stage time (dist
        # and plant_in have a row per h/2).
        for sub in range(substeps):
            i0 = 2 * (k * substeps + sub)
            ts = t + sub * h
            for j in range(2):
                u[U_DISTURBANCE + j] = dist[i0, j]
                u[U_JOINT + j] = tau_app[j] + dist[i0, j]
                u_mid[U_DISTURBANCE + j] = dist[i0 + 1, j]
                u_mid[U_JOINT + j] = tau_app[j] + dist[i0 + 1, j]
                u_end[U_DISTURBANCE + j] = dist[i0 + 2, j]
                u_end[U_JOINT + j] = tau_app[j] + dist[i0 + 2, j]
            for j in range(n_in):
                u[U_INPUT + j] = plant_in[i0, j]
                u_mid[U_INPUT + j] = plant_in[i0 + 1, j]
                u_end[U_INPUT + j] = plant_in[i0 + 2, j]
            rk4_step(plant, ts, h, x, u, u_mid, u_end, plant_p, k1, k2, k3, k4, xs)
        finite = True
        for j in range(nx):
            if not math.isfinite(x[j]):
                finite = False
        if not finite:
            return k + 1
        if estimator == 0:
            # The ideal accelerometer reads the acceleration the held torque produces at the
            # end of the period: RK4's last stage, evaluated at t + h on the predicted state
            # (O(h³) from a fresh evaluation, and it costs nothing).
            acc_now[0], acc_now[1] = k4[vel_off], k4[vel_off + 1]
    return n


@dataclass(frozen=True, slots=True)
class SimulationResult:
    """Every sample of one leg's run (row k is control sample k, t = k·dt)."""

    t: np.ndarray  # [s] (N,)
    x: np.ndarray  # true plant state (N, n_x): [q1, q2, q̇1, q̇2, …]
    measured: np.ndarray  # (N, 4) what the controller saw: [q1, q2, q̇1, q̇2]
    acceleration: np.ndarray  # (N, 2) the q̈ the controller saw
    ref: np.ndarray  # (N, 6) [q_d, q̇_d, q̈_d]
    tau_cmd: np.ndarray  # [N·m] (N, 2) before saturation
    tau: np.ndarray  # [N·m] (N, 2) applied (saturated)
    disturbance: np.ndarray  # [N·m] (N, 2) d(t) at each control sample
    internals: np.ndarray  # (N, n_internals)
    internal_names: tuple[str, ...]
    torque_limit: np.ndarray  # [N·m] (2,)
    completed: int  # samples simulated before the end or a non-finite state
    # [N·m] (N, 2) interaction torque, human on exoskeleton, of the true state at each sample
    # (zeros for a plant without a user) and what the controller's aux[AUX_FORCE:+2] held
    # (with the force noise and the sensing delay).
    interaction: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    interaction_measured: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    state_names: tuple[str, ...] = ("q1", "q2", "qd1", "qd2")

    @property
    def diverged(self) -> bool:
        return self.completed < self.t.size

    def state(self, name: str) -> np.ndarray:
        """One column of the true state by its name, e.g. ``"theta1"`` (N,)."""
        if name not in self.state_names:
            raise ConfigError("name", f"{name!r} is not one of {', '.join(self.state_names)}")
        return self.x[:, self.state_names.index(name)]

    @property
    def q(self) -> np.ndarray:
        return self.x[:, 0:2]

    @property
    def error(self) -> np.ndarray:
        """Tracking error q_d − q [rad] (N, 2)."""
        return self.ref[:, 0:2] - self.x[:, 0:2]


def sample_disturbance(disturbance: Disturbance | None, n: int, dt: float,
                       substeps: int) -> np.ndarray:
    """d(t) on the grid of RK4 stage times (every h/2), shape (2·n·substeps + 1, 2)."""
    m = 2 * n * substeps + 1
    if disturbance is None:
        return np.zeros((m, 2))
    times = np.arange(m) * (dt / (2 * substeps))
    d = np.ascontiguousarray(disturbance.evaluate(times), dtype=np.float64)
    if d.shape != (m, 2):
        raise ConfigError("disturbance", f"a disturbance must return shape (N, 2), got {d.shape}")
    return d


def sample_plant_input(inputs: InputSignal | None, n: int, dt: float,
                       substeps: int) -> np.ndarray:
    """A plant's own inputs on the RK4 stage grid, shape (2·n·substeps + 1, width)."""
    m = 2 * n * substeps + 1
    if inputs is None:
        return np.zeros((m, 0))
    times = np.arange(m) * (dt / (2 * substeps))
    v = np.ascontiguousarray(inputs.evaluate(times), dtype=np.float64)
    if v.shape != (m, inputs.width):
        raise ConfigError("inputs", f"a plant input must return shape (N, {inputs.width}), "
                                    f"got {v.shape}")
    return v


def simulate(plant: TwoLinkParams | CompiledPlant, controller: Controller,
             reference: np.ndarray, x0: np.ndarray, torque_limit: np.ndarray,
             config: SimulationConfig, disturbance: Disturbance | None = None,
             plant_deriv: Any = rigid_deriv, plant_array: np.ndarray | None = None,
             aux_reference: np.ndarray | None = None,
             eso_interaction: bool = False) -> SimulationResult:
    """Run one leg's closed loop over the sampled ``reference`` (N, 6), one row per period.

    ``plant`` is either the rigid two-link parameters (integrated by ``plant_deriv`` over
    ``plant_array``, the original interface) or a :class:`CompiledPlant` (a SEA, a coupled
    virtual user, a plant with joint effects), which brings its own deriv, parameters,
    interaction-torque output and sampled inputs. ``aux_reference`` (N, N_AUX) is what the
    controller's ``aux`` holds at each sample (force references; zeros by default); when the
    plant has an output, aux[AUX_FORCE:AUX_FORCE+2] is overwritten every sample with the
    measured interaction torque.

    ``eso_interaction``: add that measured torque of the previous sample to the ``eso``
    estimator's torque input (module docstring, step 1) — for a controller whose nominal
    model is the exoskeleton's own links, on which the user acts. No effect with another
    estimator or a plant without an interaction output; off, the loop is exactly the
    original one (bit for bit).
    """
    ref = np.ascontiguousarray(reference, dtype=np.float64)
    n = ref.shape[0]
    if ref.ndim != 2 or ref.shape[1] != 6:
        raise ConfigError("reference", f"reference must have shape (N, 6), got {ref.shape}")
    if aux_reference is None:
        aux_ref = np.zeros((n, N_AUX))
    else:
        aux_ref = np.ascontiguousarray(aux_reference, dtype=np.float64)
        if aux_ref.shape != (n, N_AUX):
            raise ConfigError("aux_reference", f"aux_reference must have shape ({n}, {N_AUX}), "
                                               f"got {aux_ref.shape}")
    x0a = np.ascontiguousarray(x0, dtype=np.float64)
    dt, sub = config.dt, config.substeps
    sensor = config.sensor
    output: Any = no_output
    state_names: tuple[str, ...] = ("q1", "q2", "qd1", "qd2")
    motor_offset: int | None = None
    if isinstance(plant, CompiledPlant):
        if plant_array is not None:
            raise ConfigError("plant_array", "a CompiledPlant brings its own parameters; "
                                             "do not pass plant_array with it")
        deriv, p = plant.deriv, np.ascontiguousarray(plant.params, dtype=np.float64)
        if x0a.shape != (plant.n_state,):
            raise ConfigError("x0", f"x0 must have {plant.n_state} elements for the "
                                    f"{plant.name} plant, got {x0a.shape}")
        if plant.output is not None:
            output = plant.output
        state_names = plant.state_names
        motor_offset = plant.motor_offset
        plant_in = sample_plant_input(plant.inputs, n, dt, sub)
    else:
        deriv = plant_deriv
        p = plant.to_array() if plant_array is None else np.ascontiguousarray(plant_array)
        if plant_array is None and x0a.shape != (N_STATE,):
            raise ConfigError("x0", f"x0 must have {N_STATE} elements, got {x0a.shape}")
        if x0a.size != N_STATE:
            state_names = tuple(f"x{i}" for i in range(x0a.size))
        plant_in = sample_plant_input(None, n, dt, sub)
    if sensor.measure == "motor":
        if motor_offset is None:
            raise ConfigError("measure", "measure = 'motor' needs a plant with motor "
                                         "encoders (a flexible-joint plant, exocore.models.sea)")
        pos_off, vel_off = motor_offset, motor_offset + 2
    else:
        pos_off, vel_off = 0, 2
    has_output = output is not no_output
    rng = np.random.default_rng(config.seed)
    pos_noise = (rng.normal(0.0, sensor.position_noise, (n, 2)) if sensor.position_noise > 0
                 else np.zeros((n, 2)))
    vel_noise = (rng.normal(0.0, sensor.velocity_noise, (n, 2)) if sensor.velocity_noise > 0
                 else np.zeros((n, 2)))
    # Drawn after the others, so adding force noise leaves the encoder noise unchanged.
    force_noise = (rng.normal(0.0, sensor.force_noise, (n, 2))
                   if sensor.force_noise > 0 and has_output else np.zeros((n, 2)))
    dist = sample_disturbance(disturbance, n, dt, sub)
    estimator = ESTIMATORS.index(sensor.estimator)
    obs_gain = observer_gains(sensor.observer_bandwidth, dt)
    n_int = len(controller.internals)
    # The record: one allocation carved into C-contiguous blocks. A single large buffer gets
    # transparent huge pages (numpy advises them from 4 MiB), so writing every sample costs a
    # few page faults instead of one per 4 KiB.
    # The interaction-torque blocks only when the plant has an output (the loop does not touch
    # them otherwise; a plant without a user records zeros).
    widths = (x0a.size, 4, 2, 2, 2, max(n_int, 1)) + ((2, 2) if has_output else ())
    record = np.zeros(n * sum(widths))
    blocks, offset = [], 0
    for w in widths:
        blocks.append(record[offset:offset + n * w].reshape(n, w))
        offset += n * w
    out_x, out_meas, out_acc, out_tau_cmd, out_tau, out_int = blocks[0:6]
    if has_output:
        out_force, out_force_meas = blocks[6], blocks[7]
    else:
        out_force = out_force_meas = np.zeros((1, 2))  # never written
    completed = _run_loop(
        controller.kernel, deriv, output, controller.gains_array(), controller.nominal_array(),
        controller.initial_state(), p, x0a, ref, aux_ref, dist, plant_in, pos_noise,
        vel_noise, force_noise, np.ascontiguousarray(torque_limit, dtype=np.float64),
        sensor.quantum, estimator, obs_gain, dt, sub, pos_off, vel_off, has_output,
        int(config.delays.sensing), int(config.delays.actuation), bool(eso_interaction),
        out_x, out_meas, out_tau_cmd, out_tau, out_int, out_acc, out_force, out_force_meas)
    return SimulationResult(
        t=np.arange(n) * dt, x=out_x, measured=out_meas, acceleration=out_acc, ref=ref,
        tau_cmd=out_tau_cmd, tau=out_tau, disturbance=dist[0:2 * n * sub:2 * sub].copy(),
        internals=out_int[:, :n_int], internal_names=tuple(controller.internals),
        torque_limit=np.asarray(torque_limit, dtype=float), completed=int(completed),
        interaction=out_force if has_output else np.zeros((n, 2)),
        interaction_measured=out_force_meas if has_output else np.zeros((n, 2)),
        state_names=state_names)
