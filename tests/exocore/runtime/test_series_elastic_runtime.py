"""Paper 001's hip–knee exoskeleton on series elastic joints through the runtime's simulator
bridge: the motors behind their springs, each joint's two encoders (motor side and link
side), the spring's deflection as its torque sensor; the same session runs simulated as on
the emulated rig and on hardware."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.bridges.simulated import SensorFault, SimulatorBridge
from exocore.bridges.simulated_kernel import pack_state, state_views
from exocore.models.sea import PAPER_STIFFNESS, SeaParams
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts, make_bridges
from exocore.runtime.states import Fault, SessionState
from tests.support.runtime import run, session

# antsmc: paper 001's controller, the console's default for gait.
GAIT_SEA = {"routine": "gait", "plant": "sea", "controller": "antsmc", "lead_in": 2.0,
            "lead_out": 2.0}


@pytest.mark.parametrize("legs", ["right", "both"])
def test_a_gait_session_on_series_elastic_joints_finishes_and_tracks(legs: str) -> None:
    r = run(session=session(duration=16.0, legs=legs, **GAIT_SEA))
    assert r.outcome.state is SessionState.FINISHED, r.outcome.message
    s = r.samples
    routine = (s["t"] > 3.0) & (s["state"] == 2)
    err = np.degrees(s["q"][routine] - s["q_ref"][routine])
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    # The springs' lag costs tracking against the rigid leg's 0.47° / 0.34° (antsmc), as
    # paper 001 §6.2 describes; the link still follows within a degree.
    assert rms.max() < 1.0, rms
    # The link moved through the gait (not held by a fault or a stop).
    assert np.ptp(np.degrees(s["q"][routine][:, 1])) > 20.0


def test_the_torque_read_is_the_springs_from_the_two_encoders() -> None:
    r = run(session=session(duration=6.0, **GAIT_SEA))
    bridge = r.bridge
    assert isinstance(bridge, SimulatorBridge)
    assert all(math.isfinite(t) for t in bridge.capabilities.redundancy_tolerance)
    last = r.samples[-1]
    x = bridge.plant_state
    spring = np.asarray(PAPER_STIFFNESS) * (x[4:6] - x[0:2])  # [N·m] the true spring torque
    # Both encoders' counts and noise: a 12-bit link count is 1.5 mrad, ≈ 2.6 N·m at the knee.
    count = 2 * math.pi / 2 ** 12
    bound = np.asarray(PAPER_STIFFNESS) * (count + 6 * 2e-4 * 2)
    assert np.all(np.abs(last["tau_meas"] - spring) <= bound), (last["tau_meas"], spring)
    # During the routine the spring carries what the motor is sent, lagging it: the two are
    # close on average but not equal.
    s = r.samples[(r.samples["t"] > 3.0) & (r.samples["state"] == 2)]
    gap = s["tau_meas"][:, 0] - s["tau"][:, 0]
    assert abs(float(np.mean(gap))) < 1.5
    assert float(np.std(gap)) > 0.1


def test_the_springs_tolerance_is_their_deflection_at_the_actuators_peak_torque() -> None:
    cfg = RuntimeConfig(session=session(duration=4.0, **GAIT_SEA))
    _, plan = build_leg_parts(cfg)
    from exocore.clock import ManualClock

    bridge = make_bridges(cfg, plan, ManualClock())[0]
    tol = bridge.capabilities.redundancy_tolerance
    accuracy = 0.005  # [rad] SimulatorBridgeConfig.redundant_accuracy's default
    expected = [28.0 / k + accuracy for k in PAPER_STIFFNESS]  # FHA-14C-100 peak 28 N·m
    assert tol == pytest.approx(expected)


def _true_travel_until_caught(monkeypatch: pytest.MonkeyPatch, freeze: SensorFault
                              ) -> tuple[float, float, float]:
    """(seconds from the onset to the fault, [rad] the frozen joint's true travel until
    then, [rad] its tolerance) of a default SEA gait session with ``freeze``."""
    true: list[tuple[float, float, float]] = []
    read = SimulatorBridge.read

    def observed(self: SimulatorBridge):  # type: ignore[no-untyped-def]
        reading = read(self)
        x = self.plant_state
        true.append((self.plant_time, float(x[0]), float(x[1])))
        return reading

    monkeypatch.setattr(SimulatorBridge, "read", observed)
    r = run(session=session(duration=16.0, **GAIT_SEA), sim={"sensor_faults": (freeze,)})
    # The two encoders parting, or — for the link encoder, the reading the controller
    # sees — its readings staying identical while the reference moves (stuck_time).
    caught_by = {Fault.SENSOR_DISAGREE} if freeze.sensor == "motor" \
        else {Fault.SENSOR_DISAGREE, Fault.SENSOR_STUCK}
    assert r.outcome.fault in caught_by, r.outcome.message
    s = r.samples
    caught = float(s["t"][np.nonzero(s["fault"] != 0)[0][0]])
    t = np.array(true)
    during = (t[:, 0] >= freeze.start) & (t[:, 0] <= caught)
    q = t[during, 1 + freeze.joint]
    tolerance = r.bridge.capabilities.redundancy_tolerance[freeze.joint]
    return caught - freeze.start, float(np.abs(q - q[0]).max()), tolerance


@pytest.mark.parametrize("sensor", ["link", "motor"])
@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("onset", [2.5, 4.0, 6.3, 12.0])
def test_a_frozen_encoder_on_a_spring_is_caught_within_the_springs_travel(
        monkeypatch: pytest.MonkeyPatch, sensor: str, joint: int, onset: float) -> None:
    # Whichever of the two encoders freezes, in the lead-in's slow end (2.5 s), early in
    # the routine or in mid-swing, the other one leaves it: the check bounds the joint's
    # travel, not the time (a slow phase takes longer to travel as far). Measured with
    # antsmc: link 1.0–2.8°, motor 1.2–3.2°, within 0.06–3.6 s.
    freeze = SensorFault(sensor=sensor, kind="freeze", start=onset, joint=joint)  # type: ignore[arg-type]
    after, travel, tolerance = _true_travel_until_caught(monkeypatch, freeze)
    assert after > 0.0
    assert travel <= tolerance + math.radians(0.5), (math.degrees(travel),
                                                     math.degrees(tolerance))
    assert math.degrees(travel) <= 5.0


def test_a_gait_session_on_springs_without_a_fault_is_not_judged_frozen_by_the_rigid_model(
        ) -> None:
    # The controllers reverse the motors every cycle, and the motors' inertia winds the
    # springs past the command (peak spring torque 20 N·m at 18 N·m sent): the rigid
    # model's frozen-reading watch, told the torque sent, called a moving knee frozen.
    for controller in ("antsmc", "hybrid", "smc"):
        kw = {**GAIT_SEA, "controller": controller}
        r = run(session=session(duration=20.0, **kw))
        assert r.outcome.state is SessionState.FINISHED, (controller, r.outcome.message)


def test_a_series_elastic_plants_hard_stops_and_spasms_act_on_its_link() -> None:
    # Unpowered, the motor floats with the link: a stop that pushed the motor instead would
    # leave the spring wound by the link's weight.
    s = pack_state(np.zeros(8), 1e-3, 0.0, ((-0.1, -0.1), (0.1, 0.1)), np.zeros(3), (),
                   motor_side=True)
    views = state_views(s)
    assert views.x.size == 8
    cfg = RuntimeConfig(session=session(duration=4.0, **GAIT_SEA))
    _, plan = build_leg_parts(cfg)
    from exocore.clock import ManualClock

    clock = ManualClock()
    bridge = make_bridges(cfg, plan, clock)[0]
    bridge.open()  # settles unpowered on its stops
    x = bridge.plant_state
    assert np.all(np.abs(x[2:4]) < 1e-2)  # at rest
    deflection_torque = np.asarray(SeaParams().stiffness) * (x[4:6] - x[0:2])
    assert np.all(np.abs(deflection_torque) < 0.5), deflection_torque  # the spring unloaded
