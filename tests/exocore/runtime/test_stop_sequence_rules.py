"""The category-1 stop sequence rule by rule, on short simulated sessions.

Each test runs a 2 s ACL session on the simulator bridge at the fast pace (a manual clock),
with stop times chosen so that the sequence's timers land exactly on their thresholds
(0.25 s is a whole number of 1 ms periods and exact in binary): the first period *at* a
``>=`` threshold and the first period *past* a ``>`` one are told apart. Every period of a
stop is checked against the stop's rules recomputed here from the recorded readings
(:func:`_expected_phases`), the hold law's torque against its formula, and the torque sent
against the supervisor's shaping of it from the torque sent the period before.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import pytest

from exocore.bridges.simulated import FaultInjection
from exocore.clock import ManualClock
from exocore.models.two_link import gravity_entries
from exocore.runtime.channels import (
    ESTOP_HELD,
    ESTOP_OFF,
    ESTOP_SEEN,
    FAULT_JOINT,
    FlightRecorder,
    LatestSample,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.loop import (
    BRAKE_WINDOW,
    STOP_CUT,
    STOP_HOLD,
    STOP_NONE,
    STOP_OFF,
    STOP_RELEASE,
    ControlLoop,
    LoopConfig,
    QueueCommands,
    StopConfig,
)
from exocore.runtime.samples import LEG_CODES
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts, make_bridges
from exocore.runtime.states import FAULT_MESSAGES, Fault, SessionState
from exocore.supervisor import shape_torque
from tests.support.runtime import Run, run, session

DT = 1e-3
#: Timers that land on whole periods: a still leg is released exactly still_time after the
#: stop, the release ends exactly release_time after it starts.
STOP = StopConfig(still_time=0.25, brake_time=0.25, hold_timeout=0.5, release_time=0.25)
ACK_HOLD = "the controlled stop is still braking and holding the leg; acknowledge once " \
           "torque is off"
ACK_RELEASE = "the controlled stop is still releasing the leg (hold torque ramping down); " \
              "acknowledge once torque is off"


def short(schedule: list[tuple[float, str]] | None = None, *, stop: StopConfig = STOP,
          exit_when_latched: bool = True, exit_when_done: bool = True,
          max_periods: int | None = 6000, **kw: Any) -> Run:
    sess = kw.pop("session", session(duration=2.0, lead_in=0.5, lead_out=0.5))
    loop = LoopConfig(pace="fast", stop=stop, exit_when_latched=exit_when_latched,
                      exit_when_done=exit_when_done)
    return run(schedule, session=sess, loop=loop, max_periods=max_periods, **kw)


def _first(s: np.ndarray, mask: np.ndarray) -> int:
    assert mask.any()
    return int(np.argmax(mask))


def _expected_phases(r: Run, k0: int) -> np.ndarray:
    """The stop phase of every period from ``k0`` (the stop's first period) by the rules of
    the category-1 stop (StopConfig, BRAKE_WINDOW), from the recorded times and readings:
    braking judged on the mean speed from positions over each window, still = every joint
    within still_band of where it was still_time ago, release on still or after
    hold_timeout, category 0 when still faster than brake_speed after brake_time, torque
    off release_time after the release started."""
    s, sc = r.samples, r.loop.cfg.stop
    t, q = s["t"], s["q"]
    phase, t0 = STOP_HOLD, float(t[k0])
    brake_t, brake_pose, speed = t0, r.loop.hold_pose.copy(), 0.0
    still_since, still_pose, release_t0 = math.nan, np.zeros(2), math.nan
    out = np.full(s.size - k0, -1)
    for i, k in enumerate(range(k0, s.size)):
        tk, qk = float(t[k]), q[k]
        if phase == STOP_HOLD:
            if tk - brake_t >= BRAKE_WINDOW:
                speed = float(np.max(np.abs(qk - brake_pose))) / (tk - brake_t)
                brake_t, brake_pose = tk, qk.copy()
            if math.isnan(still_since) or float(np.max(np.abs(qk - still_pose))) > sc.still_band:
                still_since, still_pose = tk, qk.copy()
            elif tk - still_since >= sc.still_time:
                phase, release_t0 = STOP_RELEASE, tk
            if phase == STOP_HOLD:
                if tk - t0 > sc.brake_time and speed > sc.brake_speed:
                    phase = STOP_CUT
                elif tk - t0 > sc.hold_timeout:
                    phase, release_t0 = STOP_RELEASE, tk
        elif phase == STOP_RELEASE and tk - release_t0 >= sc.release_time:
            phase = STOP_OFF
        out[i] = phase
        if phase in (STOP_CUT, STOP_OFF):
            out[i + 1:] = phase
            break
    return out


def _hold_law(r: Run, ks: np.ndarray) -> np.ndarray:
    """τ = s·(g0(q) + K (q_hold − q)) − D q̇ at samples ``ks``, s = 1 while holding and
    1 → 0 over release_time in the release (recomputed from the recorded samples)."""
    s, loop, sc = r.samples, r.loop, r.loop.cfg.stop
    out = np.zeros((ks.size, 2))
    rel = s["stop_phase"] == STOP_RELEASE
    t_rel = float(s["t"][_first(s, rel)]) if rel.any() else math.nan
    for i, k in enumerate(ks):
        q, qd = s["q"][k], s["qd"][k]
        scale = 1.0
        if s["stop_phase"][k] != STOP_HOLD and not math.isnan(t_rel):
            # (The period the release starts in ran the law while still holding.)
            since = float(s["t"][k]) - t_rel
            ramp = since / sc.release_time if sc.release_time > 0 else 1.0 if since else 0.0
            scale = max(0.0, 1.0 - ramp)
        g = gravity_entries(float(q[0]), float(q[1]), loop.c_nominal)
        for j in range(2):
            out[i, j] = (scale * (g[j] + sc.hold_stiffness[j] * (loop.hold_pose[j] - q[j]))
                         - sc.hold_damping[j] * qd[j])
    return out


def _check_stop(r: Run, k0: int) -> np.ndarray:
    """Every period from ``k0`` follows the stop's rules; returns the expected phases."""
    s = r.samples
    want = _expected_phases(r, k0)
    np.testing.assert_array_equal(s["stop_phase"][k0:], want)
    driven = np.arange(k0, s.size)[np.isin(want, (STOP_HOLD, STOP_RELEASE))]
    assert driven.size
    # The hold law's command, and what was sent: it shaped by the supervisor's limits from
    # the torque sent the period before (never more, never a different law).
    np.testing.assert_allclose(s["tau_cmd"][driven], _hold_law(r, driven), rtol=0, atol=1e-12)
    lim = r.loop.parts.limits
    for k in driven:
        sent = shape_torque(lim, tuple(s["q"][k]), tuple(s["qd"][k]), tuple(s["tau_cmd"][k]),
                            tuple(s["tau"][k - 1]), DT)
        np.testing.assert_array_equal(s["tau"][k], sent)
    assert np.all(s["torque_on"][driven] == 1)
    ended = np.arange(k0, s.size)[np.isin(want, (STOP_OFF, STOP_CUT))]
    assert np.all(s["torque_on"][ended] == 0) and np.all(s["tau"][ended] == 0.0)
    return want


# ------------------------------------------------------------------ the sequence, rule by rule
def test_an_estop_brakes_holds_releases_and_switches_off_on_exact_periods() -> None:
    r = short([(0.0, "start"), (1.0, "estop")])
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    assert s["t"][k0] == 1.0 and s["state"][k0] == SessionState.ESTOPPED.code
    want = _check_stop(r, k0)
    t = s["t"][k0:]
    # Still from the stop on: the release starts exactly still_time after it (the period
    # *at* the threshold), torque goes off exactly release_time later.
    assert t[want == STOP_RELEASE][0] == 1.0 + STOP.still_time
    assert t[want == STOP_OFF][0] == 1.0 + STOP.still_time + STOP.release_time
    assert r.status[ESTOP_SEEN] == r.status[ESTOP_HELD] == s["period"][k0]
    assert r.status[ESTOP_OFF] == s["period"][k0 + int(np.argmax(want == STOP_OFF))]
    assert r.outcome.state is SessionState.ESTOPPED and r.outcome.fault is Fault.ESTOP_COMMAND
    assert r.outcome.message == FAULT_MESSAGES[Fault.ESTOP_COMMAND]
    assert r.status[FAULT_JOINT] == -1
    assert not r.bridge.torque_on


def test_a_paused_leg_stopped_off_the_period_grid_follows_the_same_rules() -> None:
    r = short([(0.0, "start"), (0.6, "pause"), (1.5, "estop")])
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    assert s["state"][k0 - 1] == SessionState.PAUSED.code
    want = _check_stop(r, k0)
    assert STOP_RELEASE in want and STOP_OFF in want


def test_a_hold_that_never_gets_still_releases_in_the_first_period_past_its_timeout() -> None:
    r = short(faults=(FaultInjection("estop_button", 1.0),
                      FaultInjection("tremor", 1.0, magnitude=1.5)))
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    assert s["t"][k0] == 1.0
    want = _check_stop(r, k0)
    # Held exactly hold_timeout (500 periods) at 1.5 s: not yet; released in the period
    # after.
    assert int(np.argmax(want == STOP_RELEASE)) == round(STOP.hold_timeout / DT) + 1
    assert r.outcome.fault is Fault.ESTOP_INPUT
    assert r.outcome.message == FAULT_MESSAGES[Fault.ESTOP_INPUT]


def test_a_hold_still_fast_after_the_brake_time_is_cut_in_the_first_period_past_it() -> None:
    r = short(faults=(FaultInjection("estop_button", 1.0),
                      FaultInjection("tremor", 1.0, magnitude=20.0)))
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    want = _check_stop(r, k0)
    cut = k0 + int(np.argmax(want == STOP_CUT))
    assert cut - k0 == round(STOP.brake_time / DT) + 1  # the first period past it
    assert s["stop_phase"][cut] == STOP_CUT and s["torque_on"][cut] == 0
    assert STOP_RELEASE not in want
    # The e-stop stays what is latched; the message says what followed.
    assert r.outcome.fault is Fault.ESTOP_INPUT
    assert r.outcome.message == (f"{FAULT_MESSAGES[Fault.ESTOP_INPUT]}; "
                                 "controlled stop failed: torque cut")
    assert r.status[ESTOP_OFF] == s["period"][cut]
    assert not r.bridge.torque_on


def test_a_brake_time_shorter_than_the_speed_window_does_not_cut_before_a_speed_is_measured(
) -> None:
    stop = StopConfig(still_time=0.25, brake_time=0.05, hold_timeout=0.5, release_time=0.25)
    assert stop.brake_time < BRAKE_WINDOW
    r = short([(0.0, "start"), (1.0, "estop")], stop=stop)
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    want = _check_stop(r, k0)
    assert STOP_CUT not in want and STOP_OFF in want
    assert "failed" not in r.outcome.message


def test_the_braking_speed_is_first_judged_exactly_one_window_after_the_stop() -> None:
    # A stop at 0.225 s: 0.325 s − 0.225 s is exactly BRAKE_WINDOW in binary, so the first
    # mean speed is measured in the period at the window's end (not the one after), and a
    # brake time shorter than the window cuts the still-fast leg right then.
    stop = StopConfig(still_time=0.25, brake_time=0.05, hold_timeout=0.5, release_time=0.25)
    r = short(faults=(FaultInjection("estop_button", 0.225),
                      FaultInjection("tremor", 0.0, magnitude=20.0)), stop=stop)
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    assert s["t"][k0] == 0.225 and s["t"][k0 + 100] - s["t"][k0] == BRAKE_WINDOW
    want = _check_stop(r, k0)
    assert int(np.argmax(want == STOP_CUT)) == round(BRAKE_WINDOW / DT)


def test_a_release_of_zero_time_ends_in_the_period_after_it_starts() -> None:
    stop = StopConfig(still_time=0.25, brake_time=0.25, hold_timeout=0.5, release_time=0.0)
    r = short([(0.0, "start"), (1.0, "estop")], stop=stop)
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    want = _check_stop(r, k0)
    rel = np.flatnonzero(want == STOP_RELEASE)
    off = int(np.argmax(want == STOP_OFF))
    # One period marked releasing; the next runs the law at scale 0 — the damping alone, no
    # division by the zero time — and switches torque off.
    assert rel.size == 1 and off == rel[0] + 1
    np.testing.assert_allclose(s["tau_cmd"][k0 + off],
                               -np.array(stop.hold_damping) * s["qd"][k0 + off], atol=1e-12)
    assert not r.bridge.torque_on


def _holding_loop() -> ControlLoop:
    """A loop on the simulator bridge, put in the hold of a stop entered at 0 s (its
    stop-progress rule is then stepped by hand, at thresholds no simulated reading hits)."""
    cfg = RuntimeConfig(session=session(duration=2.0, lead_in=0.5, lead_out=0.5), pace="fast",
                        loop=LoopConfig(pace="fast", stop=STOP))
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    loop = ControlLoop(parts[0], bridges[0], clock, cfg.loop, SampleRing(10), LatestSample(),
                       StatusBlock(), FlightRecorder(10), QueueCommands())
    loop.state, loop.stop_phase, loop.torque_on = SessionState.ESTOPPED, STOP_HOLD, True
    loop.stop_t0, loop.brake_t = 0.0, 0.0
    loop.q[:] = (-1.0, 0.5)
    loop.brake_pose = loop.q.copy()
    return loop


def test_a_joint_exactly_still_band_from_where_it_was_counts_as_still() -> None:
    for off, still in ((STOP.still_band, True), (math.nextafter(STOP.still_band, 1.0), False)):
        loop = _holding_loop()
        loop.still_since, loop.still_pose = 0.0, np.array([-1.0, 0.0])
        loop.q[:] = (-1.0, off)
        assert loop.q[1] - loop.still_pose[1] == off
        loop._stop_progress(STOP.still_time)
        assert loop.stop_phase == (STOP_RELEASE if still else STOP_HOLD), off
        assert loop.still_since == (0.0 if still else STOP.still_time)


def test_a_hold_exactly_at_the_brake_speed_has_braked() -> None:
    t = STOP.brake_time + 0.0625  # past the brake time, mid-window (no new measurement)
    for speed, cut in ((STOP.brake_speed, False),
                       (math.nextafter(STOP.brake_speed, 1.0), True)):
        loop = _holding_loop()
        loop.brake_t, loop.brake_mean_speed = t - 0.03125, speed
        loop._stop_progress(t)
        assert loop.stop_phase == (STOP_CUT if cut else STOP_HOLD), speed
        assert loop.torque_on is not cut


# ------------------------------------------------------------------ the fault's own period
def test_a_protective_stop_sends_the_hold_torque_in_its_own_period_and_keeps_its_joint(
) -> None:
    # A 25 N·m spasm of the knee during the lead-in throws the ankle past 1.5 × its speed
    # limit; the hold cannot brake it within brake_time: category 0 follows.
    r = short(faults=(FaultInjection("spasm", 1.0, duration=0.3, magnitude=25.0, joint=0),))
    s = r.samples
    k = _first(s, s["fault"] != 0)
    assert s["fault"][k] == Fault.OVERSPEED and s["stop_phase"][k] == STOP_HOLD
    assert s["state"][k] == SessionState.FAULTED.code and s["torque_on"][k] == 1
    # The period that latched ran the controller first; what was recorded and sent is the
    # hold law's, shaped from the torque sent the period before (not the controller's).
    want = _check_stop(r, k)
    assert STOP_CUT in want
    assert r.outcome.fault is Fault.OVERSPEED and r.status[FAULT_JOINT] == 1
    assert r.outcome.message == (f"{FAULT_MESSAGES[Fault.OVERSPEED]} (ankle); controlled "
                                 "stop failed: torque cut")


def test_a_category_0_fault_cuts_torque_in_its_own_period_and_records_the_command() -> None:
    # A slipped encoder coupling: the knee reads 2 rad off, beyond its plausible range.
    r = short(faults=(FaultInjection("reading_offset", 1.0, magnitude=2.0, joint=0),))
    s = r.samples
    k = _first(s, s["fault"] != 0)
    assert s["fault"][k] == Fault.SENSOR_RANGE and s["stop_phase"][k] == STOP_CUT
    assert s["torque_on"][k] == 0 and np.all(s["tau"][k:] == 0.0)
    # The command recorded in that period is the controller's that met the fault (the
    # flight recorder's evidence), not a hold law run on an implausible reading.
    ctl = s["tau_cmd"][k]
    assert np.all(np.isfinite(ctl)) and not np.allclose(ctl, 0.0)
    hold = np.asarray(gravity_entries(float(s["q"][k, 0]), float(s["q"][k, 1]),
                                      r.loop.c_nominal)) - \
        np.asarray(r.loop.cfg.stop.hold_damping) * s["qd"][k]
    assert np.abs(ctl - hold).max() > 0.1
    assert r.outcome.message == f"{FAULT_MESSAGES[Fault.SENSOR_RANGE]} (knee)"
    assert STOP_HOLD not in set(s["stop_phase"].tolist())
    assert not r.bridge.torque_on


# ------------------------------------------------------------------ overlapping stops
def test_a_sensor_fault_during_the_release_cuts_torque_and_the_estop_stays_latched() -> None:
    r = short([(0.0, "start"), (1.0, "estop")], faults=(FaultInjection("nan", 1.3),))
    s = r.samples
    k = _first(s, np.isnan(s["q"][:, 0]))  # the first non-finite reading
    assert s["stop_phase"][k - 1] == STOP_RELEASE
    assert s["stop_phase"][k] == STOP_CUT and s["torque_on"][k] == 0
    assert r.outcome.fault is Fault.ESTOP_COMMAND
    assert r.outcome.message == (f"{FAULT_MESSAGES[Fault.ESTOP_COMMAND]}; then "
                                 f"{FAULT_MESSAGES[Fault.SENSOR_NAN]}: torque cut")
    assert r.status[ESTOP_OFF] == s["period"][k]
    assert not r.bridge.torque_on


def test_a_sensor_fault_during_the_hold_cuts_torque_in_its_period() -> None:
    r = short([(0.0, "start"), (1.0, "estop")], faults=(FaultInjection("nan", 1.1),))
    s = r.samples
    k = _first(s, np.isnan(s["q"][:, 0]))
    assert s["stop_phase"][k - 1] == STOP_HOLD
    assert s["stop_phase"][k] == STOP_CUT and s["torque_on"][k] == 0
    assert np.all(s["fault"][k:] == Fault.ESTOP_COMMAND)


def test_an_estop_while_idle_switches_nothing_on_and_latches_at_once() -> None:
    r = short([(0.5, "estop"), (0.7, "start")], max_periods=1000, exit_when_latched=False)
    s = r.samples
    k = _first(s, s["state"] == SessionState.ESTOPPED.code)
    assert s["stop_phase"][k] == STOP_OFF
    assert np.all(s["torque_on"] == 0) and np.all(s["tau"] == 0.0)
    assert r.status[ESTOP_SEEN] == r.status[ESTOP_OFF] == s["period"][k]
    assert r.status[ESTOP_HELD] == -1
    assert r.outcome.fault is Fault.ESTOP_COMMAND
    reasons = dict(r.outcome.refusals)
    assert reasons["start"] == "the session is estopped: acknowledge it first"


def test_an_estop_after_a_faults_torque_is_off_shows_estopped_and_keeps_the_first_fault(
) -> None:
    r = short([(0.0, "start"), (1.2, "estop"), (1.3, "estop")],
              faults=(FaultInjection("nan", 1.0, duration=0.05),), exit_when_latched=False,
              max_periods=1500)
    assert r.outcome.refusals == ()
    s = r.samples
    kf = _first(s, s["fault"] != 0)
    ke = _first(s, s["state"] == SessionState.ESTOPPED.code)
    assert s["stop_phase"][kf] == STOP_CUT and s["state"][kf] == SessionState.FAULTED.code
    assert s["stop_phase"][ke] == STOP_CUT  # the sequence under way is unchanged
    assert np.all(s["fault"][kf:] == Fault.SENSOR_NAN)
    # Torque was already off: the e-stop is off in the period it was seen; the second
    # e-stop changes nothing.
    assert r.status[ESTOP_SEEN] == r.status[ESTOP_OFF] == s["period"][ke]
    assert r.outcome.state is SessionState.ESTOPPED and r.outcome.fault is Fault.SENSOR_NAN
    code, _ = r.flight.read()
    assert code == Fault.SENSOR_NAN


def test_an_estop_during_a_faults_hold_is_off_when_the_hold_ends() -> None:
    spasm = FaultInjection("spasm", 1.0, duration=0.3, magnitude=25.0, joint=0)
    ref = short(faults=(spasm,))
    kf = _first(ref.samples, ref.samples["fault"] != 0)
    t_e = float(ref.samples["t"][kf]) + 0.1
    r = short([(0.0, "start"), (t_e, "estop")], faults=(spasm,))
    s = r.samples
    ke = _first(s, s["state"] == SessionState.ESTOPPED.code)
    assert s["stop_phase"][ke] == STOP_HOLD
    n = min(s.size, ref.samples.size)
    np.testing.assert_array_equal(s["stop_phase"][:n], ref.samples["stop_phase"][:n])
    np.testing.assert_array_equal(s["tau"][:n], ref.samples["tau"][:n])
    off = _first(s, np.isin(s["stop_phase"], (STOP_OFF, STOP_CUT)))
    assert r.status[ESTOP_SEEN] == s["period"][ke] == r.status[ESTOP_HELD]
    assert r.status[ESTOP_OFF] == s["period"][off]
    assert r.outcome.fault is Fault.OVERSPEED


def test_a_lost_host_during_a_hold_lets_the_stop_finish_then_exits() -> None:
    r = short([(0.0, "start"), (1.0, "estop")], closed_at=1.1, exit_when_latched=False)
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    want = _check_stop(r, k0)
    assert want[-1] == STOP_OFF and r.loop.done
    assert r.outcome.fault is Fault.ESTOP_COMMAND
    assert r.outcome.message == FAULT_MESSAGES[Fault.ESTOP_COMMAND]


# ------------------------------------------------------------------ acknowledgements
def test_acknowledgements_during_the_hold_and_release_are_refused_with_the_phase() -> None:
    r = short([(0.0, "start"), (1.0, "estop"), (1.1, "acknowledge"), (1.3, "acknowledge")])
    assert [why for c, why in r.outcome.refusals] == [ACK_HOLD, ACK_RELEASE]
    s = r.samples
    assert r.outcome.state is SessionState.ESTOPPED
    _check_stop(r, _first(s, s["stop_phase"] != STOP_NONE))


def test_an_acknowledgement_while_the_estop_button_is_pressed_is_refused() -> None:
    r = short(faults=(FaultInjection("estop_button", 1.0),), exit_when_latched=False,
              schedule=[(0.0, "start"), (1.8, "acknowledge")], max_periods=2000)
    assert dict(r.outcome.refusals)["acknowledge"] == (
        "the cause is still present (e-stop input pressed or the device unreachable)")
    assert r.outcome.state is SessionState.ESTOPPED


def test_an_acknowledgement_once_off_resets_everything_and_a_new_start_drives_again(
) -> None:
    r = short([(0.0, "start"), (1.0, "estop"), (1.8, "acknowledge"), (2.0, "start")],
              exit_when_latched=False, max_periods=2300)
    s = r.samples
    assert r.outcome.refusals == ()
    k = _first(s, s["t"] >= 1.81)
    assert s["state"][k] == SessionState.IDLE.code and s["stop_phase"][k] == STOP_NONE
    assert s["fault"][k] == Fault.NONE and s["torque_on"][k] == 0
    # The new start: a lead-in with torque on, no fault, nothing left of the old stop.
    after = s["t"] >= 2.01
    assert np.all(s["state"][after] == SessionState.LEAD_IN.code)
    assert np.all(s["torque_on"][after] == 1) and np.all(s["stop_phase"][after] == STOP_NONE)
    assert r.outcome.fault is Fault.NONE and r.outcome.message == ""
    assert r.loop.sup.fault is Fault.NONE and r.loop.sup.bridge_errors == 0


# ------------------------------------------------------------------ commands around a stop
def test_pausing_the_lead_in_resumes_into_the_lead_in_and_the_reference_stops_meanwhile(
) -> None:
    r = short([(0.0, "start"), (0.1, "pause"), (0.9, "resume")], max_periods=1100)
    s = r.samples
    assert r.state_at(0.5) == "paused" and r.state_at(0.95) == "lead_in"
    paused = (s["t"] > 0.7) & (s["t"] < 0.9)
    assert np.all(s["qd_ref"][paused] == 0.0)
    assert np.abs(s["qd_ref"][s["t"] < 0.1]).max() > 0.0


def test_a_stop_ramps_to_rest_and_a_second_stop_while_ramping_changes_nothing() -> None:
    one = short([(0.0, "start"), (1.0, "stop")])
    two = short([(0.0, "start"), (1.0, "stop"), (1.2, "stop")])
    assert one.outcome.state is two.outcome.state is SessionState.STOPPED
    assert two.outcome.refusals == ()
    np.testing.assert_array_equal(one.samples["q_ref"], two.samples["q_ref"])
    rest = one.loop.parts.trajectory.rest_pose
    np.testing.assert_allclose(one.samples["q_ref"][-1], rest, atol=1e-9)
    assert one.samples["tau"][-1].tolist() == [0.0, 0.0] and not one.bridge.torque_on


def test_a_stop_during_the_lead_out_is_accepted_and_the_session_finishes() -> None:
    r = short([(0.0, "start"), (4.5, "stop")])
    assert r.state_at(4.49) == "lead_out"
    assert r.outcome.state is SessionState.FINISHED and r.outcome.refusals == ()
    assert r.samples["tau"][-1].tolist() == [0.0, 0.0]


def test_an_estop_once_finished_is_accepted_and_changes_nothing() -> None:
    r = short([(0.0, "start"), (4.9, "estop"), (5.0, "estop")], exit_when_done=False,
              max_periods=5100)
    s = r.samples
    assert r.state_at(4.85) == "finished"
    assert r.outcome.state is SessionState.FINISHED and r.outcome.fault is Fault.NONE
    assert r.status[ESTOP_SEEN] == -1 and r.status[ESTOP_OFF] == -1
    assert np.all(s["state"][s["t"] > 4.85] == SessionState.FINISHED.code)


def test_a_second_estop_keeps_the_first_ones_period() -> None:
    r = short([(0.0, "start"), (1.0, "estop"), (1.1, "estop")])
    s = r.samples
    k0 = _first(s, s["stop_phase"] != STOP_NONE)
    assert r.status[ESTOP_SEEN] == s["period"][k0]
    _check_stop(r, k0)


def test_refusals_and_cuts_are_logged_with_their_reason(caplog: pytest.LogCaptureFixture
                                                        ) -> None:
    caplog.set_level(logging.INFO, logger="exocore.runtime.loop")
    short([(0.0, "start"), (1.0, "estop"), (1.1, "acknowledge")],
          faults=(FaultInjection("nan", 1.3),))
    text = caplog.text
    assert f"refused acknowledge while estopped: {ACK_HOLD}" in text
    assert "sensor_nan during a controlled stop: torque cut" in text
    caplog.clear()
    short(faults=(FaultInjection("reading_offset", 1.0, magnitude=2.0, joint=0),))
    assert (f"session fault sensor_range: {FAULT_MESSAGES[Fault.SENSOR_RANGE]} (knee)"
            in caplog.text)


# ------------------------------------------------------------------ bilateral
def test_the_other_leg_of_a_bilateral_session_holds_in_the_faults_own_period() -> None:
    r = short(faults=(FaultInjection("nan", 1.0, leg=0),),
              session=session(routine="gait", controller="thosmc", legs="both",
                              duration=2.0, lead_in=0.5, lead_out=0.5))
    s = r.samples
    good = s[s["leg"] == LEG_CODES["right"]]
    k = _first(good, good["fault"] != 0)
    assert good["fault"][k] == Fault.OTHER_LEG and good["stop_phase"][k] == STOP_HOLD
    bilateral: Any = r.loop  # a BilateralLoop: one ControlLoop per leg
    lim = bilateral.legs[1].parts.limits
    sent = shape_torque(lim, tuple(good["q"][k]), tuple(good["qd"][k]),
                        tuple(good["tau_cmd"][k]), tuple(good["tau"][k - 1]), DT)
    np.testing.assert_array_equal(good["tau"][k], sent)
    assert good["torque_on"][k] == 1


def test_a_start_the_leg_cannot_take_is_refused_with_its_reason_and_logged(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="exocore.runtime.loop")
    r = short([(0.0, "start")], sim={"homed": False}, max_periods=200)
    why = "the device is not homed: zero its joints before starting"
    assert r.outcome.refusals == (("start", why),)
    assert f"refused start: {why}" in caplog.text
    assert r.outcome.state is SessionState.IDLE
    assert np.all(r.samples["torque_on"] == 0) and not r.bridge.torque_on


def test_a_resume_continues_a_paused_lead_in_and_does_not_restart_it() -> None:
    """A resume into a paused lead-in goes on where the lead-in paused: RUNNING comes later
    by the pause's length, not by a fresh lead-in from the leg's pose (the mutant that
    restarted it on any command into LEAD_IN came 0.19 s later still)."""
    def running_at(schedule: list[tuple[float, str]]) -> float:
        s = run(schedule, max_periods=12_000).samples
        return float(s["t"][int(np.argmax(s["state"] == SessionState.RUNNING.code))])

    plain = running_at([(0.0, "start")])
    paused = running_at([(0.0, "start"), (0.5, "pause"), (2.0, "resume")])
    assert abs((paused - plain) - 1.5) < 0.05, (plain, paused)


def test_after_an_estop_the_reference_is_what_the_stop_holds_then_the_leg() -> None:
    """The recorded reference (the 3D view's ghost, the replay) after an E-STOP: the pose the
    hold began at while the stop drives the leg, the leg itself once torque is off — never
    the routine's last target, which the leg is no longer taken to."""
    r = short([(0.0, "start"), (1.0, "estop")], exit_when_latched=False, max_periods=9000)
    s = r.samples
    k0 = _first(s, s["stop_phase"] == STOP_HOLD)
    holding = np.isin(s["stop_phase"], (STOP_HOLD, STOP_RELEASE))
    holding[k0] = False  # the stop began in this period, after its reference was set
    pose = s["q_ref"][k0 + 1]
    assert holding.sum() > 100
    assert np.all(s["q_ref"][holding] == pose)
    np.testing.assert_allclose(pose, r.loop.stop_seq.hold_pose, atol=0.0)
    off = s["stop_phase"] == STOP_OFF
    off[_first(s, off)] = False  # torque went off in this period, after its reference
    assert off.sum() > 10 and np.all(s["q_ref"][off] == s["q"][off])
    # The routine's target a moment before the stop was somewhere else.
    assert np.abs(s["q_ref"][k0 - 1] - s["q"][k0 - 1]).max() < 0.2
