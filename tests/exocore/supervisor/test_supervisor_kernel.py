"""The compiled supervisor (exocore/supervisor_kernel.py) against its oracle, exocore/supervisor.py:
bit-identical torques and states over runs of periods drawn with NaN, ±inf, subnormals, zeros
and bit-identical readings; every fault kind by example; the packing of states (a fresh
default state's pairs, integers stored as floats); and the module's boundaries."""

from __future__ import annotations

import ast
import math
import struct
from dataclasses import fields, replace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exocore import supervisor_kernel as sk
from exocore.lifecycle import Fault
from exocore.supervisor import (
    SafetyLimits,
    SupervisorInput,
    SupervisorState,
    acknowledge,
    shape_torque,
    supervise,
)
from exocore.validation import ConfigError
from tests.support.paths import REPO
from tests.support.supervisor import DT
from tests.support.supervisor import supervisor_input as u

INF = math.inf
NAN = math.nan
TINY = 5e-324  # the smallest subnormal
TWO_PI = 2 * math.pi
LIM = SafetyLimits(rom_low=(-1.9, 0.0), rom_high=(0.0, 1.1), braking_zone=0.1,
                   max_speed=(3.0, 0.5), torque_limit=(20.0, 5.6), torque_rate=(2000.0, 1000.0))
#: LIM with a second position sensor on both joints, 5 mrad apart at most.
LIM_RED = replace(LIM, redundancy_tolerance=(0.005, 0.005))
PER_JOINT = ("tau_prev", "q_prev", "changed_at", "predicted_speed", "predicted_travel",
             "model_bias", "rest_accel", "window_accel")


# ------------------------------------------------------------------ comparison
def _bits(x: float) -> int:
    return int(struct.unpack("<q", struct.pack("<d", x))[0])


def same_float(a: float, b: float) -> bool:
    """Bit for bit (so 0.0 is not −0.0), any NaN equal to any NaN."""
    return (math.isnan(a) and math.isnan(b)) or _bits(float(a)) == _bits(float(b))


def fitted(s: SupervisorState, n: int) -> SupervisorState:
    """``s`` as the oracle reads it: a per-joint tuple of another length is NaN per joint."""
    kw: dict[str, Any] = {name: getattr(s, name) if len(getattr(s, name)) == n else (NAN,) * n
                          for name in PER_JOINT if name != "tau_prev"}
    # The disagreement counts of a fresh default state read as 0 per joint.
    kw["disagree_count"] = s.disagree_count if len(s.disagree_count) == n else (0,) * n
    return replace(s, **kw)


def assert_same_state(oracle: SupervisorState, kernel: SupervisorState, n: int) -> None:
    oracle = fitted(oracle, n)
    for f in fields(SupervisorState):
        a, b = getattr(oracle, f.name), getattr(kernel, f.name)
        if isinstance(a, tuple):
            assert len(a) == len(b) and all(map(same_float, a, b)), (f.name, a, b)
        elif isinstance(a, float):
            assert same_float(a, b), (f.name, a, b)
        else:
            assert type(a) is type(b) and a == b, (f.name, a, b)


def assert_same_torque(oracle: tuple[float, ...], kernel: np.ndarray) -> None:
    assert len(oracle) == kernel.size and all(map(same_float, oracle, kernel.tolist())), \
        (oracle, kernel.tolist())


def run_both(lim: SafetyLimits, state: SupervisorState, inputs: list[SupervisorInput],
             acks: list[bool] | None = None) -> SupervisorState:
    """Every input through the oracle and the kernel (into a second array, and in place),
    the state fed back, ``acks[i]`` acknowledging after period i; asserts they agree after
    every period and returns the oracle's last state."""
    n = lim.n_joints
    limits = sk.pack_limits(lim)
    arr = sk.pack_state(state, n)
    in_place = arr.copy()
    tau, tau_in_place = np.full(n, 7.0), np.full(n, 7.0)
    for i, x in enumerate(inputs):
        packed = sk.pack_input(x)
        tau_py, state = supervise(lim, state, x)
        out = np.full_like(arr, 7.0)
        detected = sk.supervise_kernel(limits, arr, packed, out, tau)
        sk.supervise_kernel(limits, in_place, packed, in_place, tau_in_place)
        assert detected == int(state.detected)
        assert_same_torque(tau_py, tau)
        assert_same_torque(tau_py, tau_in_place)
        assert_same_state(state, sk.unpack_state(out), n)
        assert_same_state(state, sk.unpack_state(in_place), n)
        arr = out
        if acks is not None and acks[i]:
            state = acknowledge(state)
            sk.acknowledge_kernel(arr)
            sk.acknowledge_kernel(in_place)
            assert_same_state(state, sk.unpack_state(arr), n)
            assert_same_state(state, sk.unpack_state(in_place), n)
    return state


# ------------------------------------------------------------------ strategies
# Every strategy is built once: building one per draw (bounds that depend on the limits)
# cost ten times the test itself. A value between drawn bounds is the bounds mixed by a
# drawn fraction.
SPECIALS = [NAN, INF, -INF, TINY, -TINY, 1e-310, -1e-310, 0.0, -0.0]
SPECIAL = st.sampled_from(SPECIALS)
UNIT = st.floats(0.0, 1.0)  # short fractions mostly (0.5, 0.25, …): products that round exactly
MANTISSA = st.integers(0, 2**53)  # any 53 bits: products that round (and fuse) differently
KIND = st.integers(0, 3)
BOOL = st.booleans()
OFTEN = st.sampled_from([True, True, True, False])
RARELY = st.sampled_from([False, False, False, False, False, True])
MOSTLY = st.sampled_from([True] * 7 + [False])
ABSENT = st.sampled_from([False, True])
SELDOM = st.integers(0, 199)  # 0: one period in two hundred


def between(draw: st.DrawFn, lo: float, hi: float) -> float:
    """A finite value in [lo, hi] (both ends included)."""
    f = draw(UNIT) if draw(BOOL) else draw(MANTISSA) / 2**53
    return min(max(lo + f * (hi - lo), lo), hi)


def value(draw: st.DrawFn, lo: float, hi: float, *picks: float) -> float:
    """In [lo, hi] mostly, one of ``picks`` (the interesting values) or a special value often."""
    kind = draw(KIND)
    if kind == 0:
        return draw(SPECIAL)
    if kind == 1 and picks:
        return picks[draw(st.integers(0, len(picks) - 1))]
    return between(draw, lo, hi)


def per_joint(draw: st.DrawFn, n: int, lo: float, hi: float, *picks: float
              ) -> tuple[float, ...]:
    return tuple(value(draw, lo, hi, *picks) for _ in range(n))


def in_range(draw: st.DrawFn, lo: float, hi: float, *picks: float) -> float:
    """A valid limit: in [lo, hi], often one of ``picks`` (ends of the valid range)."""
    if len(picks) > 0 and draw(BOOL):
        return picks[draw(st.integers(0, len(picks) - 1))]
    return between(draw, lo, hi)


def safety_limits(draw: st.DrawFn, n: int) -> SafetyLimits:
    lows, highs = [], []
    for _ in range(n):
        lo = in_range(draw, -TWO_PI, TWO_PI - 0.1, -1.9, 0.0, -0.2)
        hi = in_range(draw, lo + 1e-3, TWO_PI, lo + 1e-3, min(lo + 1.1, TWO_PI))
        lows.append(lo)
        highs.append(hi)
    span = min(h - lo for lo, h in zip(lows, highs, strict=True))
    return SafetyLimits(
        rom_low=tuple(lows), rom_high=tuple(highs),
        braking_zone=in_range(draw, 0.0, span / 2.0, 0.0, span / 2.0),
        max_speed=tuple(in_range(draw, 0.01, 20.0, 0.01, 0.5, 3.0) for _ in range(n)),
        torque_limit=tuple(in_range(draw, 0.0, 200.0, 0.0, 5.6, 20.0) for _ in range(n)),
        torque_rate=tuple(in_range(draw, 1.0, 1e5, 1.0, 2000.0, 1e5) for _ in range(n)),
        tracking_error=in_range(draw, 1e-3, math.pi, 1e-3),
        tracking_time=in_range(draw, 0.0, 10.0, 0.0, DT, 0.5),
        speed_fault_factor=in_range(draw, 1.0, 10.0, 1.0),
        plausible_margin=in_range(draw, 0.0, math.pi, 0.0),
        stuck_time=in_range(draw, 0.01, 10.0, 0.01, 0.3),
        stuck_speed=in_range(draw, 0.0, 10.0, 0.0, 0.1),
        bridge_error_budget=draw(st.integers(0, 3)), overrun_budget=draw(st.integers(0, 5)),
        stall_time=in_range(draw, 1e-4, 10.0, 0.05),
        heartbeat_timeout=in_range(draw, 0.05, 600.0, 1.0),
        frozen_travel=in_range(draw, 1e-4, 1.0, 1e-4, 0.01),
        frozen_window=in_range(draw, 1e-3, 1.0, 1e-3, 0.05),
        frozen_tissue_stiffness=in_range(draw, 0.0, 1000.0, 0.0, 2.0, 1000.0),
        frozen_rest_frequency=in_range(draw, 0.05, 20.0, 0.05, 0.5, 20.0),
        # A second position sensor on some joints (NaN: none), judged over a few periods.
        redundancy_tolerance=tuple(NAN if draw(BOOL) else in_range(draw, 1e-5, 1.0, 1e-5,
                                                                    0.005, 1.0)
                                   for _ in range(n)),
        disagree_periods=draw(st.integers(1, 4)),
        disagree_time=in_range(draw, 1e-4, 1.0, 1e-4, 0.003, 0.01))


def reading(draw: st.DrawFn, lim: SafetyLimits, j: int) -> float:
    """A reading of joint j: inside, at, near and past its ends, beyond the plausible range,
    or special."""
    lo, hi, m, w = lim.rom_low[j], lim.rom_high[j], lim.plausible_margin, lim.braking_zone
    if draw(BOOL):
        return between(draw, lo, hi)
    return value(draw, lo - m - 1.0, hi + m + 1.0, lo, hi, lo + w / 2, hi - w / 2, lo - m,
                 hi + m, math.nextafter(lo - m, -INF), math.nextafter(hi + m, INF))


def model(draw: st.DrawFn, n: int) -> tuple[float, ...] | None:
    return None if draw(ABSENT) else per_joint(draw, n, -200.0, 200.0, 0.0, 50.0, -50.0)


def stiffness(draw: st.DrawFn, n: int) -> tuple[float, ...] | None:
    """A gravity stiffness [N·m/rad]: negative (a limb above its pivot) as often as not."""
    return None if draw(ABSENT) else per_joint(draw, n, -50.0, 50.0, 0.0, -2.0, 1e300)


def inertia(draw: st.DrawFn, n: int) -> tuple[float, ...] | None:
    """An inertia [kg·m²], zero, negative and subnormal among them (no pendulum: ω_min)."""
    return None if draw(ABSENT) else per_joint(draw, n, 1e-3, 2.0, 0.0, -0.1, 0.05)


def clean(draw: st.DrawFn, lo: float, hi: float, *picks: float) -> float:
    """In [lo, hi] or one of ``picks``, never special."""
    if len(picks) > 0 and draw(BOOL):
        return picks[draw(st.integers(0, len(picks) - 1))]
    return between(draw, lo, hi)


def period(draw: st.DrawFn, lim: SafetyLimits, t: float, dt: float,
           last_q: tuple[float, ...] | None, wild: bool) -> SupervisorInput:
    """One period's input; each joint's reading often bit-identical to ``last_q``'s.

    A wild period draws every value with special ones and every flag; a clean one finite
    values near the limits and a healthy loop, so that the rules behind the early returns
    (overspeed, the frozen watch, stuck readings, tracking) are reached and their timers run.
    """
    n = lim.n_joints
    if wild:
        q = tuple(last_q[j] if last_q is not None and draw(OFTEN) else reading(draw, lim, j)
                  for j in range(n))
        return SupervisorInput(
            t=t, dt=dt, q=q, qd=per_joint(draw, n, -40.0, 40.0, 0.0),
            q_ref=tuple(q[j] if draw(BOOL) else value(draw, -7.0, 7.0) for j in range(n)),
            qd_ref=per_joint(draw, n, -2.0, 2.0, 0.0, 0.5),
            tau_cmd=per_joint(draw, n, -300.0, 300.0),
            tracking=draw(OFTEN), bridge_ok=draw(OFTEN), missed_deadline=draw(RARELY),
            lateness=0.0 if draw(OFTEN) else value(draw, 0.0, 0.1),
            heartbeat_age=0.0 if draw(BOOL) else value(draw, -1.0, 2.0),
            heartbeat_required=draw(BOOL), recorder_overflow=draw(RARELY),
            calibrated=draw(OFTEN), qdd_model=model(draw, n), qdd_bias=model(draw, n),
            qdd_row=model(draw, n), rest_stiffness=stiffness(draw, n),
            rest_inertia=inertia(draw, n), q_redundant=second_reading(draw, q, True))
    q = tuple(last_q[j] if last_q is not None and draw(OFTEN)
              else (lim.rom_low[j], lim.rom_high[j])[draw(st.integers(0, 1))] if draw(RARELY)
              else between(draw, lim.rom_low[j], lim.rom_high[j]) for j in range(n))
    fast = [lim.speed_fault_factor * v for v in lim.max_speed]
    err = 2.0 * lim.tracking_error
    return SupervisorInput(
        t=t, dt=dt, q=q,
        qd=tuple(clean(draw, -1.1 * fast[j], 1.1 * fast[j], 0.0, fast[j], -fast[j])
                 for j in range(n)),
        q_ref=tuple(q[j] + clean(draw, -err, err, 0.0) for j in range(n)),
        qd_ref=tuple(clean(draw, -2.0, 2.0, 0.0, lim.stuck_speed, -lim.stuck_speed)
                     for j in range(n)),
        tau_cmd=tuple(clean(draw, -300.0, 300.0, 0.0) for _ in range(n)),
        tracking=draw(MOSTLY), bridge_ok=draw(MOSTLY),
        missed_deadline=draw(RARELY),
        qdd_model=None if draw(RARELY) else tuple(clean(draw, -200.0, 200.0, 50.0, -50.0)
                                                   for _ in range(n)),
        qdd_bias=None if draw(BOOL) else tuple(clean(draw, -50.0, 50.0, 0.0)
                                               for _ in range(n)),
        qdd_row=None if draw(BOOL) else tuple(clean(draw, -200.0, 200.0, 0.0, 50.0, -50.0)
                                              for _ in range(n)),
        rest_stiffness=None if draw(RARELY) else tuple(
            clean(draw, -50.0, 200.0, 0.0, -2.0, 1e300) for _ in range(n)),
        rest_inertia=None if draw(RARELY) else tuple(
            clean(draw, 1e-3, 2.0, 0.0, -0.1, TINY, 0.05) for _ in range(n)),
        q_redundant=second_reading(draw, q, False))


def second_reading(draw: st.DrawFn, q: tuple[float, ...], wild: bool
                   ) -> tuple[float, ...] | None:
    """The second position sensors' reading: absent (None: NaN on every joint), or each
    joint's reading off by a little (inside and outside the tolerances drawn, exactly at
    5 mrad), lost (NaN), or (wild) anything special."""
    if draw(RARELY):
        return None
    out = []
    for qj in q:
        if wild and draw(KIND) == 0:
            out.append(draw(SPECIAL))
        elif draw(RARELY):
            out.append(NAN)
        else:
            out.append(qj + clean(draw, -0.02, 0.02, 0.0, 0.005, -0.005, 2.0))
    return tuple(out)


def resting_run(draw: st.DrawFn, lim: SafetyLimits, t: float, dt: float
                ) -> list[SupervisorInput]:
    """A leg held still while the controller drives, for long enough to pass
    ``frozen_window`` and be judged at rest: each joint's reading unchanged (it changes in
    one period in two hundred, as the controller stops driving and the model drops out),
    under a steady model acceleration with a little noise; from a drawn period the row's
    acceleration departs from it by a drawn step, so the rest stage both holds (small steps,
    stiff pendulums) and trips (large ones)."""
    n = lim.n_joints
    count = draw(st.integers(10, 60))
    base = [clean(draw, -50.0, 50.0, 0.0) for _ in range(n)]
    step = [clean(draw, -200.0, 200.0, 0.0, 1.0, -20.0) for _ in range(n)]
    departs_at = draw(st.integers(0, count))
    with_row = draw(BOOL)
    bias = None if draw(BOOL) else tuple(clean(draw, -5.0, 5.0, 0.0) for _ in range(n))
    stiff = None if draw(RARELY) else tuple(clean(draw, -50.0, 200.0, 0.0, -2.0, 100.0)
                                            for _ in range(n))
    inert = None if draw(RARELY) else tuple(clean(draw, 1e-3, 2.0, 0.0, -0.1, 0.05, TINY)
                                            for _ in range(n))
    q: tuple[float, ...] = ()
    inputs = []
    for i in range(count):
        q = tuple(between(draw, lim.rom_low[j], lim.rom_high[j]) if not q or draw(SELDOM) == 0
                  else q[j] for j in range(n))
        accel = tuple(base[j] + clean(draw, -1.0, 1.0, 0.0) for j in range(n))
        row = tuple(accel[j] + (step[j] if i >= departs_at else 0.0) for j in range(n))
        inputs.append(SupervisorInput(
            t=t, dt=dt, q=q, qd=tuple(0.0 if draw(OFTEN) else clean(draw, -0.01, 0.01)
                                      for _ in range(n)),
            q_ref=q, qd_ref=(0.0,) * n, tau_cmd=tuple(clean(draw, -30.0, 30.0, 0.0)
                                                      for _ in range(n)),
            tracking=draw(SELDOM) != 0, qdd_model=None if draw(SELDOM) == 0 else accel,
            qdd_bias=bias, qdd_row=row if with_row else None, rest_stiffness=stiff,
            rest_inertia=inert, q_redundant=q))
        t += dt
    return inputs


def since(draw: st.DrawFn, t: float, wild: bool) -> float:
    """A timer's start: not running, shortly before t, or (wild) special."""
    kind = draw(KIND)
    if kind == 0:
        return NAN
    picks = (t, t - 0.01, t - 0.05, t - 0.3, t - 0.5)
    return value(draw, t - 2.0, t, *picks) if wild else clean(draw, t - 2.0, t, *picks)


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[SafetyLimits, SupervisorState, list[SupervisorInput],
                                        list[bool]]:
    """Limits, a state and a run of periods (a period's t after the last's by dt, mostly),
    wild or clean (see :func:`period`), or a resting run (:func:`resting_run`) from a state
    whose frozen watch may be inside its window, past it or at rest already."""
    n = draw(st.sampled_from([2, 2, 1, 3]))
    lim = safety_limits(draw, n)
    wild = draw(BOOL)
    resting = not wild and draw(BOOL)
    if resting:
        lim = replace(lim, frozen_window=clean(draw, 1e-3, 0.02, 1e-3, 0.005))
    t = value(draw, 0.0, 100.0, 0.0) if wild else clean(draw, 0.0, 100.0, 0.0)
    dt = DT if draw(OFTEN) else (value if wild else clean)(draw, 1e-4, 0.05)
    run = resting_run(draw, lim, t, dt) if resting else [period(draw, lim, t, dt, None, wild)]
    first = run[0]
    if resting:
        # A frozen watch that has been running: its window open, ended or at rest.
        watch: dict[str, Any] = dict(
            predicted_speed=tuple(clean(draw, -0.05, 0.05, 0.0, NAN) for _ in range(n)),
            predicted_travel=tuple(clean(draw, -0.005, 0.005, 0.0, NAN) for _ in range(n)),
            model_bias=tuple(clean(draw, -5.0, 5.0, 0.0) for _ in range(n)),
            rest_accel=tuple(NAN if draw(BOOL) else clean(draw, -50.0, 50.0, 0.0)
                             for _ in range(n)),
            window_accel=tuple(clean(draw, -2.0, 2.0, 0.0, NAN) for _ in range(n)))
    else:
        watch = dict(predicted_speed=per_joint(draw, n, -5.0, 5.0, NAN),
                     predicted_travel=per_joint(draw, n, -0.05, 0.05, NAN),
                     model_bias=per_joint(draw, n, -50.0, 50.0, NAN),
                     rest_accel=per_joint(draw, n, -50.0, 50.0, NAN, NAN, 0.0),
                     window_accel=per_joint(draw, n, -5.0, 5.0, NAN, 0.0))
    state = SupervisorState(
        tau_prev=per_joint(draw, n, -250.0, 250.0),
        tracking_since=since(draw, t, wild), stuck_since=since(draw, t, wild),
        q_prev=tuple(first.q[j] if draw(OFTEN) else value(draw, -7.0, 7.0) for j in range(n)),
        bridge_errors=draw(st.integers(0, lim.bridge_error_budget + 1)),
        overruns=draw(st.integers(0, lim.overrun_budget + 1)),
        fault=Fault.NONE if draw(BOOL) else draw(st.sampled_from(list(Fault))),
        fault_joint=draw(st.integers(-1, n - 1)),
        changed_at=tuple(since(draw, t, wild) for _ in range(n)),
        detected=draw(st.sampled_from(list(Fault))),
        disagree_count=tuple(draw(st.integers(0, 4)) for _ in range(n)), **watch)
    if resting:
        return lim, state, run, [draw(SELDOM) == 0 for _ in run]
    inputs = [first]
    for _ in range(draw(st.integers(0, 7))):
        if draw(OFTEN):
            t += dt if draw(OFTEN) else (value if wild else clean)(draw, 0.0, 0.5, dt)
        else:
            t = (value if wild else clean)(draw, 0.0, 100.0)
        inputs.append(period(draw, lim, t, dt, inputs[-1].q, wild))
    acks = [draw(RARELY) for _ in inputs]
    return lim, state, inputs, acks


CASES = settings(max_examples=1000, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# ------------------------------------------------------------------ property test
@CASES
@given(scenarios())
def test_the_kernels_supervise_and_shape_torque_as_the_oracle_bit_for_bit(
        scenario: tuple[SafetyLimits, SupervisorState, list[SupervisorInput], list[bool]]
) -> None:
    """Over each run: the state's round trip through its array, shape_torque_kernel on each
    period's command from the state's last torque, and the run through supervise_kernel
    (separate and in place) with its acknowledgements."""
    lim, state, inputs, acks = scenario
    n = lim.n_joints
    assert_same_state(state, sk.unpack_state(sk.pack_state(state, n)), n)
    limits = sk.pack_limits(lim)
    out = np.full(n, 7.0)
    tau_prev = state.tau_prev
    for x in inputs:
        expected = shape_torque(lim, x.q, x.qd, x.tau_cmd, tau_prev, x.dt)
        sk.shape_torque_kernel(limits, np.array(x.q), np.array(x.qd), np.array(x.tau_cmd),
                               np.array(tau_prev), x.dt, out)
        assert_same_torque(expected, out)
        tau_prev = expected
    run_both(lim, state, inputs, acks)


def rest_stage(lim: SafetyLimits, state: SupervisorState, inputs: list[SupervisorInput],
               acks: list[bool]) -> tuple[int, bool]:
    """Through the oracle: (the most periods a joint was judged at rest after its window
    ended within the run, whether the rest stage tripped such a joint)."""
    n = lim.n_joints
    entered = [False] * n
    judged = [0] * n
    longest, tripped = 0, False
    for x, ack in zip(inputs, acks, strict=True):
        before = fitted(state, n)
        _, state = supervise(lim, state, x)
        for j in range(n):
            was, now = before.rest_accel[j], state.rest_accel[j]
            if math.isnan(was) and not math.isnan(now):
                entered[j], judged[j] = True, 0
            elif math.isnan(now):
                entered[j] = False
            elif entered[j]:
                judged[j] += 1
                longest = max(longest, judged[j])
                tripped = tripped or (state.detected is Fault.SENSOR_STUCK
                                      and abs(state.predicted_travel[j]) > lim.frozen_travel)
        if ack:
            state = acknowledge(state)
    return longest, tripped


def test_seeded_resting_runs_hold_in_the_rest_stage_and_trip_in_it_as_the_oracle() -> None:
    """The rest stage, deterministically (the property test draws it too, but how often
    depends on Hypothesis's generation): seeded resting runs — an unchanged reading past a
    window of 1–20 ms under a steady model acceleration with chatter, then a step departure
    of the joint's row, with or without a pendulum's stiffness and inertia — agree with the
    oracle bit for bit, and among them some stay at rest for many periods and some trip."""
    rng = np.random.default_rng(21)
    seen: list[tuple[int, bool]] = []
    for _ in range(40):
        lim = replace(LIM, frozen_window=float(rng.uniform(1e-3, 0.02)))
        steady, step = float(rng.uniform(-5.0, 5.0)), float(rng.choice([0.0, 0.5, 20.0]))
        onset = int(rng.integers(30, 120))
        pendulum = bool(rng.integers(0, 2))
        stiffness = (float(rng.uniform(-5.0, 50.0)), float(rng.uniform(-5.0, 5.0)))
        inertia = (float(rng.uniform(0.01, 0.5)), float(rng.uniform(0.005, 0.05)))
        chatter = rng.uniform(-1.0, 1.0, size=200)
        inputs = [u(0.0, q=(-1.01, 0.5))]
        for k in range(1, 200):
            a = steady + chatter[k] + (step if k >= onset else 0.0)
            inputs.append(u(k * DT, qdd_model=(a, 0.0), qdd_bias=(0.0, 0.0),
                            qdd_row=(a, 0.0), rest_stiffness=stiffness if pendulum else None,
                            rest_inertia=inertia if pendulum else None))
        run_both(lim, SupervisorState(), inputs)
        seen.append(rest_stage(lim, SupervisorState(), inputs, [False] * len(inputs)))
    assert sum(longest >= 20 for longest, _ in seen) >= 5, seen
    assert sum(tripped for _, tripped in seen) >= 5, seen


# ------------------------------------------------------------------ every fault by example
def hold(n: int, **kw: object) -> list[SupervisorInput]:
    """n periods of the default input with ``kw``, t = i·DT."""
    return [u(i * DT, **kw) for i in range(n)]


FAULT_RUNS: list[tuple[str, list[SupervisorInput], Fault, int]] = [
    ("recorder", hold(1, recorder_overflow=True), Fault.RECORDER_OVERFLOW, -1),
    ("bridge", hold(LIM.bridge_error_budget + 1, bridge_ok=False), Fault.BRIDGE, -1),
    ("stall", hold(1, lateness=0.06), Fault.STALL, -1),
    ("stall, NaN period", hold(1, dt=NAN), Fault.STALL, -1),
    ("overrun", hold(LIM.overrun_budget + 1, missed_deadline=True), Fault.OVERRUN, -1),
    ("heartbeat", hold(1, heartbeat_required=True, heartbeat_age=1.5), Fault.HEARTBEAT, -1),
    ("heartbeat, -inf age", hold(1, heartbeat_required=True, heartbeat_age=-INF),
     Fault.HEARTBEAT, -1),
    ("sensor NaN", hold(1, q=(-1.0, NAN)), Fault.SENSOR_NAN, 1),
    ("speed NaN", hold(1, qd=(INF, 0.0)), Fault.SENSOR_NAN, 0),
    ("model NaN", hold(1, qdd_model=(0.0, 0.0), qdd_bias=(NAN, 0.0)), Fault.SENSOR_NAN, -1),
    ("row NaN", hold(1, qdd_model=(0.0, 0.0), qdd_row=(0.0, INF)), Fault.SENSOR_NAN, -1),
    ("stiffness NaN", hold(1, rest_stiffness=(-INF, 0.0)), Fault.SENSOR_NAN, -1),
    ("inertia NaN", hold(1, rest_inertia=(0.1, NAN)), Fault.SENSOR_NAN, -1),
    ("sensor range", hold(1, q=(-1.0, 1.1 + math.radians(15.0) + 1e-9)), Fault.SENSOR_RANGE, 1),
    ("control NaN", hold(1, tau_cmd=(1.0, NAN)), Fault.CONTROL_NAN, 1),
    # The second sensors (LIM_RED: 5 mrad on both joints) 6 mrad apart on joint 1 for three
    # periods, or lost on joint 0.
    ("sensors disagree", hold(LIM_RED.disagree_periods, q_redundant=(-1.0, 0.506)),
     Fault.SENSOR_DISAGREE, 1),
    ("second sensor lost", hold(LIM_RED.disagree_periods, q_redundant=(NAN, 0.5)),
     Fault.SENSOR_DISAGREE, 0),
    ("reference NaN", hold(1, qd_ref=(-INF, 0.0)), Fault.CONTROL_NAN, 0),
    ("overspeed", hold(1, qd=(0.0, 0.5 * 1.5 + 0.01)), Fault.OVERSPEED, 1),
    # Frozen: 50 rad/s² predicted, the reading bit-identical: 10 mrad after about 20 periods.
    ("frozen", hold(40, qdd_model=(50.0, 0.0)), Fault.SENSOR_STUCK, 0),
    # Frozen at rest: the window (50 periods) passes under no model acceleration, then
    # joint 1's row asks 10 rad/s² of the slowest pendulum (10/π² ≈ 0.1 rad at rest).
    ("frozen at rest", hold(60, qdd_model=(0.0, 0.0))
     + [u(i * DT, qdd_model=(0.0, 0.0), qdd_row=(0.0, 10.0)) for i in range(60, 200)],
     Fault.SENSOR_STUCK, 1),
    # Stuck: the reference moves, the readings stand still for stuck_time.
    ("stuck", hold(round(LIM.stuck_time / DT) + 2, qd_ref=(0.0, 0.5)), Fault.SENSOR_STUCK, 1),
    ("tracking", hold(round(LIM.tracking_time / DT) + 2, q_ref=(-1.0, 0.5 + 0.2)),
     Fault.TRACKING, 1),
]


@pytest.mark.parametrize(("inputs", "fault", "joint"), [r[1:] for r in FAULT_RUNS],
                         ids=[r[0] for r in FAULT_RUNS])
def test_every_fault_kind_latches_as_in_the_oracle(inputs: list[SupervisorInput], fault: Fault,
                                                   joint: int) -> None:
    lim = LIM_RED if fault is Fault.SENSOR_DISAGREE else LIM
    state = run_both(lim, SupervisorState(), inputs)
    assert (state.fault, state.fault_joint) == (fault, joint)
    # Latched: a clean period keeps it, and shows nothing itself; acknowledging clears it.
    clean_input = u(1.0, q_redundant=(-1.0, 0.5)) if lim is LIM_RED else u(1.0)
    state = run_both(lim, state, [clean_input], [True])
    assert state.fault is Fault.NONE and state.detected is Fault.NONE


def test_a_stiff_pendulum_at_rest_holds_what_the_slowest_one_trips_on() -> None:
    """The same departure after the window, 10 rad/s² on joint 0: with a gravity stiffness of
    100 N·m/rad over 0.05 kg·m² (ω² = 2040/s²) it settles at 5 mrad, under frozen_travel;
    the slowest pendulum (an inertia of zero has none) trips."""
    before = hold(60, qdd_model=(0.0, 0.0))

    def rest(inertia: tuple[float, ...]) -> list[SupervisorInput]:
        return [u(i * DT, qdd_model=(0.0, 0.0), qdd_row=(10.0, 0.0), rest_stiffness=(100.0, -3.0),
                  rest_inertia=inertia) for i in range(60, 400)]

    held = run_both(LIM, SupervisorState(), before + rest((0.05, 0.05)))
    assert held.detected is Fault.NONE and held.fault is Fault.NONE
    assert 4e-3 < held.predicted_travel[0] < 5e-3 and not math.isnan(held.rest_accel[0])
    tripped = run_both(LIM, SupervisorState(), before + rest((0.0, 0.05)))
    assert (tripped.fault, tripped.fault_joint) == (Fault.SENSOR_STUCK, 0)


def test_a_lost_bridge_holds_the_torque_and_the_reading() -> None:
    limits = sk.pack_limits(LIM)
    state = sk.pack_state(SupervisorState(tau_prev=(3.0, -2.0), q_prev=(-0.9, 0.4)), 2)
    tau = np.zeros(2)
    sk.supervise_kernel(limits, state, sk.pack_input(u(0.0, bridge_ok=False, q=(NAN, NAN))),
                        state, tau)
    assert tau.tolist() == [3.0, -2.0]
    held = sk.unpack_state(state)
    assert held.q_prev == (-0.9, 0.4) and held.tau_prev == (3.0, -2.0)
    assert held.bridge_errors == 1 and held.fault is Fault.NONE


# ------------------------------------------------------------------ packing
@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_fresh_default_state_packs_as_no_torque_and_no_reading(n: int) -> None:
    """Its pairs are the oracle's ``_fit`` input: NaN per joint; its zero torque is zero on
    every joint."""
    s = sk.unpack_state(sk.pack_state(SupervisorState(), n))
    assert s.tau_prev == (0.0,) * n
    for name in PER_JOINT[1:]:
        assert len(getattr(s, name)) == n and all(map(math.isnan, getattr(s, name)))
    assert (s.bridge_errors, s.overruns, s.fault, s.fault_joint, s.detected) == (
        0, 0, Fault.NONE, -1, Fault.NONE)
    assert s.disagree_count == (0,) * n


def test_a_fresh_default_state_supervises_as_in_the_oracle() -> None:
    run_both(LIM, SupervisorState(), hold(60, qdd_model=(50.0, -30.0)))
    one = SafetyLimits(rom_low=(-1.0,), rom_high=(1.0,), braking_zone=0.1, max_speed=(3.0,),
                       torque_limit=(20.0,), torque_rate=(2000.0,))
    run_both(one, SupervisorState(), [SupervisorInput(t=i * DT, dt=DT, q=(0.2,), qd=(0.0,),
                                                      q_ref=(0.2,), qd_ref=(0.5,),
                                                      tau_cmd=(30.0,), qdd_model=(9.0,))
                                      for i in range(400)])


def test_a_torque_for_other_joints_is_refused() -> None:
    with pytest.raises(ConfigError) as err:
        sk.pack_state(SupervisorState(tau_prev=(1.0, 0.0)), 3)
    assert err.value.field == "tau_prev"
    with pytest.raises(ConfigError):
        sk.pack_state(SupervisorState(), 0)


def test_counters_joints_and_fault_codes_round_trip_exactly() -> None:
    big = 2**53
    s = SupervisorState(bridge_errors=big, overruns=big - 1, fault=Fault.CONTROL_NAN,
                        fault_joint=1, detected=Fault.OTHER_LEG)
    back = sk.unpack_state(sk.pack_state(s, 2))
    assert (back.bridge_errors, back.overruns, back.fault, back.fault_joint, back.detected) == (
        big, big - 1, Fault.CONTROL_NAN, 1, Fault.OTHER_LEG)
    assert type(back.fault) is Fault and type(back.bridge_errors) is int
    arr = sk.pack_state(s, 2)
    arr[sk.S_OVERRUNS] = 1.5
    with pytest.raises(ConfigError) as err:
        sk.unpack_state(arr)
    assert err.value.field == "overruns"


def test_an_input_packs_into_its_layout_and_refuses_a_wrong_length() -> None:
    x = u(0.25, qdd_model=(3.0, 4.0), tracking=False, heartbeat_required=True)
    out = np.full(sk.input_size(2), 7.0)
    assert sk.pack_input(x, out) is out
    assert out[sk.I_T] == 0.25 and out[sk.I_DT] == DT
    assert out[sk.I_TRACKING] == 0.0 and out[sk.I_HEARTBEAT_REQUIRED] == 1.0
    assert out[sk.I_HAS_QDD_MODEL] == 1.0 and out[sk.I_HAS_QDD_BIAS] == 0.0
    assert out[sk.I_HAS_QDD_ROW] == 0.0 and out[sk.I_HAS_REST_STIFFNESS] == 0.0
    assert out[sk.I_HAS_REST_INERTIA] == 0.0
    assert np.isnan(out[sk.input_at(sk.I_REST_INERTIA, 2, 1)])
    y = sk.pack_input(u(0.0, qdd_row=(5.0, 6.0), rest_stiffness=(-1.0, 2.0),
                        rest_inertia=(0.0, 0.3)))
    assert y[sk.I_HAS_QDD_ROW] == y[sk.I_HAS_REST_STIFFNESS] == y[sk.I_HAS_REST_INERTIA] == 1.0
    assert y[sk.input_at(sk.I_QDD_ROW, 2, 1)] == 6.0
    assert y[sk.input_at(sk.I_REST_STIFFNESS, 2, 0)] == -1.0
    assert y[sk.input_at(sk.I_REST_INERTIA, 2, 1)] == 0.3
    assert out[sk.input_at(sk.I_QDD_MODEL, 2, 1)] == 4.0
    assert out[sk.input_at(sk.I_Q, 2, 0)] == -1.0 and out[sk.input_at(sk.I_TAU_CMD, 2, 1)] == 0.5
    assert np.isnan(out[sk.input_at(sk.I_QDD_BIAS, 2, 0)])
    with pytest.raises(ConfigError) as err:
        sk.pack_input(u(0.0, qd=(0.0,)))
    assert err.value.field == "qd"
    for name in ("qdd_model", "qdd_row", "rest_stiffness", "rest_inertia"):
        with pytest.raises(ConfigError) as err:
            sk.pack_input(u(0.0, **{name: (1.0,)}))
        assert err.value.field == name
    with pytest.raises(ConfigError):
        sk.pack_input(x, np.zeros(sk.input_size(3)))
    # No second reading packs as NaN on every joint (a declared sensor then disagrees).
    assert np.isnan(out[sk.input_at(sk.I_Q_REDUNDANT, 2, 0)])
    z = sk.pack_input(u(0.0, q_redundant=(-1.001, 0.5)))
    assert z[sk.input_at(sk.I_Q_REDUNDANT, 2, 0)] == -1.001
    with pytest.raises(ConfigError) as err:
        sk.pack_input(u(0.0, q_redundant=(1.0,)))
    assert err.value.field == "q_redundant"


def test_the_limits_pack_into_their_layout() -> None:
    arr = sk.pack_limits(LIM)
    assert arr.size == sk.limits_size(2) and sk.joints_of_limits(arr) == 2
    assert arr[sk.L_BRAKING_ZONE] == 0.1 and arr[sk.L_FROZEN_WINDOW] == LIM.frozen_window
    assert arr[sk.L_OVERRUN_BUDGET] == LIM.overrun_budget
    assert arr[sk.limit_at(sk.L_ROM_HIGH, 2, 1)] == 1.1
    assert arr[sk.limit_at(sk.L_TORQUE_RATE, 2, 1)] == 1000.0
    assert arr[sk.L_FROZEN_TISSUE_STIFFNESS] == LIM.frozen_tissue_stiffness
    assert np.isnan(arr[sk.limit_at(sk.L_REDUNDANCY_TOLERANCE, 2, 1)])
    red = sk.pack_limits(LIM_RED)
    assert red[sk.limit_at(sk.L_REDUNDANCY_TOLERANCE, 2, 1)] == 0.005
    assert red[sk.L_DISAGREE_PERIODS] == 3 and red[sk.L_DISAGREE_TIME] == 0.01


def test_the_slowest_pendulum_is_packed_as_the_oracle_computes_it() -> None:
    """(2π f)² by Python's ``**`` (the C library's pow), not by x·x, which differs from it in
    the last bit for some f: 3.977 Hz is one (on glibc), hence the check that x·x differs."""
    for f in (0.05, 0.5, 3.977, 20.0):
        lim = replace(LIM, frozen_rest_frequency=f)
        packed = sk.pack_limits(lim)[sk.L_FROZEN_REST_W2]
        assert same_float(packed, (2.0 * math.pi * f) ** 2)
        x = 2.0 * math.pi * f
        assert f != 3.977 or not same_float(packed, x * x)


# ------------------------------------------------------------------ boundaries
def test_the_kernel_module_reads_no_clock_environment_or_files() -> None:
    path = REPO / "exocore" / "supervisor_kernel.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    forbidden = {"time", "datetime", "os", "pathlib", "io", "socket", "subprocess", "random",
                 "threading", "logging", "sys"}
    assert not {n for n in names if n.split(".")[0] in forbidden}, names
    # Only the maths and names below the supervisor's layer, and the supervisor itself.
    assert {n for n in names if n.startswith("exocore")} == {
        "exocore.kernel_options", "exocore.lifecycle", "exocore.supervisor",
        "exocore.validation"}
    calls = {n.func.id for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not calls & {"open", "print", "input", "eval", "exec"}
