"""The supervisor at the edges of its limits: every threshold just inside and just
outside its value, both ROM ends with their braking-zone tapers, every counter and timer's
reset, a latch that outlives a second fault, the frozen-reading check, and
property tests that draw NaN, inf and subnormal values for every input."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exocore.runtime.states import Fault
from exocore.supervisor import (
    SafetyLimits,
    SupervisorInput,
    SupervisorState,
    acknowledge,
    shape_torque,
    supervise,
)
from exocore.validation import ConfigError
from tests.support.supervisor import DT, supervise_all
from tests.support.supervisor import supervisor_input as u

INF = math.inf
TINY = 5e-324  # the smallest subnormal


def above(x: float) -> float:
    return math.nextafter(x, INF)


def below(x: float) -> float:
    return math.nextafter(x, -INF)


LIM = SafetyLimits(rom_low=(-1.9, 0.0), rom_high=(0.0, 1.1), braking_zone=0.1,
                   max_speed=(3.0, 0.5), torque_limit=(20.0, 5.6), torque_rate=(2000.0, 1000.0))


def shape(q: tuple[float, float], tau: tuple[float, float], qd: tuple[float, float] = (0.0, 0.0),
          prev: tuple[float, float] | None = None, lim: SafetyLimits = LIM
          ) -> tuple[float, ...]:
    return shape_torque(lim, q, qd, tau, prev if prev is not None else tau, DT)


def fault_of(*inputs: SupervisorInput, lim: SafetyLimits = LIM,
             state: SupervisorState | None = None) -> SupervisorState:
    return supervise_all(lim, inputs, state)


# ------------------------------------------------------------------ torque shaping
@pytest.mark.parametrize("j", [0, 1])
def test_the_high_end_tapers_torque_toward_it_and_stops_it_at_the_end(j: int) -> None:
    hi, w = LIM.rom_high[j], LIM.braking_zone
    q = [-1.0, 0.5]

    def at(x: float, tau: float) -> float:
        q[j] = x
        cmd = [0.0, 0.0]
        cmd[j] = tau
        return shape((q[0], q[1]), (cmd[0], cmd[1]))[j]

    assert at(hi - w, 1.0) == 1.0  # the zone's edge: untouched
    assert at(hi - w / 4, 1.0) == pytest.approx(0.25, rel=1e-12)  # d/w
    assert at(hi - 3 * w / 4, 1.0) == pytest.approx(0.75, rel=1e-12)
    assert at(hi, 1.0) == 0.0 and at(hi + 0.01, 1.0) == 0.0  # at and past the end
    assert 0.0 < at(below(hi), 1.0) < 1e-12
    assert at(hi, -1.0) == -1.0 and at(hi + 0.01, -1.0) == -1.0  # inward: untouched


@pytest.mark.parametrize("j", [0, 1])
def test_the_low_end_tapers_torque_toward_it_and_stops_it_at_the_end(j: int) -> None:
    lo, w = LIM.rom_low[j], LIM.braking_zone
    q = [-1.0, 0.5]

    def at(x: float, tau: float) -> float:
        q[j] = x
        cmd = [0.0, 0.0]
        cmd[j] = tau
        return shape((q[0], q[1]), (cmd[0], cmd[1]))[j]

    assert at(lo + w, -1.0) == -1.0
    assert at(lo + w / 4, -1.0) == pytest.approx(-0.25, rel=1e-12)
    assert at(lo + 3 * w / 4, -1.0) == pytest.approx(-0.75, rel=1e-12)
    assert at(lo, -1.0) == 0.0 and at(lo - 0.01, -1.0) == 0.0
    assert -1e-12 < at(above(lo), -1.0) < 0.0
    assert at(lo, 1.0) == 1.0 and at(lo - 0.01, 1.0) == 1.0


def test_a_zero_braking_zone_cuts_only_at_the_end() -> None:
    lim = replace(LIM, braking_zone=0.0)
    assert shape((below(0.0), 0.5), (1.0, 0.0), lim=lim)[0] == 1.0
    assert shape((0.0, 0.5), (1.0, 0.0), lim=lim)[0] == 0.0


def test_magnitude_and_rate_limits_at_their_edges() -> None:
    # Magnitude: exactly the limit passes, above is clipped to it (both signs).
    assert shape((-1.0, 0.5), (20.0, -5.6)) == (20.0, -5.6)
    assert shape((-1.0, 0.5), (above(20.0), below(-5.6))) == (20.0, -5.6)
    # Rate: from 0, 2000 N·m/s × 1 ms = 2 N·m on the knee, 1 N·m on the ankle.
    out = shape((-1.0, 0.5), (5.0, -5.0), prev=(0.0, 0.0))
    assert out == (pytest.approx(2.0), pytest.approx(-1.0))
    out = shape((-1.0, 0.5), (-5.0, 5.0), prev=(1.0, -0.5))
    assert out == (pytest.approx(-1.0), pytest.approx(0.5))
    # Within the step: untouched.
    assert shape((-1.0, 0.5), (1.9, -0.9), prev=(0.0, 0.0)) == (1.9, -0.9)
    # A limit may cut at once: the taper at the end is not rate limited.
    assert shape((0.0, 0.5), (15.0, 0.0), prev=(15.0, 0.0))[0] == 0.0


def test_the_speed_limit_at_its_edge_and_in_both_directions() -> None:
    q = (-1.0, 0.5)
    assert shape(q, (1.0, 0.5), qd=(3.0, 0.5)) == (1.0, 0.5)  # at the limit: allowed
    assert shape(q, (1.0, 0.5), qd=(above(3.0), above(0.5))) == (0.0, 0.0)
    assert shape(q, (-1.0, -0.5), qd=(below(-3.0), below(-0.5))) == (0.0, 0.0)
    # Braking a too-fast joint is allowed.
    assert shape(q, (-1.0, 0.5), qd=(4.0, -1.0)) == (-1.0, 0.5)


def test_a_subnormal_torque_toward_an_over_speed_joint_is_cut() -> None:
    """Issue 9, hole 5: t·q̇ underflows to 0 for a subnormal t; signs are compared."""
    q = (-1.0, 0.5)
    lim = replace(LIM, max_speed=(0.3, 0.3))
    assert TINY * 0.4 == 0.0  # the product the old rule tested
    assert shape(q, (TINY, TINY), qd=(0.4, 0.4), lim=lim) == (0.0, 0.0)
    assert shape(q, (-TINY, -TINY), qd=(-0.4, -0.4), lim=lim) == (0.0, 0.0)
    assert shape(q, (-TINY, TINY), qd=(0.4, -0.4), lim=lim) == (-TINY, TINY)


@pytest.mark.parametrize("bad", [math.nan, INF, -INF])
def test_a_non_finite_input_gives_zero_torque_on_its_joint(bad: float) -> None:
    assert shape((bad, 0.5), (1.0, 0.5)) == (0.0, 0.5)
    assert shape((-1.0, 0.5), (1.0, 0.5), qd=(0.0, bad)) == (1.0, 0.0)
    assert shape((-1.0, 0.5), (bad, 0.5)) == (0.0, 0.5)
    # No known period, no rate limit: nothing on any joint.
    assert shape_torque(LIM, (-1.0, 0.5), (0.0, 0.0), (1.0, 0.5), (1.0, 0.5), bad) == (0.0, 0.0)


@pytest.mark.parametrize("dt", [0.0, -1e-3])
def test_a_period_that_is_not_positive_gives_zero_torque(dt: float) -> None:
    assert shape_torque(LIM, (-1.0, 0.5), (0.0, 0.0), (1.0, 0.5), (1.0, 0.5), dt) == (0.0, 0.0)


# ------------------------------------------------------------------ thresholds
def test_tracking_error_threshold_and_time_at_their_edges() -> None:
    lim = replace(LIM, tracking_error=0.125, tracking_time=0.5)
    at_limit = dict(q_ref=(-1.0 + 0.125, 0.5))
    past = dict(q_ref=(above(-1.0 + 0.125), 0.5))
    # Exactly at the error limit: never a fault, however long.
    assert fault_of(u(0.0, **at_limit), u(0.75, **at_limit), lim=lim).fault is Fault.NONE
    # Just past it: a fault once sustained for tracking_time (not one period before).
    s = fault_of(u(0.0, **past), u(below(0.5), **past), lim=lim)
    assert s.fault is Fault.NONE and s.tracking_since == 0.0
    s = fault_of(u(0.0, **past), u(0.5, **past), lim=lim)
    assert s.fault is Fault.TRACKING and s.fault_joint == 0
    # The worse joint is named.
    both = dict(q_ref=(-1.0 + 0.2, 0.5 + 0.3))
    assert fault_of(u(0.0, **both), u(0.5, **both), lim=lim).fault_joint == 1


def test_an_excursion_recovery_excursion_restarts_the_tracking_timer() -> None:
    lim = replace(LIM, tracking_error=0.1, tracking_time=0.5)
    far = dict(q_ref=(-0.8, 0.5))
    s = fault_of(u(0.0, **far), u(0.25, **far), u(0.375, **far), u(0.4375), lim=lim)
    assert s.fault is Fault.NONE and math.isnan(s.tracking_since)
    # The second excursion starts its own clock: 0.5 s after the *second* onset, not the first.
    s = fault_of(u(0.5, **far), u(0.875, **far), lim=lim, state=s)
    assert s.fault is Fault.NONE and s.tracking_since == 0.5
    s = fault_of(u(1.0, **far), lim=lim, state=s)
    assert s.fault is Fault.TRACKING
    # Not while the stop's hold law drives (tracking=False): the timer is reset.
    s = fault_of(u(0.0, **far), u(0.25, tracking=False, **far), u(0.5, **far), lim=lim)
    assert s.fault is Fault.NONE and s.tracking_since == 0.5


def test_plausible_range_at_both_ends() -> None:
    m = LIM.plausible_margin
    for j in range(2):
        for end, step in ((LIM.rom_high[j] + m, above), (LIM.rom_low[j] - m, below)):
            q = [-1.0, 0.5]
            q[j] = end
            assert fault_of(u(q=(q[0], q[1]))).fault is Fault.NONE
            q[j] = step(end)
            s = fault_of(u(q=(q[0], q[1])))
            assert s.fault is Fault.SENSOR_RANGE and s.fault_joint == j


def test_overspeed_at_its_edge_only_while_tracking() -> None:
    edge = LIM.speed_fault_factor * LIM.max_speed[1]
    assert fault_of(u(qd=(0.0, edge))).fault is Fault.NONE
    s = fault_of(u(qd=(0.0, -above(edge))))
    assert s.fault is Fault.OVERSPEED and s.fault_joint == 1
    assert fault_of(u(qd=(0.0, above(edge)), tracking=False)).fault is Fault.NONE


def test_bridge_error_and_overrun_budgets_at_their_edges_and_their_resets() -> None:
    lim = replace(LIM, bridge_error_budget=2, overrun_budget=3)
    bad = [u(k * DT, bridge_ok=False) for k in range(2)]
    s = fault_of(*bad, lim=lim)
    assert s.fault is Fault.NONE and s.bridge_errors == 2
    assert fault_of(*bad, u(0.002, bridge_ok=False), lim=lim).fault is Fault.BRIDGE
    # One good transaction resets the count.
    s = fault_of(*bad, u(0.002), *bad, lim=lim)
    assert s.fault is Fault.NONE and s.bridge_errors == 2
    late = [u(k * DT, missed_deadline=True) for k in range(3)]
    s = fault_of(*late, lim=lim)
    assert s.fault is Fault.NONE and s.overruns == 3
    assert fault_of(*late, u(0.003, missed_deadline=True), lim=lim).fault is Fault.OVERRUN
    s = fault_of(*late, u(0.003), *late, lim=lim)
    assert s.fault is Fault.NONE and s.overruns == 3


def test_stall_and_heartbeat_at_their_edges() -> None:
    assert fault_of(u(lateness=LIM.stall_time)).fault is Fault.NONE
    assert fault_of(u(lateness=above(LIM.stall_time))).fault is Fault.STALL
    hb = LIM.heartbeat_timeout
    assert fault_of(u(heartbeat_required=True, heartbeat_age=hb)).fault is Fault.NONE
    assert fault_of(u(heartbeat_required=True, heartbeat_age=above(hb))).fault is Fault.HEARTBEAT
    assert fault_of(u(heartbeat_required=False, heartbeat_age=INF)).fault is Fault.NONE


@pytest.mark.parametrize(("kw", "fault"), [
    ({"lateness": math.nan}, Fault.STALL),
    ({"t": math.nan}, Fault.STALL),
    ({"dt": math.nan}, Fault.STALL),
    ({"dt": 0.0}, Fault.STALL),
    ({"heartbeat_required": True, "heartbeat_age": math.nan}, Fault.HEARTBEAT),
    ({"qd": (0.0, math.nan)}, Fault.SENSOR_NAN),
    ({"qd": (-INF, 0.0)}, Fault.SENSOR_NAN),
    ({"q": (-1.0, INF)}, Fault.SENSOR_NAN),
    ({"q_ref": (math.nan, 0.5)}, Fault.CONTROL_NAN),
    ({"qd_ref": (0.0, INF)}, Fault.CONTROL_NAN),
    ({"tau_cmd": (math.nan, 0.0)}, Fault.CONTROL_NAN),
    ({"qdd_model": (math.nan, 0.0)}, Fault.SENSOR_NAN),
    ({"qdd_model": (0.0, 0.0), "qdd_bias": (0.0, INF)}, Fault.SENSOR_NAN),
])
def test_a_non_finite_input_latches(kw: dict[str, object], fault: Fault) -> None:
    """Issue 9, hole 4: a NaN speed estimate latches like a NaN reading, and so does every
    other non-finite input."""
    s = fault_of(u(**kw))
    assert s.fault is fault
    assert fault_of(u(DT), state=s).fault is fault  # latched


def test_the_reference_stuck_rule_at_its_edges() -> None:
    lim = replace(LIM, stuck_time=0.25, stuck_speed=0.125)
    slow = dict(qd_ref=(below(0.125), 0.0))
    assert fault_of(u(0.0, **slow), u(1.0, **slow), lim=lim).fault is Fault.NONE
    moving = dict(qd_ref=(0.0, -0.125))
    s = fault_of(u(0.0, **moving), u(0.125, **moving), u(below(0.375), **moving), lim=lim)
    assert s.fault is Fault.NONE and s.stuck_since == 0.125  # the first frozen period
    s = fault_of(u(0.375, **moving), lim=lim, state=s)
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 1
    # A changed reading resets the timer.
    s = fault_of(u(0.0, **moving), u(0.125, **moving), u(0.25, q=(-1.0, 0.51), **moving),
                 u(0.375, q=(-1.0, 0.51), **moving), lim=lim)
    assert s.fault is Fault.NONE and s.stuck_since == 0.375
    # Only while the controller drives.
    s = fault_of(*[u(k * 0.125, tracking=False, **moving) for k in range(8)], lim=lim)
    assert s.fault is Fault.NONE and math.isnan(s.stuck_since)


# ------------------------------------------------------------------ frozen reading
def _frozen(n: int, v0: float, a: float = 0.0, bias: float = 0.0, q0: float = -1.0,
            lim: SafetyLimits = LIM, model: bool = True, tracking: bool = True
            ) -> tuple[SupervisorState, int]:
    """The reading changes once (at speed v0), then stays; (state, period of the fault)."""
    s = fault_of(u(0.0, q=(q0 - 0.01, 0.5)), lim=lim)
    for k in range(1, n + 1):
        x = u(k * DT, q=(q0, 0.5), qd=(v0 if k == 1 else 0.0, 0.0), tracking=tracking,
              qdd_model=(a, 0.0) if model else None, qdd_bias=(bias, 0.0))
        _, s = supervise(lim, s, x)
        if s.fault is not Fault.NONE:
            return s, k
    return s, -1


def test_a_reading_frozen_while_the_joint_must_move_is_cut_within_50_ms() -> None:
    s, k = _frozen(100, v0=0.5)
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0
    # 10 mrad at 0.5 rad/s: 20 periods after the last change (the change is period 1;
    # 20 × 0.5 mrad rounds just above 10 mrad).
    assert k == 21 and k * DT <= 0.05
    # The torque sent and the model can say so from rest: a = 20 rad/s² gives 10 mrad in
    # 32 ms (½ a t²).
    s, k = _frozen(100, v0=0.0, a=20.0)
    assert s.fault is Fault.SENSOR_STUCK and 30 <= k <= 34
    # The observer's model-error estimate, held from the change, corrects the model.
    s, k = _frozen(100, v0=0.0, a=20.0, bias=-20.0)
    assert s.fault is Fault.NONE


def test_a_resting_leg_with_unchanging_counts_is_not_a_fault() -> None:
    s, _ = _frozen(2000, v0=0.0, a=0.0)
    assert s.fault is Fault.NONE
    # Slower than a count per window: judged at rest from then on, under the torque that
    # held it over the window; an unchanged torque predicts no travel.
    s, _ = _frozen(2000, v0=0.025, a=0.0)
    assert s.fault is Fault.NONE and s.predicted_travel[0] == 0.0 and s.rest_accel[0] == 0.0
    # Faster, but under the 5 mrad a window must predict to stay in the moving stage: at rest.
    s, _ = _frozen(2000, v0=0.09, a=0.0)
    assert s.fault is Fault.NONE and s.predicted_travel[0] == 0.0


def test_a_reading_frozen_while_the_joint_moves_slowly_is_caught_past_the_window() -> None:
    # 0.15 rad/s makes 7.5 mrad in the window, not 10: the moving stage goes on (five counts
    # the reading should have shown) and trips at 10 mrad, 67 periods after the change.
    s, k = _frozen(2000, v0=0.15, a=0.0)
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0 and 66 <= k <= 69
    # The moving stage ends after two windows whatever it predicts: 0.06 rad/s makes 6 mrad
    # by 0.1 s, then the joint is judged at rest.
    s, _ = _frozen(2000, v0=0.06, a=0.0)
    assert s.fault is Fault.NONE and not math.isnan(s.rest_accel[0])
    # Torque off (no model acceleration) or a stop's hold law driving: not judged.
    assert _frozen(200, v0=2.0, model=False)[0].fault is Fault.NONE
    assert _frozen(200, v0=2.0, tracking=False)[0].fault is Fault.NONE


def _rest(n: int, accel: Callable[[int], float], lim: SafetyLimits = LIM,
          stiffness: tuple[float, float] | None = None,
          inertia: tuple[float, float] | None = None) -> tuple[SupervisorState, int]:
    """The reading changes once, then stays while the model's acceleration of joint 0 (its
    own row, and the full solution alike) is ``accel(k)`` in period k; (state, fault period)."""
    s = fault_of(u(0.0, q=(-1.0 - 0.01, 0.5)), lim=lim)
    for k in range(1, n + 1):
        a = accel(k)
        x = u(k * DT, q=(-1.0, 0.5), qd=(0.0, 0.0), qdd_model=(a, 0.0), qdd_bias=(0.0, 0.0),
              qdd_row=(a, 0.0), rest_stiffness=stiffness, rest_inertia=inertia)
        _, s = supervise(lim, s, x)
        if s.fault is not Fault.NONE:
            return s, k
    return s, -1


def _critically_damped_crossing(step: float, w2: float, travel: float) -> float:
    """[s] when x(t) = step/ω² · (1 − (1 + ωt) e^(−ωt)) first exceeds ``travel``."""
    w, t = math.sqrt(w2), 0.0
    while step / w2 * (1.0 - (1.0 + w * t) * math.exp(-w * t)) <= travel:
        t += 1e-4
    return t


def test_a_torque_departing_from_what_held_a_resting_joint_is_a_frozen_reading() -> None:
    """Past the window the joint is at rest under the window's mean torque; a departure
    from it moves the joint as a critically damped pendulum (here the slowest one,
    ``frozen_rest_frequency``, since no stiffness is given), and the reading that does not
    follow is frozen when the travel passes ``frozen_travel``."""
    window = round(LIM.frozen_window / DT)
    w2 = (2.0 * math.pi * LIM.frozen_rest_frequency) ** 2
    onset = window + 300  # 0.3 s into the rest
    for step in (1.0, 5.0):
        s, k = _rest(3000, lambda k, step=step: 0.3 + (step if k > onset else 0.0))
        assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0
        expected = _critically_damped_crossing(step, w2, LIM.frozen_travel)
        assert abs((k - onset) * DT - expected) <= 3 * DT, (step, k - onset, expected)
    # A departure whose pendulum settles short of frozen_travel is not motion, however long.
    small = 0.9 * LIM.frozen_travel * w2
    assert _rest(5000, lambda k: 0.3 + (small if k > window + 10 else 0.0))[0].fault \
        is Fault.NONE


def test_the_rest_pendulum_is_the_joints_gravity_stiffness_and_the_tissues() -> None:
    """ω² = (max(K_g, 0) + K_t) / M_jj: a stiffer pendulum absorbs the same departure."""
    window = round(LIM.frozen_window / DT)
    k_t = LIM.frozen_tissue_stiffness
    w2 = (10.0 + k_t) / 0.5
    depart = 0.8 * LIM.frozen_travel * w2  # settles at 80 % of frozen_travel
    accel = lambda k: depart if k > window + 10 else 0.0  # noqa: E731
    assert _rest(4000, accel, stiffness=(10.0, 0.0), inertia=(0.5, 0.1))[0].fault is Fault.NONE
    # The same departure on a horizontal limb (no gravity stiffness), or with none given,
    # makes the travel.
    for stiffness in ((0.0, 0.0), (-3.0, 0.0)):
        assert _rest(4000, accel, stiffness=stiffness, inertia=(0.5, 0.1))[0].fault \
            is Fault.SENSOR_STUCK
    assert _rest(4000, accel)[0].fault is Fault.SENSOR_STUCK


def test_a_joint_gravity_pushes_off_its_rest_is_a_stable_pendulum_over_a_long_hold() -> None:
    """K_g < 0 (a foot above its ankle): ω² = max((K_g + K_t)/M, ω_min²), never a pendulum
    falling away. A falling one (ẍ = Δa + |K_g|/M x) grows any error of the holding estimate
    as e^{ωt}: a departure that settles at 90 % of frozen_travel on the slowest stable
    pendulum ran past it within a second, as a resting foot held by its controller did on
    an ACL hold (a false sensor_stuck)."""
    window = round(LIM.frozen_window / DT)
    slowest = (2.0 * math.pi * LIM.frozen_rest_frequency) ** 2
    small = 0.9 * LIM.frozen_travel * slowest
    s, k = _rest(8000, lambda k: small if k > window + 10 else 0.0, stiffness=(-3.0, 0.0),
                 inertia=(0.5, 0.1))
    assert s.fault is Fault.NONE, k
    assert abs(s.predicted_travel[0]) <= LIM.frozen_travel
    # A departure the stable pendulum cannot absorb is still motion.
    assert _rest(8000, lambda k: 2.0 * small if k > window + 10 else 0.0,
                 stiffness=(-3.0, 0.0), inertia=(0.5, 0.1))[0].fault is Fault.SENSOR_STUCK


def test_a_pendulum_too_stiff_to_step_is_taken_at_the_stiffest_that_steps() -> None:
    """ω² = 98/1e-4 = 1e6 at 1 ms is ω·dt = 1, past what a step per period keeps stable:
    uncapped, a 0.1 rad/s² departure (1e-7 rad of true travel) ran away to −5e21 rad and
    read as frozen; capped at ω·dt = 0.8 it settles at departure/ω², as it should."""
    window = round(LIM.frozen_window / DT)
    s, k = _rest(400, lambda k: 0.1 if k > window + 10 else 0.0, stiffness=(98.0, 0.0),
                 inertia=(1e-4, 0.05))
    assert s.fault is Fault.NONE, k
    assert abs(s.predicted_travel[0]) <= 0.1 / (0.8 / DT) ** 2 * 1.01
    # An inertia so small its ω² is infinite is capped the same way (not NaN: judged).
    s, _ = _rest(400, lambda k: 50.0 if k > window + 10 else 0.0, stiffness=(98.0, 0.0),
                 inertia=(5e-324, 0.05))
    assert math.isfinite(s.predicted_travel[0])


def test_a_chattering_torque_that_holds_a_joint_is_not_motion() -> None:
    """A sliding mode's torque alternating ±100 rad/s² period by period around what holds
    the joint (the ankle under smc: a foot of 1.2 N·m/rad gravity stiffness and 0.03 kg·m²),
    with seeded jitter of ±2 % in its amplitude, averages out of the window's mean and of
    the pendulum. (A jitter much larger than that is a torque noise that would move the
    real foot by counts — ±10 % is ±5 mrad on this pendulum — so its reading would change;
    a reading that stays put under it is rightly suspect.)"""
    rng = np.random.default_rng(7)
    signs = (-1.0) ** np.arange(6001) * rng.uniform(0.98, 1.02, size=6001)
    foot = dict(stiffness=(1.2, 0.0), inertia=(0.03, 0.1))
    s, k = _rest(6000, lambda k: 0.5 + 100.0 * signs[k], **foot)
    assert s.fault is Fault.NONE, k
    # Pinned to one side (a reading frozen: the sliding variable stops changing sign), it is.
    window = round(LIM.frozen_window / DT)
    s, k = _rest(6000, lambda k: 0.5 + 100.0 * (signs[k] if k < window + 500 else 1.0),
                 **foot)
    assert s.fault is Fault.SENSOR_STUCK and (k - window - 500) * DT <= 0.02


def test_frozen_travel_and_window_at_their_edges() -> None:
    lim = replace(LIM, frozen_travel=0.01, frozen_window=0.05)
    # 0.25 rad/s: 0.25 mrad per period, 10 mrad after 40 periods (inside the window);
    # 0.19 rad/s makes 9.5 mrad by the end of the window, more than half the travel while
    # still faster than a count per window: it stays in the moving stage and trips 3
    # periods later. 0.02 rad/s, a count in 77 ms, is at rest after the window.
    assert _frozen(200, v0=0.25, lim=lim)[0].fault is Fault.SENSOR_STUCK
    s, k = _frozen(200, v0=0.19, lim=lim)
    assert s.fault is Fault.SENSOR_STUCK and 52 <= k <= 55
    s, _ = _frozen(200, v0=0.02, lim=lim)
    assert s.fault is Fault.NONE and not math.isnan(s.rest_accel[0])
    assert _frozen(200, v0=0.19, lim=replace(lim, frozen_window=0.06))[0].fault \
        is Fault.SENSOR_STUCK
    assert _frozen(200, v0=0.19, lim=replace(lim, frozen_travel=0.009))[0].fault \
        is Fault.SENSOR_STUCK


def test_at_or_past_a_rom_end_the_hard_stop_may_hold_the_joint() -> None:
    """A leg resting on its hard stop: the stop's reaction balances whatever torque adds."""
    for q0 in (0.0, 0.01, -1.9, -1.91):
        for v0 in (1.0, -1.0):
            assert _frozen(100, v0=v0, q0=q0)[0].fault is Fault.NONE, (q0, v0)
    # Just inside either end it is judged.
    assert _frozen(100, v0=1.0, q0=below(0.0))[0].fault is Fault.SENSOR_STUCK
    assert _frozen(100, v0=-1.0, q0=above(-1.9))[0].fault is Fault.SENSOR_STUCK


# ------------------------------------------------------------------ latch, acknowledge
def test_a_latched_fault_outlives_a_second_fault_and_reports_it() -> None:
    s = fault_of(u(q=(-1.0, 2.0)))
    assert s.fault is Fault.SENSOR_RANGE and s.fault_joint == 1
    s = fault_of(u(DT, q=(math.nan, 0.5)), state=s)
    assert s.fault is Fault.SENSOR_RANGE and s.fault_joint == 1  # the first stays latched
    assert s.detected is Fault.SENSOR_NAN  # …and the loop is told of the second
    s = fault_of(u(2 * DT), state=s)
    assert s.fault is Fault.SENSOR_RANGE and s.detected is Fault.NONE


def test_acknowledge_resets_every_counter_and_timer_and_keeps_the_last_torque() -> None:
    s = SupervisorState(tau_prev=(3.0, -1.0), tracking_since=0.1, stuck_since=0.2,
                        q_prev=(-1.0, 0.5), bridge_errors=2, overruns=4,
                        fault=Fault.TRACKING, fault_joint=1, changed_at=(0.3, 0.3),
                        predicted_speed=(1.0, 1.0), predicted_travel=(0.001, 0.0),
                        model_bias=(2.0, 2.0), detected=Fault.TRACKING)
    a = acknowledge(s)
    assert a.fault is Fault.NONE and a.fault_joint == -1 and a.detected is Fault.NONE
    assert a.bridge_errors == 0 and a.overruns == 0
    assert math.isnan(a.tracking_since) and math.isnan(a.stuck_since)
    for name in ("changed_at", "predicted_speed", "predicted_travel", "model_bias"):
        assert len(getattr(a, name)) == 2 and all(math.isnan(x) for x in getattr(a, name))
    assert a.tau_prev == (3.0, -1.0) and a.q_prev == (-1.0, 0.5)
    # After it, the counters start from zero: the budget is a whole budget again.
    lim = replace(LIM, bridge_error_budget=2)
    b = fault_of(u(0.0, bridge_ok=False), u(DT, bridge_ok=False), lim=lim, state=a)
    assert b.fault is Fault.NONE and b.bridge_errors == 2


def test_no_reading_keeps_the_last_torque_and_the_last_reading() -> None:
    tau, s = supervise(LIM, SupervisorState(), u(0.0, tau_cmd=(1.0, 0.5)))
    tau2, s2 = supervise(LIM, s, u(DT, q=(-0.5, 0.2), tau_cmd=(2.0, 1.0), bridge_ok=False))
    assert tau2 == tau == s2.tau_prev and s2.q_prev == (-1.0, 0.5)


def test_limits_with_a_mismatched_joint_count_are_refused() -> None:
    with pytest.raises(ConfigError) as err:
        SafetyLimits(rom_low=(-1.0, 0.0), rom_high=(0.0, 1.0, 2.0), braking_zone=0.1,
                     max_speed=(1.0, 1.0), torque_limit=(1.0, 1.0))
    assert err.value.field == "rom_high"
    with pytest.raises(ConfigError) as err:
        LIM.within_actuators((1.0,))
    assert err.value.field == "torque_limits"


def test_within_actuators_takes_the_lower_torque_per_joint() -> None:
    assert LIM.within_actuators((25.0, 4.0)).torque_limit == (20.0, 4.0)
    assert LIM.within_actuators((25.0, 4.0)).rom_low == LIM.rom_low


def test_more_than_two_joints_are_supervised_alike() -> None:
    lim = SafetyLimits(rom_low=(-1.0,) * 4, rom_high=(1.0,) * 4, braking_zone=0.1,
                       max_speed=(2.0,) * 4, torque_limit=(10.0,) * 4, torque_rate=(1e4,) * 4)
    x = SupervisorInput(t=0.0, dt=DT, q=(0.0, 0.0, 0.0, 0.95), qd=(0.0,) * 4,
                        q_ref=(0.0,) * 4, qd_ref=(0.0,) * 4, tau_cmd=(1.0, 1.0, 1.0, 1.0))
    tau, s = supervise(lim, SupervisorState(tau_prev=(1.0,) * 4), x)
    assert tau[:3] == (1.0, 1.0, 1.0) and tau[3] == pytest.approx(0.5)
    _, s = supervise(lim, s, replace(x, q=(0.0, 0.0, 0.0, 1.5)))
    assert s.fault is Fault.SENSOR_RANGE and s.fault_joint == 3


# ------------------------------------------------------------------ property tests
CASES = settings(max_examples=1000, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow])

# NaN, ±inf, ±subnormal, ±0 and ordinary values, for every input.
special = st.sampled_from([math.nan, INF, -INF, TINY, -TINY, 1e-310, -1e-310, 0.0, -0.0])


def value(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.one_of(special, st.floats(lo, hi, allow_nan=False, allow_infinity=False))


@st.composite
def inputs(draw: st.DrawFn) -> SupervisorInput:
    def pair(lo: float, hi: float) -> tuple[float, float]:
        return draw(value(lo, hi)), draw(value(lo, hi))

    return SupervisorInput(
        t=draw(value(0.0, 100.0)), dt=draw(st.one_of(special, st.just(DT))),
        q=pair(-2.5, 1.8), qd=pair(-10.0, 10.0), q_ref=pair(-2.5, 1.8), qd_ref=pair(-5.0, 5.0),
        tau_cmd=pair(-50.0, 50.0), tracking=draw(st.booleans()),
        bridge_ok=draw(st.booleans()), missed_deadline=draw(st.booleans()),
        lateness=draw(value(0.0, 0.1)), heartbeat_age=draw(value(0.0, 2.0)),
        heartbeat_required=draw(st.booleans()), recorder_overflow=draw(st.booleans()),
        qdd_model=draw(st.one_of(st.none(), st.tuples(value(-50, 50), value(-50, 50)))),
        qdd_bias=draw(st.one_of(st.none(), st.tuples(value(-50, 50), value(-50, 50)))))


@st.composite
def states(draw: st.DrawFn) -> SupervisorState:
    prev = (draw(st.floats(-20.0, 20.0)), draw(st.floats(-5.6, 5.6)))
    q_prev = (draw(value(-2.0, 1.2)), draw(value(-0.5, 1.5)))
    return SupervisorState(tau_prev=prev, q_prev=q_prev,
                           bridge_errors=draw(st.integers(0, 3)),
                           overruns=draw(st.integers(0, 5)))


@CASES
@given(states(), inputs())
def test_any_input_gives_a_torque_within_every_limit(s: SupervisorState, x: SupervisorInput
                                                     ) -> None:
    tau, _ = supervise(LIM, s, x)
    for j in range(2):
        t = tau[j]
        assert math.isfinite(t)
        assert abs(t) <= LIM.torque_limit[j]
        if not x.bridge_ok:
            assert t == s.tau_prev[j]  # nothing measured: the device keeps what it has
            continue
        if math.isfinite(x.dt) and x.dt > 0:
            step = LIM.torque_rate[j] * x.dt
            lo, hi = s.tau_prev[j] - step, s.tau_prev[j] + step
            assert min(0.0, lo) - 1e-9 <= t <= max(0.0, hi) + 1e-9
        else:
            assert t == 0.0
        v = x.qd[j]
        # No torque toward an over-speed joint: signs, whatever the magnitudes.
        if abs(v) > LIM.max_speed[j]:
            assert not (t > 0.0 and v > 0.0) and not (t < 0.0 and v < 0.0)
        q = x.q[j]
        if q >= LIM.rom_high[j]:
            assert t <= 0.0
        if q <= LIM.rom_low[j]:
            assert t >= 0.0
        if not (math.isfinite(q) and math.isfinite(v) and math.isfinite(x.tau_cmd[j])):
            assert t == 0.0


@CASES
@given(states(), inputs())
def test_a_non_finite_value_anywhere_latches(s: SupervisorState, x: SupervisorInput) -> None:
    per_joint = (*x.q, *x.qd, *x.q_ref, *x.qd_ref, *x.tau_cmd, *(x.qdd_model or ()),
                 *(x.qdd_bias or ()))
    timing = (x.t, x.dt, x.lateness)
    _, new = supervise(LIM, s, x)
    readable = x.bridge_ok and x.calibrated
    if not all(math.isfinite(v) for v in timing) or not x.dt > 0.0:
        assert new.fault is not Fault.NONE
    if readable and not all(math.isfinite(v) for v in per_joint):
        assert new.fault is not Fault.NONE
    if x.heartbeat_required and not math.isfinite(x.heartbeat_age):
        assert new.fault is not Fault.NONE
    # Latched means latched: the next, ordinary period keeps it.
    if new.fault is not Fault.NONE:
        _, again = supervise(LIM, new, u(1.0))
        assert again.fault is new.fault and again.fault_joint == new.fault_joint


# ------------------------------------------------------------------ limits' own validation
TAU = 2 * math.pi
SCALARS = [  # (field, lowest allowed, highest allowed, unit in the message)
    ("tracking_error", 1e-3, math.pi, "rad"), ("tracking_time", 0.0, 10.0, "s"),
    ("speed_fault_factor", 1.0, 10.0, ""), ("plausible_margin", 0.0, math.pi, "rad"),
    ("stuck_time", 0.01, 10.0, "s"), ("stuck_speed", 0.0, 10.0, "rad/s"),
    ("bridge_error_budget", 0, 1000, ""), ("overrun_budget", 0, 100000, ""),
    ("stall_time", 1e-4, 10.0, "s"), ("heartbeat_timeout", 0.05, 600.0, "s"),
    ("frozen_travel", 1e-4, 1.0, "rad"), ("frozen_window", 1e-3, 1.0, "s"),
    ("braking_zone", 0.0, 0.55, "rad"),  # half the narrowest span (1.1 rad)
]


def _step_out(x: float, direction: float) -> float:
    return x + direction if isinstance(x, int) else math.nextafter(x, direction * INF)


@pytest.mark.parametrize(("name", "lo", "hi", "unit"), SCALARS, ids=[s[0] for s in SCALARS])
def test_each_scalar_limit_is_accepted_at_its_bounds_and_refused_past_them(
        name: str, lo: float, hi: float, unit: str) -> None:
    for ok in (lo, hi):
        assert getattr(replace(LIM, **{name: ok}), name) == ok
    for bad in (_step_out(lo, -1.0), _step_out(hi, 1.0)):
        with pytest.raises(ConfigError) as err:
            replace(LIM, **{name: bad})
        assert err.value.field == name
        assert name in str(err.value) and "outside the allowed range" in str(err.value)
        if unit:
            assert str(err.value).endswith(f" {unit}")


PER_JOINT = [  # (field, lowest, highest, unit); joint 1 of LIM moved, joint 0 kept
    ("max_speed", 0.01, 20.0, "rad/s"), ("torque_limit", 0.0, 200.0, "N·m"),
    ("torque_rate", 1.0, 1e5, "N·m/s"),
]


@pytest.mark.parametrize(("name", "lo", "hi", "unit"), PER_JOINT, ids=[s[0] for s in PER_JOINT])
@pytest.mark.parametrize("j", [0, 1])
def test_each_per_joint_limit_is_accepted_at_its_bounds_and_refused_past_them(
        name: str, lo: float, hi: float, unit: str, j: int) -> None:
    def with_(v: float) -> SafetyLimits:
        values = list(getattr(LIM, name))
        values[j] = v
        return replace(LIM, **{name: tuple(values)})

    assert with_(lo) and with_(hi)
    for bad in (below(lo), above(hi)):
        with pytest.raises(ConfigError) as err:
            with_(bad)
        assert err.value.field == f"{name}[{j}]" and str(err.value).endswith(f" {unit}")


@pytest.mark.parametrize("j", [0, 1])
def test_the_rom_ends_are_checked_per_joint(j: int) -> None:
    def with_(lo: float, hi: float) -> SafetyLimits:
        lows, highs = list(LIM.rom_low), list(LIM.rom_high)
        lows[j], highs[j] = lo, hi
        return replace(LIM, rom_low=tuple(lows), rom_high=tuple(highs), braking_zone=0.0)

    assert with_(-TAU, 0.0).rom_low[j] == -TAU
    assert with_(1.0, TAU).rom_high[j] == TAU
    assert with_(1.0, 1.0 + 1e-3).rom_high[j] == 1.001  # the narrowest span allowed
    for lo, hi, field in ((below(-TAU), 0.0, "rom_low"), (above(TAU), 7.0, "rom_low"),
                          (1.0, below(1.0 + 1e-3), "rom_high"), (1.0, above(TAU), "rom_high")):
        with pytest.raises(ConfigError) as err:
            with_(lo, hi)
        assert err.value.field == f"{field}[{j}]" and str(err.value).endswith(" rad")
    # The braking zone may be at most half of each joint's span.
    lows, highs = list(LIM.rom_low), list(LIM.rom_high)
    lows[j], highs[j] = 0.0, 0.2
    narrow = dict(rom_low=tuple(lows), rom_high=tuple(highs))
    assert replace(LIM, braking_zone=0.1, **narrow).braking_zone == 0.1
    with pytest.raises(ConfigError) as err:
        replace(LIM, braking_zone=above(0.1), **narrow)
    assert err.value.field == "braking_zone"


def test_every_per_joint_tuple_needs_one_value_per_joint() -> None:
    with pytest.raises(ConfigError) as err:
        replace(LIM, rom_low=(), rom_high=(), max_speed=(), torque_limit=(), torque_rate=())
    assert err.value.field == "rom_low" and "at least one" in str(err.value)
    for name in ("rom_high", "max_speed", "torque_limit", "torque_rate"):
        with pytest.raises(ConfigError) as err:
            replace(LIM, **{name: (*getattr(LIM, name), 1.0)})
        assert err.value.field == name and "(2, as rom_low)" in str(err.value)
    one = SafetyLimits(rom_low=(-1.0,), rom_high=(1.0,), braking_zone=0.1, max_speed=(1.0,),
                       torque_limit=(1.0,), torque_rate=(10.0,))
    assert one.n_joints == 1


# ------------------------------------------------------------------ frozen check, edge by edge
def _judged(state: SupervisorState, t: float, lim: SafetyLimits = LIM,
            **kw: object) -> SupervisorState:
    """One period with the reading unchanged from ``state``'s and the model saying a = 0."""
    base: dict[str, object] = dict(q=(-1.0, 0.5), qdd_model=(0.0, 0.0), qdd_bias=(0.0, 0.0))
    base.update(kw)
    return fault_of(u(t, **base), lim=lim, state=state)


def _watching(travel: float, speed: float = 0.0, since: float = 0.0) -> SupervisorState:
    return SupervisorState(q_prev=(-1.0, 0.5), changed_at=(since, since),
                           predicted_speed=(speed, 0.0), predicted_travel=(travel, 0.0),
                           model_bias=(0.0, 0.0), window_accel=(0.0, 0.0))


def test_the_frozen_travel_threshold_is_strict() -> None:
    assert _judged(_watching(0.01), 0.01).fault is Fault.NONE
    s = _judged(_watching(above(0.01)), 0.01)
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0


def test_the_frozen_window_includes_its_last_period() -> None:
    s = _judged(_watching(0.0099, speed=1.0), 0.05)  # + 1 mrad: over
    assert s.fault is Fault.SENSOR_STUCK
    # Past the window, a joint still predicted moving stays in the moving stage …
    s = _judged(_watching(0.0099, speed=1.0), above(0.05))
    assert s.fault is Fault.SENSOR_STUCK
    # … one slower than a count per window is at rest.
    s = _judged(_watching(0.0099, speed=0.02), above(0.05))
    assert s.fault is Fault.NONE and s.predicted_travel[0] == 0.0
    assert s.predicted_speed[0] == 0.0 and s.changed_at[0] == 0.0 and s.rest_accel[0] == 0.0


def test_the_predicted_motion_integrates_speed_then_acceleration_with_their_signs() -> None:
    s = _judged(_watching(0.0, speed=0.5), 0.01, qdd_model=(2.0, 0.0), qdd_bias=(0.0, 0.0))
    assert s.predicted_speed[0] == pytest.approx(0.5 + 2.0 * DT)
    assert s.predicted_travel[0] == pytest.approx((0.5 + 2.0 * DT) * DT)
    # The bias held from the change is added to the model's acceleration, not this period's.
    w = replace(_watching(0.0, speed=0.0), model_bias=(3.0, 0.0))
    s = _judged(w, 0.01, qdd_model=(2.0, 0.0), qdd_bias=(-100.0, 0.0))
    assert s.predicted_speed[0] == pytest.approx(5.0 * DT) and s.model_bias[0] == 3.0


def test_a_braking_joint_is_not_frozen_but_an_accelerating_one_is() -> None:
    # 0.3 rad/s braked at 12 rad/s² stops after 3.75 mrad: no fault; pushed the other way it
    # makes 30 mrad in the window.
    assert _frozen(100, v0=0.3, a=-12.0)[0].fault is Fault.NONE
    assert _frozen(100, v0=0.3, a=12.0)[0].fault is Fault.SENSOR_STUCK
    s, _ = _frozen(10, v0=0.3)
    assert s.predicted_travel[0] > 0.0 and s.predicted_speed[0] == 0.3


def test_a_window_starts_from_the_reading_and_speed_of_the_change() -> None:
    s = fault_of(u(0.25, q=(-1.0, 0.5), qd=(0.7, -0.2), qdd_model=(1.0, 1.0),
                   qdd_bias=(4.0, 5.0)))
    assert s.changed_at == (0.25, 0.25) and s.predicted_speed == (0.7, -0.2)
    assert s.predicted_travel == (0.0, 0.0) and s.model_bias == (4.0, 5.0)
    # Without a bias from the observer the model is taken as it is.
    s = fault_of(u(0.25, q=(-1.0, 0.5), qdd_model=(1.0, 1.0)))
    assert s.model_bias == (0.0, 0.0)
    # ½ · 7.5 · 0.05² = 9.4 mrad by the window's end, still speeding up: the moving stage
    # goes on and trips two periods later; ½ · 1 · 0.05² = 1.25 mrad is at rest.
    s, k = _frozen(100, v0=0.0, a=7.5)
    assert s.fault is Fault.SENSOR_STUCK and 51 <= k <= 53
    assert _frozen(100, v0=0.0, a=1.0)[0].fault is Fault.NONE


def test_the_first_frozen_joint_is_named() -> None:
    s = fault_of(u(0.0, q=(-1.01, 0.49)))
    for k in range(1, 60):
        _, s = supervise(LIM, s, u(k * DT, q=(-1.0, 0.5), qd=(0.7, 0.7) if k == 1 else (0, 0),
                                   qdd_model=(0.0, 0.0), qdd_bias=(0.0, 0.0)))
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0


def test_the_documented_defaults() -> None:
    """README, *Safety supervisor*: the thresholds a clinician is told about."""
    assert LIM.tracking_error == math.radians(10.0) and LIM.tracking_time == 0.5
    assert LIM.speed_fault_factor == 1.5 and LIM.plausible_margin == math.radians(15.0)
    assert LIM.stuck_time == 0.3 and LIM.stuck_speed == 0.1
    assert LIM.bridge_error_budget == 3 and LIM.overrun_budget == 5
    assert LIM.stall_time == 0.05 and LIM.heartbeat_timeout == 1.0
    assert LIM.frozen_travel == 0.01 and LIM.frozen_window == 0.05
    d = SafetyLimits(rom_low=(0.0, 0.0), rom_high=(1.0, 1.0), braking_zone=0.1,
                     max_speed=(1.0, 1.0), torque_limit=(1.0, 1.0))
    assert d.torque_rate == (2000.0, 2000.0)
    s = SupervisorState()
    assert s.tau_prev == (0.0, 0.0) and s.fault is Fault.NONE and s.fault_joint == -1
    assert s.bridge_errors == 0 and s.overruns == 0 and s.detected is Fault.NONE
    for name in ("tracking_since", "stuck_since"):
        assert math.isnan(getattr(s, name))
    for name in ("q_prev", "changed_at", "predicted_speed", "predicted_travel", "model_bias"):
        assert len(getattr(s, name)) == 2 and all(math.isnan(x) for x in getattr(s, name))
    x = u()
    assert x.tracking and x.bridge_ok and x.calibrated and not x.missed_deadline
    assert x.lateness == 0.0 and x.heartbeat_age == 0.0 and not x.heartbeat_required
    assert not x.recorder_overflow and x.qdd_model is None and x.qdd_bias is None


def test_a_zero_braking_zone_cuts_only_at_the_low_end_too() -> None:
    lim = replace(LIM, braking_zone=0.0)
    assert shape((above(-1.9), 0.5), (-1.0, 0.0), lim=lim)[0] == -1.0
    assert shape((-1.9, 0.5), (-1.0, 0.0), lim=lim)[0] == 0.0


def test_an_unhomed_device_is_judged_on_nothing_but_timing() -> None:
    s = fault_of(u(q=(math.nan, math.nan), calibrated=False))
    assert s.fault is Fault.NONE
    assert fault_of(u(q=(math.nan, math.nan), calibrated=False, lateness=1.0)).fault \
        is Fault.STALL


def test_acknowledge_sizes_its_timers_to_the_joints() -> None:
    s = SupervisorState(tau_prev=(1.0,) * 4, q_prev=(0.0,) * 4, changed_at=(0.0,) * 4,
                        predicted_speed=(1.0,) * 4, predicted_travel=(0.0,) * 4,
                        model_bias=(0.0,) * 4, fault=Fault.STALL)
    a = acknowledge(s)
    for name in ("changed_at", "predicted_speed", "predicted_travel", "model_bias"):
        assert len(getattr(a, name)) == 4 and all(math.isnan(x) for x in getattr(a, name))


def test_a_heartbeat_age_of_minus_infinity_is_no_heartbeat() -> None:
    # Found by test_a_non_finite_value_anywhere_latches: −inf passed `not age <= timeout`.
    x = SupervisorInput(t=0.0, dt=0.001, q=(0.0, 0.0), qd=(0.0, 0.0), q_ref=(0.0, 0.0),
                        qd_ref=(0.0, 0.0), tau_cmd=(0.0, 0.0), heartbeat_age=-math.inf,
                        heartbeat_required=True, bridge_ok=False)
    _, new = supervise(LIM, SupervisorState(), x)
    assert new.fault is Fault.HEARTBEAT


# ------------------------------------------------------------------ found by `make mutate`
def test_a_reading_frozen_late_in_a_session_is_judged_like_an_early_one() -> None:
    """The window is measured from the reading's last change, whatever the session time."""
    t0 = 5.0
    s = fault_of(u(t0, q=(-1.01, 0.5)))
    for k in range(1, 60):
        x = u(t0 + k * DT, q=(-1.0, 0.5), qd=(0.5 if k == 1 else 0.0, 0.0),
              qdd_model=(0.0, 0.0), qdd_bias=(0.0, 0.0))
        _, s = supervise(LIM, s, x)
        if s.fault is not Fault.NONE:
            break
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 0 and k == 21


def test_a_joint_at_rest_past_its_window_does_not_keep_the_next_one_from_being_judged(
) -> None:
    # Joint 0 unchanged since 0 s (past its window: at rest under an unchanged torque);
    # joint 1 changed 10 ms ago at 1 rad/s and has 9.9 mrad of predicted travel: this period
    # takes it over 10 mrad.
    s = SupervisorState(q_prev=(-1.0, 0.5), changed_at=(0.0, 0.2),
                        predicted_speed=(0.0, 1.0), predicted_travel=(0.0, 0.0099),
                        model_bias=(0.0, 0.0), rest_accel=(0.0, math.nan),
                        window_accel=(0.0, 0.0))
    new = _judged(s, 0.21)
    assert new.fault is Fault.SENSOR_STUCK and new.fault_joint == 1
    assert new.predicted_travel[0] == 0.0
    assert new.predicted_travel[1] == pytest.approx(0.0099 + 1.0 * DT)


def test_a_period_without_a_reading_keeps_the_tracking_and_stuck_timers_running() -> None:
    """A failed bridge transaction is no evidence the error or the freeze went away."""
    lim = replace(LIM, tracking_error=0.1, tracking_time=0.5, bridge_error_budget=3)
    far = dict(q_ref=(-0.8, 0.5))
    s = fault_of(u(0.0, **far), u(0.25, bridge_ok=False, **far), lim=lim)
    assert s.fault is Fault.NONE and s.tracking_since == 0.0
    s = fault_of(u(0.5, **far), lim=lim, state=s)
    assert s.fault is Fault.TRACKING
    lim = replace(LIM, stuck_time=0.25, stuck_speed=0.125)
    moving = dict(qd_ref=(0.0, -0.125))
    s = fault_of(u(0.0, **moving), u(0.125, **moving), u(0.25, bridge_ok=False, **moving),
                 lim=lim)
    assert s.fault is Fault.NONE and s.stuck_since == 0.125
    s = fault_of(u(0.375, **moving), lim=lim, state=s)
    assert s.fault is Fault.SENSOR_STUCK and s.fault_joint == 1


def test_actuator_limits_of_the_wrong_length_are_refused_with_the_joint_count() -> None:
    with pytest.raises(ConfigError, match=r"torque_limits needs one value per joint \(2\)"):
        LIM.within_actuators((1.0, 2.0, 3.0))


@pytest.mark.parametrize(("kw", "joint"), [
    ({"qd": (0.0, math.nan)}, 1), ({"qd": (-INF, 0.0)}, 0), ({"q": (-1.0, INF)}, 1),
    ({"q": (math.nan, 0.5)}, 0), ({"q_ref": (math.nan, 0.5)}, 0), ({"qd_ref": (0.0, INF)}, 1),
    ({"tau_cmd": (0.0, math.nan)}, 1),
    # The model's acceleration is no joint's reading: not joint-specific.
    ({"qdd_model": (math.nan, 0.0)}, -1), ({"qdd_model": (0.0, 0.0), "qdd_bias": (0.0, INF)}, -1),
])
def test_a_non_finite_input_names_its_joint(kw: dict[str, object], joint: int) -> None:
    s = fault_of(u(**kw))
    assert s.fault is not Fault.NONE and s.fault_joint == joint


@pytest.mark.parametrize("j", [0, 1])
def test_the_braking_zone_scales_the_commanded_torque_not_a_unit_one(j: int) -> None:
    """d/w multiplies the command: 4 N·m a quarter of the zone from an end is 1 N·m."""
    w = LIM.braking_zone
    for end, sign in ((LIM.rom_high[j], 1.0), (LIM.rom_low[j], -1.0)):
        q = [-1.0, 0.5]
        q[j] = end - sign * w / 4
        cmd = [0.0, 0.0]
        cmd[j] = sign * 4.0
        out = shape((q[0], q[1]), (cmd[0], cmd[1]))
        assert out[j] == pytest.approx(sign * 1.0, rel=1e-12)
