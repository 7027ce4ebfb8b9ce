"""The session loop on the simulator bridge, in this process on a manual clock: phases,
pause/resume, stop, e-stop (category 1), refusals and the configuration checks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from exocore.bridges.base import BridgeCapabilities
from exocore.bridges.simulated import SimulatorBridge
from exocore.clock import ManualClock
from exocore.runtime.channels import ESTOP_HELD, ESTOP_OFF, ESTOP_SEEN
from exocore.runtime.loop import (
    START_MAX_SPEED,
    START_STILL_TIME,
    STOP_HOLD,
    STOP_OFF,
    STOP_RELEASE,
    ControlLoop,
    LoopConfig,
)
from exocore.runtime.session_runtime import LimitOverrides, RuntimeConfig, build_parts
from exocore.runtime.states import STATES, Fault, SessionState
from exocore.session import Patient
from exocore.validation import ConfigError
from tests.support.runtime import run, session

DT = 1e-3


def _states(samples: np.ndarray) -> list[str]:
    codes = samples["state"]
    keep = np.r_[True, codes[1:] != codes[:-1]]
    return [STATES[c].value for c in codes[keep]]


def test_a_session_runs_through_its_phases_and_ends_with_torque_off() -> None:
    r = run()
    assert r.outcome.state is SessionState.FINISHED
    assert _states(r.samples) == ["lead_in", "running", "lead_out", "finished"]
    assert not r.bridge.torque_on
    # Lossless: one sample per period, none missing.
    assert np.all(np.diff(r.samples["period"]) == 1)
    running = r.samples["state"] == SessionState.RUNNING.code
    err = np.abs(r.samples["q_ref"] - r.samples["q"])[running]
    assert np.degrees(err).mean(axis=0).max() < 0.5
    # The supervisor left the controller's command alone nearly everywhere.
    changed = np.abs(r.samples["tau"] - r.samples["tau_cmd"])[running].max(axis=1) > 1e-12
    assert changed.mean() < 0.01


def test_pause_decelerates_the_reference_smoothly_and_resume_continues() -> None:
    r = run([(0.0, "start"), (6.0, "pause"), (8.0, "resume")])
    s = r.samples
    assert r.outcome.state is SessionState.FINISHED
    assert "paused" in _states(s)
    held = (s["t"] > 6.6) & (s["t"] < 8.0)
    assert np.all(s["state"][held] == SessionState.PAUSED.code)
    assert np.abs(s["qd_ref"][held]).max() < 1e-9  # at rest after the ramp
    assert np.ptp(s["q_ref"][held], axis=0).max() < 1e-9
    # No jump anywhere: each reference step is what its speed predicts (a jump would not be).
    predicted = 0.5 * (s["qd_ref"][1:] + s["qd_ref"][:-1]) * DT
    assert np.abs(np.diff(s["q_ref"], axis=0) - predicted).max() < 1e-6
    # Speed continuous through the ramps: no step larger than what 20 rad/s² allows.
    ramp = (s["t"] > 5.9) & (s["t"] < 8.7)
    assert np.abs(np.diff(s["qd_ref"][ramp], axis=0)).max() < 20.0 * DT


def test_stop_ramps_down_to_rest_and_ends_stopped() -> None:
    r = run([(0.0, "start"), (6.0, "stop")])
    assert r.outcome.state is SessionState.STOPPED
    assert _states(r.samples)[-2:] == ["lead_out", "stopped"]
    rest = np.array(r.loop.parts.trajectory.rest_pose)
    assert np.abs(r.samples["q"][-1] - rest).max() < math.radians(2.0)
    assert not r.bridge.torque_on


def test_estop_is_category_1_within_two_periods_then_torque_off_and_latched() -> None:
    r = run([(0.0, "start"), (6.0005, "estop")])
    s = r.samples
    assert r.outcome.state is SessionState.ESTOPPED
    sent_period = math.ceil(6.0005 / DT)
    assert r.status[ESTOP_SEEN] == sent_period
    assert r.status[ESTOP_HELD] - sent_period <= 2
    phases = s["stop_phase"][s["t"] >= 6.0]
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(phases.tolist())
    # Held: the leg is braked (slower than at the e-stop within 0.5 s) before release.
    hold = (s["t"] > 6.3) & (s["stop_phase"] == STOP_HOLD)
    assert np.abs(s["qd"][hold]).max() < 0.2
    assert r.status[ESTOP_OFF] > r.status[ESTOP_HELD]
    assert not r.bridge.torque_on
    assert np.all(s["fault"][s["t"] >= 6.001] == Fault.ESTOP_COMMAND)


def test_acknowledging_an_estop_returns_to_idle_without_moving_and_a_new_start_runs() -> None:
    r = run([(0.0, "start"), (4.0, "estop"), (9.0, "acknowledge"), (9.5, "start")],
            session=session(duration=4.0), exit_when_latched=False)
    s = r.samples
    seq = _states(s)
    assert seq[:4] == ["lead_in", "running", "estopped", "idle"]
    assert "lead_in" in seq[4:]
    idle = (s["state"] == SessionState.IDLE.code) & (s["t"] > 9.0)
    assert np.all(s["torque_on"][idle] == 0)
    assert r.outcome.state is SessionState.FINISHED


def test_illegal_commands_are_refused_with_their_reason_and_change_nothing() -> None:
    r = run([(0.0, "pause"), (0.1, "acknowledge"), (0.2, "start"), (0.3, "start")],
            session=session(duration=2.0))
    reasons = dict(r.outcome.refusals)
    assert "pause" in reasons and "acknowledge" in reasons
    assert "already" in reasons["start"]
    assert r.outcome.state is SessionState.FINISHED


def test_a_start_waits_until_the_leg_has_been_still_not_only_slow_for_a_moment() -> None:
    """An unpowered leg left at its start pose falls onto its stops (faster than
    START_MAX_SPEED for a quarter of a second here), then slows. A start while it is slow
    but had swung within START_STILL_TIME is refused, saying how fast and how long ago; a
    start once it has been still that long is taken."""
    probe = run([], sim={"settle": False}, max_periods=1000, session=session(duration=2.0))
    speed = np.abs(probe.samples["qd"]).max(axis=1)
    t = probe.samples["t"]
    last_fast = float(t[speed > START_MAX_SPEED].max())
    soon = last_fast + 0.5 * START_STILL_TIME  # [s] slow now, fast a moment ago
    assert speed[t >= soon][0] < START_MAX_SPEED
    later = last_fast + START_STILL_TIME + 0.2
    r = run([(soon, "start"), (later, "start")], sim={"settle": False},
            session=session(duration=2.0))
    reasons = [why for command, why in r.outcome.refusals if command == "start"]
    assert len(reasons) == 1 and "swung at" in reasons[0] and "s ago" in reasons[0], reasons
    s = r.samples
    started = s["t"][s["state"] == SessionState.LEAD_IN.code]
    assert started.size and started.min() >= later
    assert r.outcome.state is SessionState.FINISHED


def test_an_unhomed_device_refuses_to_start() -> None:
    r = run([(0.0, "start")], sim={"homed": False}, max_periods=500)
    assert r.outcome.state is SessionState.IDLE
    assert "homed" in dict(r.outcome.refusals)["start"]
    assert not r.bridge.torque_on


def test_a_missing_heartbeat_stops_a_real_time_session_but_not_a_fast_one() -> None:
    r = run(pace="realtime", heartbeat_every=None, max_periods=5000)
    assert r.outcome.fault is Fault.HEARTBEAT
    hb_fault = r.samples["t"][np.argmax(r.samples["fault"] != 0)]
    assert 1.0 <= hb_fault <= 1.1
    ok = run(pace="realtime", heartbeat_every=0.5, max_periods=5000)
    assert ok.outcome.fault is Fault.NONE
    fast = run(pace="fast", heartbeat_every=None, max_periods=5000)
    assert fast.outcome.fault is Fault.NONE


def test_a_lost_host_makes_the_loop_safe_and_exit() -> None:
    r = run(closed_at=5.0)
    assert r.outcome.fault is Fault.HOST_LOST
    assert r.loop.done and not r.bridge.torque_on
    assert r.samples["t"][-1] < 12.0


def test_a_full_recorder_is_a_fault_and_no_sample_before_it_is_lost() -> None:
    r = run(ring_capacity=3000)
    assert r.outcome.fault is Fault.RECORDER_OVERFLOW
    assert r.samples.size == 3000
    assert np.array_equal(r.samples["period"], np.arange(3000))
    code, flight = r.flight.read()
    assert code == Fault.RECORDER_OVERFLOW
    assert flight["period"][-1] >= 3000  # the flight recorder holds what the ring could not


def test_fast_pace_is_refused_on_hardware() -> None:
    class Hardware(SimulatorBridge):
        @property
        def capabilities(self) -> BridgeCapabilities:
            return replace(SimulatorBridge.capabilities.fget(self), simulated=False)  # type: ignore[attr-defined]

    cfg = RuntimeConfig(session=session(), pace="fast")
    parts, plan = build_parts(cfg)
    lp = plan.legs[0]
    clock = ManualClock()
    hw = Hardware(lp.plant.to_array(), lp.x0, plan.device.joint_names, (20.0, 5.6), clock)
    with pytest.raises(ConfigError) as err:
        ControlLoop(parts, hw, clock, LoopConfig(pace="fast"), None, None, None, None,  # type: ignore[arg-type]
                    None)  # type: ignore[arg-type]
    assert err.value.field == "pace"


@pytest.mark.parametrize(("kw", "field"), [
    ({"limits": LimitOverrides(torque_cap=(25.0, 5.0))}, "limits.torque_cap[0]"),
    ({"session": session(legs="both"), "bridge": "knee_ankle"}, "session.legs"),
    ({"session": session(legs="both"), "bridge": "emulated_rig"}, "session.legs"),
    ({"pace": "fast", "bridge": "emulated_rig"}, "pace"),
    ({"session": session(routine="gait", controller="antsmc"), "bridge": "emulated_rig"},
     "bridge"),
    ({"ring_seconds": 0.0}, "ring_seconds"),
])
def test_an_invalid_session_is_refused_before_it_starts(kw: dict[str, object], field: str
                                                        ) -> None:
    with pytest.raises(ConfigError) as err:
        build_parts(RuntimeConfig(**kw))  # type: ignore[arg-type]
    assert err.value.field == field
    assert str(err.value)


def test_a_gain_outside_its_range_is_refused_from_a_stored_configuration() -> None:
    doc = RuntimeConfig(session=session()).to_dict()
    doc["session"]["gains"] = {"K": [-1.0, 5000.0]}
    with pytest.raises(ConfigError) as err:
        RuntimeConfig.from_dict(doc)
    assert err.value.field == "session.gains.K[0]"


def test_a_routine_that_cannot_fit_the_patients_rom_is_refused() -> None:
    tight = Patient(rom_min=(math.radians(40), 0.1), rom_max=(math.radians(45), 0.2))
    with pytest.raises(ConfigError) as err:
        build_parts(RuntimeConfig(session=session(patient=tight)))
    assert "rom" in err.value.field


@pytest.mark.parametrize("legs", ["right", "both"])
def test_a_simulated_patient_rests_inside_their_own_rom_and_the_session_starts(legs: str
                                                                               ) -> None:
    # The demo's ACL-001: ankle ROM from 5°. On the device's hard stops alone the unpowered
    # simulated ankle fell to -2°, more than 5° outside the patient's ROM, and every start
    # was refused (fixed in exocore.runtime.session_runtime._leg_bridge).
    low = (math.radians(5.0), math.radians(5.0))
    patient = Patient(rom_min=low, rom_max=(math.radians(95.0), math.radians(60.0)))
    r = run(session=session(patient=patient, legs=legs, duration=4.0))
    assert r.outcome.refusals == (), r.outcome.refusals
    assert r.outcome.state.value == "finished" and r.outcome.fault is Fault.NONE
    for loop in getattr(r.loop, "legs", (r.loop,)):
        ends = loop.parts.limits
        first = r.samples[r.samples["leg"] == loop.leg][0]
        for j in range(2):  # at rest on the patient's ends, not the device's
            assert ends.rom_low[j] - math.radians(5.0) <= first["q"][j] \
                <= ends.rom_high[j] + math.radians(5.0), (j, math.degrees(first["q"][j]))


def test_a_patient_torque_cap_limits_every_command_sent() -> None:
    r = run(limits=LimitOverrides(torque_cap=(8.0, 1.0)), session=session(duration=6.0))
    assert np.abs(r.samples["tau"][:, 0]).max() <= 8.0 + 1e-12
    assert np.abs(r.samples["tau"][:, 1]).max() <= 1.0 + 1e-12


def test_runtime_configuration_round_trips_through_json() -> None:
    import json

    cfg = RuntimeConfig(session=session(), pace="fast",
                        limits=LimitOverrides(torque_cap=(10.0, 3.0)))
    again = RuntimeConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg


@pytest.mark.parametrize(("kw", "field"), [
    ({"user": "resist"}, "session.user"),
    ({"force_reference": "gait"}, "session.force_reference"),
])
def test_the_runtime_refuses_plants_its_simulator_bridge_does_not_model(kw: dict[str, object],
                                                                        field: str) -> None:
    with pytest.raises(ConfigError) as err:
        build_parts(RuntimeConfig(session=session(routine="gait", controller="pd", **kw)))
    assert err.value.field == field


@pytest.mark.parametrize(("stiffness", "joint"), [((20.0, 1719.0), 0), ((573.0, 1e6), 1)])
def test_springs_the_simulator_cannot_run_are_refused_before_the_loop_starts(
        stiffness: tuple[float, float], joint: int) -> None:
    from exocore.models.sea import SeaParams

    with pytest.raises(ConfigError) as err:
        build_parts(RuntimeConfig(session=session(routine="gait", plant="sea",
                                                  sea=SeaParams(stiffness=stiffness))))
    assert err.value.field == f"session.sea.stiffness[{joint}]"
    assert "N·m/rad" in str(err.value)


def test_series_elastic_joints_are_the_gait_exoskeletons_only() -> None:
    with pytest.raises(ConfigError) as err:
        build_parts(RuntimeConfig(session=session(routine="acl", plant="sea")))
    assert err.value.field == "session.plant"
    assert "gait" in str(err.value)
