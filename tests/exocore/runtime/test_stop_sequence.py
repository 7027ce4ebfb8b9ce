"""The category-1 stop sequence in the loop (brake and hold, release, torque off) and what
may and may not interrupt it: an acknowledgement, a second fault, an e-stop, a lost host."""

from __future__ import annotations

import math
import time

import numpy as np

from exocore.bridges.simulated import FaultInjection, SimulatorBridge
from exocore.clock import ManualClock
from exocore.models.two_link import gravity_entries
from exocore.runtime.campaign import peak_speed_toward_rom_end, run_fault
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import (
    STOP_CUT,
    STOP_HOLD,
    STOP_OFF,
    STOP_RELEASE,
    ControlLoop,
    LoopConfig,
    QueueCommands,
)
from exocore.runtime.process import SessionProcess
from exocore.runtime.session_runtime import (
    LimitOverrides,
    RuntimeConfig,
    build_parts,
    safety_limits,
)
from exocore.runtime.states import Fault, SessionState
from exocore.session import SessionConfig
from exocore.supervisor import shape_torque
from tests.support.runtime import Run, run, session

DT = 1e-3


def test_an_acknowledgement_during_the_hold_is_refused_and_the_leg_is_not_dropped() -> None:
    """Issue 13: an ACL session e-stopped at 6 s and acknowledged 50 ms later went to idle
    with torque on and zero torque commanded: the leg fell 34° (knee) and 38° (ankle)."""
    r = run([(0.0, "start"), (6.0, "estop"), (6.05, "acknowledge")], max_periods=15_000)
    s = r.samples
    reasons = dict(r.outcome.refusals)
    assert "acknowledge" in reasons, r.outcome.refusals
    assert "stop" in reasons["acknowledge"] and "torque" in reasons["acknowledge"]
    # The stop ran to its end as if nothing had been sent.
    assert r.outcome.state is SessionState.ESTOPPED
    after = s["t"] >= 6.0
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(s["stop_phase"][after].tolist())
    # Never idle while torque is on, and the hold law kept the leg where it was stopped.
    idle = s["state"] == SessionState.IDLE.code
    assert not np.any(idle & (s["torque_on"] == 1))
    window = (s["t"] >= 6.0) & (s["t"] <= 7.05)
    moved = np.degrees(np.ptp(s["q"][window], axis=0))
    assert moved.max() < 6.0, moved
    assert not r.bridge.torque_on


def test_an_acknowledgement_once_torque_is_off_returns_to_idle() -> None:
    r = run([(0.0, "start"), (6.0, "estop"), (9.5, "acknowledge")], max_periods=10_500,
            exit_when_latched=False)
    s = r.samples
    assert "acknowledge" not in dict(r.outcome.refusals)
    assert r.outcome.state is SessionState.IDLE
    assert r.outcome.fault is Fault.NONE and r.outcome.message == ""
    assert r.loop.stop_phase == 0 and r.loop.sup.bridge_errors == 0
    off = np.flatnonzero(s["stop_phase"] == STOP_OFF)
    assert off.size and s["t"][off[0]] < 9.5
    assert np.all(s["torque_on"][s["t"] >= 9.5] == 0)
    assert math.isfinite(float(s["q"][-1, 0]))


def test_the_real_time_runtime_refuses_an_acknowledgement_during_the_hold() -> None:
    """The same case through the loop in its own process, at real time."""
    cfg = RuntimeConfig(session=SessionConfig(duration=6.0, lead_in=1.0, lead_out=1.0),
                        loop=LoopConfig(exit_when_latched=True))
    chunks: list[np.ndarray] = []
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("start")
        deadline = time.monotonic() + 60
        while sp.state is not SessionState.RUNNING and time.monotonic() < deadline:
            sp.heartbeat()
            chunks.append(sp.drain())
            time.sleep(0.01)
        sp.send("estop")
        while sp.state is not SessionState.ESTOPPED and time.monotonic() < deadline:
            chunks.append(sp.drain())
            time.sleep(0.002)
        time.sleep(0.05)
        sp.send("acknowledge")
        result = sp.wait(timeout=60, on_samples=chunks.append)
    assert result is not None
    assert result["state"] == "estopped", result
    assert any(c == "acknowledge" and "torque is off" in why for c, why in result["refusals"])
    s = np.concatenate(chunks)
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(s["stop_phase"].tolist())
    assert not np.any((s["state"] == SessionState.IDLE.code) & (s["torque_on"] == 1))
    assert s["torque_on"][-1] == 0


# ------------------------------------------------------------------ the hold and its release
def _hold_law_torque(r: Run, k: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """What the hold law must have commanded at samples ``k`` (recomputed independently)."""
    s, loop = r.samples, r.loop
    sc = loop.cfg.stop
    out = np.zeros((k.size, 2))
    for i, kk in enumerate(k):
        q, qd = s["q"][kk], s["qd"][kk]
        g = gravity_entries(float(q[0]), float(q[1]), loop.c_nominal)
        for j in range(2):
            out[i, j] = (scale[i] * (g[j] + sc.hold_stiffness[j] * (loop.hold_pose[j] - q[j]))
                         - sc.hold_damping[j] * qd[j])
    return out


def test_the_release_ramps_the_hold_law_down_with_gravity_compensation_of_the_right_sign(
) -> None:
    r = run([(0.0, "start"), (6.0, "estop")])
    s, loop = r.samples, r.loop
    sc = loop.cfg.stop
    hold = np.flatnonzero(s["stop_phase"] == STOP_HOLD)
    rel = np.flatnonzero(s["stop_phase"] == STOP_RELEASE)
    assert hold.size and rel.size and rel[0] == hold[-1] + 1
    # Hold: the full hold law (scale 1) from its first period.
    np.testing.assert_allclose(s["tau_cmd"][hold], _hold_law_torque(r, hold, np.ones(hold.size)),
                               atol=1e-9)
    # Release: the same law with the gravity and spring part scaled 1 → 0 over release_time
    # (not dropped at its start, not inverted).
    scale = np.clip(1.0 - (s["t"][rel] - loop.release_t0) / sc.release_time, 0.0, 1.0)
    assert scale[0] == 1.0 and np.all(np.diff(scale) < 0)
    np.testing.assert_allclose(s["tau_cmd"][rel], _hold_law_torque(r, rel, scale), atol=1e-9)
    # The seated shank's gravity pulls it into flexion: the knee's compensation pushes the
    # other way, and it fades during the release.

    q0 = s["q"][rel[0]]
    g_knee = gravity_entries(float(q0[0]), float(q0[1]), loop.c_nominal)[0]
    assert abs(g_knee) > 1.0
    assert np.sign(s["tau"][rel[0], 0]) == np.sign(g_knee)
    # While the torque ramps, the leg is lowered, not dropped: for the first 50 ms no joint
    # moves more than the still band (dropped hold law: the foot falls ~50 mrad in that
    # time), and the torque decays. (Over the whole ramp the seated leg is lowered by
    # 15-60°: a release ending with torque off cannot keep it within the band.)
    first = rel[s["t"][rel] < loop.release_t0 + 0.05]
    assert np.abs(s["q"][first] - s["q"][rel[0]]).max() <= sc.still_band
    knee = np.abs(s["tau"][rel, 0])
    assert knee[-1] < 0.2 * knee[0]
    # Then torque is off, with the last command sent being the damping alone.
    assert s["torque_on"][rel[-1] + 1] == 0


def test_the_period_a_protective_stop_latches_in_sends_the_hold_torque() -> None:

    r = run(faults=(FaultInjection("spasm", 8.0, duration=0.3, magnitude=12.0, joint=0),))
    s = r.samples
    k = int(np.argmax(s["fault"] != 0))
    assert s["stop_phase"][k] == STOP_HOLD and s["torque_on"][k] == 1
    # The command recorded in that very period is the hold law's, and what went out is it
    # shaped from the torque sent the period before.
    np.testing.assert_allclose(s["tau_cmd"][k], _hold_law_torque(r, np.array([k]),
                                                                 np.ones(1))[0], atol=1e-9)
    lim = r.loop.parts.limits
    sent = shape_torque(lim, tuple(s["q"][k]), tuple(s["qd"][k]), tuple(s["tau_cmd"][k]),
                        tuple(s["tau"][k - 1]), DT)
    np.testing.assert_array_equal(s["tau"][k], sent)


def test_a_hold_that_brakes_but_never_gets_still_releases_at_its_timeout() -> None:

    r = run(faults=(FaultInjection("estop_button", 8.0),
                    FaultInjection("tremor", 8.0, magnitude=1.5)))
    s = r.samples
    sc = r.loop.cfg.stop
    assert r.outcome.state is SessionState.ESTOPPED
    rel = np.flatnonzero(s["stop_phase"] == STOP_RELEASE)
    start = int(np.argmax(s["fault"] != 0))
    held = s["t"][rel[0]] - s["t"][start]
    # The first period *past* the timeout (not the one at it), and not a period later.
    assert sc.hold_timeout + DT / 2 < held < sc.hold_timeout + 1.5 * DT
    assert STOP_OFF in set(s["stop_phase"].tolist())
    assert not r.bridge.torque_on


def test_an_estop_near_full_extension_completes_its_controlled_stop() -> None:
    """The knee held inside its braking zone moves a little (±0.2°) and the estimated foot
    speed flickers past 1 rad/s; braking is judged on positions, so the stop is not cut."""
    r = run([(0.0, "start"), (10.0, "estop")])
    phases = set(r.samples["stop_phase"].tolist())
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= phases
    assert "failed" not in r.outcome.message


# ------------------------------------------------------------------ overlapping stops
def test_a_sensor_fault_during_an_estop_hold_cuts_torque_and_the_estop_stays_latched() -> None:

    r = run([(0.0, "start"), (6.0, "estop")], faults=(FaultInjection("nan", 6.2),))
    s = r.samples
    assert r.outcome.state is SessionState.ESTOPPED
    assert r.outcome.fault is Fault.ESTOP_COMMAND
    assert "non-finite" in r.outcome.message and "torque cut" in r.outcome.message
    nan_k = int(np.argmax(s["t"] >= 6.2))
    assert s["stop_phase"][nan_k] == STOP_CUT and s["torque_on"][nan_k] == 0
    assert s["stop_phase"][nan_k - 1] == STOP_HOLD
    assert np.all(s["fault"][s["t"] > 6.01] == Fault.ESTOP_COMMAND)


def test_an_estop_during_a_faults_hold_keeps_the_stop_going_unchanged() -> None:

    spasm = FaultInjection("spasm", 8.0, duration=0.3, magnitude=12.0, joint=0)
    ref = run(faults=(spasm,))
    first = float(ref.samples["t"][int(np.argmax(ref.samples["fault"] != 0))])
    r = run([(0.0, "start"), (first + 0.3, "estop")], faults=(spasm,))
    s = r.samples
    assert r.outcome.state is SessionState.ESTOPPED
    assert r.outcome.fault is ref.outcome.fault  # the first fault stays latched
    # ... and so does its message: the e-stop is named after it, not instead of it.
    assert r.outcome.message.startswith(ref.outcome.message), r.outcome.message
    assert r.outcome.message.endswith("then emergency stop commanded"), r.outcome.message
    np.testing.assert_array_equal(r.loop.hold_pose, ref.loop.hold_pose)
    # The same stop, period for period: the e-stop changed the state shown, nothing else.
    n = min(s.size, ref.samples.size)
    np.testing.assert_array_equal(s["stop_phase"][:n], ref.samples["stop_phase"][:n])
    np.testing.assert_array_equal(s["tau"][:n], ref.samples["tau"][:n])
    code, _ = r.flight.read()
    assert code == int(ref.outcome.fault)


def test_a_lost_host_during_a_stop_lets_the_stop_finish_then_exits() -> None:
    r = run([(0.0, "start"), (6.0, "estop")], closed_at=6.1, exit_when_latched=False)
    s = r.samples
    assert r.outcome.state is SessionState.ESTOPPED
    assert r.outcome.fault is Fault.ESTOP_COMMAND
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(s["stop_phase"].tolist())
    assert r.loop.done and not r.bridge.torque_on


# ------------------------------------------------------------------ recorder, frozen encoder
def test_the_flight_recorder_holds_the_sample_that_tripped_the_fault() -> None:

    r = run(faults=(FaultInjection("nan", 8.0),))
    s = r.samples
    k = int(np.argmax(s["fault"] != 0))
    code, flight = r.flight.read()
    assert code == Fault.SENSOR_NAN
    assert flight["period"][-1] == s["period"][k]
    assert flight["fault"][-1] == Fault.SENSOR_NAN and np.isnan(flight["q"][-1]).all()
    assert flight["fault"][-2] == 0


def test_an_encoder_frozen_at_peak_speed_is_cut_within_50_ms_before_the_rom_end() -> None:

    peak = peak_speed_toward_rom_end(session())
    f = run_fault(FaultInjection("encoder_freeze", peak), session(), label="frozen")
    row = f.row()
    assert row["latched"] == "sensor_stuck" and row["stop_category"] == "0"
    assert 0.0 < row["detected_after_s"] <= 0.05
    assert row["torque_off_after_s"] == row["detected_after_s"]
    assert row["within_braking_margin"]
    assert STOP_CUT in set(f.samples["stop_phase"].tolist())


def test_a_session_whose_readings_rest_unchanged_is_not_a_fault() -> None:
    # Started, e-stopped, acknowledged and left resting (the foot on its stop, counts not
    # changing), then started again from there: no frozen-reading fault anywhere.
    r = run([(0.0, "start"), (4.0, "estop"), (9.0, "acknowledge"), (9.5, "start")],
            max_periods=12_000, exit_when_latched=False)
    assert r.outcome.fault is not Fault.SENSOR_STUCK
    assert Fault.SENSOR_STUCK not in set(r.samples["fault"].tolist())


def test_the_loop_never_drives_harder_than_its_bridge_declares() -> None:

    parts, plan = build_parts(RuntimeConfig(session=session(), pace="fast"))
    assert parts.limits.torque_limit == (20.0, 5.6)
    limits = safety_limits(plan, LimitOverrides(), bridge_torque_limits=(12.0, 8.0))
    assert limits.torque_limit == (12.0, 5.6)
    lp = plan.legs[0]
    clock = ManualClock()
    weak = SimulatorBridge(lp.plant.to_array(), lp.x0, plan.device.joint_names, (12.0, 3.0),
                           clock)
    loop = ControlLoop(parts, weak, clock, LoopConfig(pace="fast"), SampleRing(10),
                       LatestSample(), StatusBlock(), FlightRecorder(10), QueueCommands())
    assert loop.parts.limits.torque_limit == (12.0, 3.0)


def test_an_acknowledgement_during_the_release_is_refused_too() -> None:
    r = run([(0.0, "start"), (6.0, "estop"), (6.9, "acknowledge")], max_periods=15_000)
    s = r.samples
    k = int(np.argmax(s["t"] >= 6.9))
    assert s["stop_phase"][k] == STOP_RELEASE
    reasons = dict(r.outcome.refusals)
    assert "releasing" in reasons["acknowledge"] and "torque is off" in reasons["acknowledge"]
    assert r.outcome.state is SessionState.ESTOPPED


def test_a_release_of_zero_time_switches_torque_off_at_once() -> None:
    from exocore.runtime.loop import StopConfig

    stop = StopConfig(release_time=0.0)
    r = run([(0.0, "start"), (6.0, "estop")], loop=LoopConfig(pace="fast", stop=stop,
                                                              exit_when_latched=True))
    s = r.samples
    rel = np.flatnonzero(s["stop_phase"] == STOP_RELEASE)
    off = np.flatnonzero(s["stop_phase"] == STOP_OFF)
    # One period marked releasing; the next runs the release law at scale 0 (the damping
    # alone, no division by the zero time) and switches torque off.
    assert rel.size == 1 and off[0] == rel[0] + 1
    sc = r.loop.cfg.stop
    np.testing.assert_allclose(s["tau_cmd"][off[0]], -np.array(sc.hold_damping) *
                               s["qd"][off[0]], atol=1e-12)
    assert s["torque_on"][off[0]] == 0
    assert not r.bridge.torque_on


def test_a_second_estop_after_an_acknowledgement_is_stamped_from_its_own_command() -> None:
    """Decision (loop._note_estop): the e-stop stamps describe the latest e-stop. Before,
    SEEN was rewritten by the second e-stop while HELD and OFF kept the first one's, so the
    second e-stop's torque-off read as earlier than its command."""
    from exocore.runtime.channels import ESTOP_HELD, ESTOP_OFF, ESTOP_SEEN

    r = run([(0.0, "start"), (3.0, "estop"), (7.0, "acknowledge"), (7.5, "start"),
             (10.5, "estop")], max_periods=16_000, exit_when_latched=False)
    assert r.outcome.state is SessionState.ESTOPPED
    seen, held, off = (int(r.status[i]) for i in (ESTOP_SEEN, ESTOP_HELD, ESTOP_OFF))
    assert abs(seen - 10_500) <= 2, seen
    assert seen <= held <= seen + 2, (seen, held)  # the hold went out within two periods
    assert off > held, (held, off)
    s = r.samples
    assert s["torque_on"][off] == 0 and s["torque_on"][off - 1] == 1
