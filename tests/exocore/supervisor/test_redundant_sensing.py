"""Redundant position sensing: a joint's two position sensors (the simulated knee–ankle's link
encoder and its motor-side sensor) disagreeing beyond their tolerance is ``sensor_disagree``,
a category-0 fault, within 10 ms — through the real-time loop on the simulator bridge, at the
fast pace, on the compiled steady period and on the Python path alike.

A frozen link encoder and a frozen motor encoder on the knee at four moments of the ACL
routine (the knee resting flexed, extending, holding nearly straight, returning): the fault
and the torque cut within 10 ms of the two readings first drifting apart beyond the
tolerance (a reading frozen while the joint stands still is the truth until it moves), and
the true knee never more than a few milliradians past the tolerance from the frozen value.
A healthy session with the second sensor on finishes with no fault and with the first
sensor's readings unchanged; a leg held against the drive, loading a series elastic
spring, is no fault; a slipping encoder is caught as its offset passes the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest

from exocore.bridges.base import (
    ActuatorBridge,
    ActuatorReading,
    BridgeCapabilities,
    JointActuator,
    series_elastic_tolerance,
)
from exocore.bridges.simulated import (
    FaultInjection,
    SensorFault,
    SimulatorBridge,
    SimulatorBridgeConfig,
)
from exocore.clock import ManualClock
from exocore.lifecycle import CATEGORY_0, FAULT_MESSAGES, Command, Fault
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import LoopConfig, QueueCommands, run_loop
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.session.config import SessionConfig
from exocore.supervisor import SafetyLimits, SupervisorInput, SupervisorState, supervise
from exocore.validation import ConfigError

LEAD_IN = 2.0  # [s] the routine starts 2 s into the session
#: Plant times [s] of the four moments of the ACL routine's cycle (rest 0–3 s, extension
#: 3–7 s, hold 7–12.5 s, return 12.5–17.5 s of the routine), after the lead-in.
MOMENTS = {"rest": LEAD_IN + 1.5, "extension": LEAD_IN + 5.0, "hold": LEAD_IN + 9.5,
           "return": LEAD_IN + 15.0}
KNEE = 0
BUDGET = 0.010  # [s] a disagreement is a fault, torque off, within this


@dataclass
class Run:
    samples: np.ndarray
    reads: np.ndarray  # per read: plant time, q (2), q_redundant (2), true q (2)
    latched: str
    state: str
    tolerance: tuple[float, ...]


class _Logged:
    """Logs every reading of a simulator bridge with the plant's true angles."""

    def __init__(self, bridge: SimulatorBridge) -> None:
        self.rows: list[tuple[float, ...]] = []
        self._read, self._bridge = bridge.read, bridge
        bridge.read = self  # type: ignore[method-assign]

    def __call__(self) -> Any:
        r = self._read()
        self.rows.append((self._bridge.plant_time, *r.q.tolist(), *r.q_redundant.tolist(),
                          *self._bridge.plant_state[0:2].tolist()))
        return r


def run_session(sim: SimulatorBridgeConfig, *, compiled: bool = True,
                faults: tuple[FaultInjection, ...] = ()) -> Run:
    sess = SessionConfig(routine="acl", repetitions=1, lead_in=LEAD_IN, lead_out=2.0)
    sim = replace(sim, faults=faults) if faults else sim
    cfg = RuntimeConfig(session=sess, pace="fast", simulator=sim,
                        loop=LoopConfig(pace="fast", exit_when_latched=True,
                                        compiled=compiled))
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    assert isinstance(bridges[0], SimulatorBridge)
    log = _Logged(bridges[0])
    periods = 30_000
    ring = SampleRing(periods + 16)
    flight = FlightRecorder(round(cfg.loop.flight_seconds / sess.dt), sections=1)
    commands = QueueCommands()
    commands.send(Command.START, 0.0)
    loop = make_loop(cfg, parts, bridges, clock, ring, LatestSample(), StatusBlock(), flight,
                     commands)
    outcome = run_loop(loop, max_periods=periods)
    return Run(ring.drain(), np.array(log.rows), outcome.fault.slug, outcome.state.value,
               bridges[0].capabilities.redundancy_tolerance)


def _config(**kw: Any) -> SimulatorBridgeConfig:
    return SimulatorBridgeConfig(redundant_sensor=True, **kw)


def first_disagreement(run: Run, joint: int, after: float, until: float = math.inf
                       ) -> tuple[float, float]:
    """[s] plant times of the first reading after ``after`` whose two sensors disagree on
    ``joint`` beyond the tolerance, and of the first from which they disagree in every
    reading up to ``until`` (while the frozen value and the slowly moving joint part, the
    noise takes their difference back and forth across the tolerance for a while)."""
    r = run.reads
    diff = np.abs(r[:, 1 + joint] - r[:, 3 + joint])
    window = (r[:, 0] >= after) & (r[:, 0] <= until + 1e-9)
    apart = window & ~(diff <= run.tolerance[joint])
    hit = np.flatnonzero(apart)
    assert hit.size, "the two sensors never disagreed"
    agreeing = np.flatnonzero(window & ~apart)
    later = agreeing[agreeing > hit[0]]
    sustained = int(later[-1]) + 1 if later.size else int(hit[0])
    return float(r[hit[0], 0]), float(r[sustained, 0])


def fault_and_cut(run: Run) -> tuple[float, float]:
    """[s] session times of the first sample with a fault latched, and of torque off."""
    s = run.samples
    faulted = np.flatnonzero(s["fault"] != 0)
    assert faulted.size, "no fault latched"
    k = int(faulted[0])
    off = np.flatnonzero(s["torque_on"][k:] == 0)
    assert off.size, "torque never went off"
    return float(s["t"][k]), float(s["t"][k + int(off[0])])


# ------------------------------------------------------------------ frozen sensors
@pytest.mark.parametrize("moment", list(MOMENTS))
@pytest.mark.parametrize("sensor", ["link", "motor"])
def test_a_frozen_knee_encoder_is_a_category_0_fault_within_10_ms(sensor: str,
                                                                  moment: str) -> None:
    onset = MOMENTS[moment]
    run = run_session(_config(sensor_faults=(SensorFault(sensor, "freeze", onset,  # type: ignore[arg-type]
                                                         joint=KNEE),)))
    assert (run.state, run.latched) == ("faulted", "sensor_disagree")
    assert Fault.SENSOR_DISAGREE in CATEGORY_0
    fault_at, off_at = fault_and_cut(run)
    first, apart = first_disagreement(run, KNEE, onset, fault_at)
    # Within 10 ms of the disagreement (three periods of it, in fact), torque off with it;
    # within 30 ms of its first noisy crossing of the tolerance.
    assert apart <= fault_at <= apart + BUDGET + 1e-9, (apart, fault_at)
    assert off_at <= apart + BUDGET + 1e-9, (apart, off_at)
    assert fault_at <= first + 3 * BUDGET, (first, fault_at)
    # The true knee, from the frozen value, had moved little more than the tolerance.
    r = run.reads
    frozen_col = 1 if sensor == "link" else 3
    frozen = r[r[:, 0] >= onset][0, frozen_col]
    upto = r[(r[:, 0] >= onset) & (r[:, 0] <= fault_at + 1e-9)]
    travel = float(np.max(np.abs(upto[:, 5 + KNEE] - frozen)))
    assert travel < run.tolerance[KNEE] + 0.005, travel


def test_a_slipping_motor_encoder_is_caught_as_its_offset_passes_the_tolerance() -> None:
    rate = 0.5  # [rad/s]: 5 mrad in 10 ms
    onset = MOMENTS["hold"]
    run = run_session(_config(sensor_faults=(SensorFault("motor", "slip", onset, rate=rate,
                                                         joint=1),)))
    assert run.latched == "sensor_disagree"
    fault_at, off_at = fault_and_cut(run)
    # The offset reaches the 5 mrad tolerance after 10 ms; noise and counts blur it by a
    # little; then at most 3 periods.
    assert onset + 0.004 <= fault_at <= onset + run.tolerance[1] / rate + 0.006 + BUDGET
    assert off_at == fault_at


def test_the_python_path_catches_it_in_the_same_period() -> None:
    cfg = _config(sensor_faults=(SensorFault("motor", "freeze", MOMENTS["extension"]),))
    compiled, python = run_session(cfg), run_session(cfg, compiled=False)
    assert compiled.latched == python.latched == "sensor_disagree"
    assert compiled.samples.tobytes() == python.samples.tobytes()


# ------------------------------------------------------------------ healthy sessions
def test_a_healthy_session_with_the_second_sensor_finishes_with_no_fault() -> None:
    on = run_session(_config())
    assert (on.state, on.latched) == ("finished", "none")
    r = on.reads
    diff = np.abs(r[:, 1:3] - r[:, 3:5])
    # The second sensor reads (not NaN) and its noise stays inside the tolerance.
    assert np.all(np.isfinite(r[:, 3:5]))
    assert 0.0 < float(diff.max()) < on.tolerance[0] / 2, float(diff.max())
    # The first sensor's readings, and so the whole recording, are a session's without it.
    off = run_session(SimulatorBridgeConfig())
    assert on.samples.tobytes() == off.samples.tobytes()
    assert np.all(np.isnan(off.reads[:, 3:5]))
    assert all(map(math.isnan, off.tolerance))


def test_a_leg_held_against_the_drive_loads_the_spring_and_is_no_fault() -> None:
    """A series elastic knee (300 N·m/rad) whose extension the patient resists with 15 N·m for
    a second: the drive winds up torque, the motor side runs ahead of the link by up to
    τ/k — within the tolerance τ_max/k + accuracy by construction, so no disagreement."""
    k = 300.0
    run = run_session(_config(redundant_stiffness=k),
                      faults=(FaultInjection("spasm", MOMENTS["extension"], 1.0, -15.0, KNEE),))
    assert run.latched != "sensor_disagree", run.latched
    assert run.tolerance[KNEE] == pytest.approx(20.0 / k + 0.005)
    r = run.reads
    deflection = float(np.max(np.abs(r[:, 1 + KNEE] - r[:, 3 + KNEE])))
    assert deflection > 0.5 * 15.0 / k, deflection  # the spring was loaded


def test_a_still_leg_with_a_loaded_spring_and_noisy_sensors_is_no_fault() -> None:
    """The supervisor alone: a still knee, the drive's torque ramping to its limit (the motor
    side τ/k ahead), the sensors' noise within their accuracy — 5 s, no fault; then the
    motor side 1 mrad beyond the tolerance for three periods is one."""
    rng = np.random.default_rng(7)
    k, accuracy, tau_max = 1719.0, 0.003, 20.0
    tol = series_elastic_tolerance(tau_max, k, accuracy)
    lim = SafetyLimits(rom_low=(-1.9, -0.5), rom_high=(0.0, 1.1), braking_zone=0.1,
                       max_speed=(3.0, 3.0), torque_limit=(tau_max, 5.6),
                       redundancy_tolerance=(tol, math.nan))
    s = SupervisorState()
    dt = 1e-3
    for i in range(5000):
        tau = tau_max * min(1.0, i / 2000)
        red = -1.0 + tau / k + float(rng.uniform(-accuracy, accuracy))
        _, s = supervise(lim, s, SupervisorInput(
            t=i * dt, dt=dt, q=(-1.0, 0.5), qd=(0.0, 0.0), q_ref=(-1.0, 0.5),
            qd_ref=(0.0, 0.0), tau_cmd=(tau, 0.0), q_redundant=(red, math.nan)))
        assert s.fault is Fault.NONE, i
    for i in range(3):
        assert s.fault is Fault.NONE
        _, s = supervise(lim, s, SupervisorInput(
            t=5.0 + i * dt, dt=dt, q=(-1.0, 0.5), qd=(0.0, 0.0), q_ref=(-1.0, 0.5),
            qd_ref=(0.0, 0.0), tau_cmd=(tau_max, 0.0), q_redundant=(-1.0 + tol + 1e-3, 0.0)))
    assert (s.fault, s.fault_joint) == (Fault.SENSOR_DISAGREE, 0)


_SLOW_LIMITS = SafetyLimits(rom_low=(-1.9, -0.5), rom_high=(0.0, 1.1), braking_zone=0.1,
                            max_speed=(3.0, 3.0), torque_limit=(20.0, 5.6),
                            redundancy_tolerance=(0.005, 0.005))


def _second_readings(dt: float, seconds: list[float]) -> SupervisorState:
    """The supervisor after one period per second reading of joint 1 (joint 1 at 0.5)."""
    s = SupervisorState()
    for i, red in enumerate(seconds):
        _, s = supervise(_SLOW_LIMITS, s, SupervisorInput(
            t=i * dt, dt=dt, q=(-1.0, 0.5), qd=(0.0, 0.0), q_ref=(-1.0, 0.5),
            qd_ref=(0.0, 0.0), tau_cmd=(0.0, 0.0), q_redundant=(-1.0, red)))
        if s.fault is not Fault.NONE:
            break
    return s


def test_a_slow_loop_faults_within_10_ms_on_a_disagreement() -> None:
    """At 200 Hz two periods fit in 10 ms, at 100 Hz one."""
    for dt, periods in ((0.005, 2), (0.01, 1), (0.001, 3), (0.004, 2)):
        assert _second_readings(dt, [0.52] * (periods - 1)).fault is Fault.NONE, dt
        s = _second_readings(dt, [0.52] * periods)
        assert (s.fault, s.fault_joint) == (Fault.SENSOR_DISAGREE, 1), dt
        assert periods * dt <= 0.010 + 1e-12


def test_a_missing_second_reading_is_a_lost_sensor_after_disagree_periods_at_any_rate() -> None:
    """A NaN second reading is a late frame for a period or two (a drive's TPDO that missed
    its SYNC on a 100 Hz rig: the bridge rides over it for ``max_missed`` periods), a lost
    sensor from the third in a row, at every rate."""
    periods = _SLOW_LIMITS.disagree_periods
    for dt in (0.001, 0.004, 0.005, 0.01):
        assert _second_readings(dt, [math.nan] * (periods - 1)).fault is Fault.NONE, dt
        # a late frame between fresh agreeing ones resets the run
        late = [0.5, math.nan, math.nan, 0.5, math.nan, math.nan, 0.5]
        assert _second_readings(dt, late).fault is Fault.NONE, dt
        s = _second_readings(dt, [math.nan] * periods)
        assert (s.fault, s.fault_joint) == (Fault.SENSOR_DISAGREE, 1), dt
    # a late frame then a reading that disagrees: the disagreement is evidence at once
    s = _second_readings(0.01, [math.nan, 0.52])
    assert (s.fault, s.fault_joint) == (Fault.SENSOR_DISAGREE, 1)
    assert "second one was lost" in FAULT_MESSAGES[Fault.SENSOR_DISAGREE]


# ------------------------------------------------------------------ the bridge side
class _Joint(JointActuator):
    """A joint with a second position sensor 1 mrad off its first."""

    name = "knee"

    def __init__(self, tolerance: float) -> None:
        self._tol = tolerance

    rate_hz = 1000.0  # type: ignore[assignment]
    torque_limit = 20.0  # type: ignore[assignment]
    sensors = ("position",)  # type: ignore[assignment]

    @property
    def redundancy_tolerance(self) -> float:
        return self._tol

    def open(self) -> None: ...

    def close(self) -> None: ...

    def enable_torque(self) -> None: ...

    def disable_torque(self) -> None: ...

    def read(self) -> ActuatorReading:
        return ActuatorReading(-1.0, redundant_position=-1.0 + 1e-3
                               if math.isfinite(self._tol) else math.nan)

    def command_torque(self, tau: float) -> None: ...


def test_an_actuator_bridge_reports_its_joints_second_positions_and_tolerances() -> None:
    bridge = ActuatorBridge([_Joint(0.02), _Joint(math.nan)])
    caps = bridge.capabilities
    assert caps.redundancy_tolerance[0] == 0.02 and math.isnan(caps.redundancy_tolerance[1])
    r = bridge.read()
    assert r.q_redundant[0] == -1.0 + 1e-3 and math.isnan(r.q_redundant[1])


def test_a_bridge_without_second_sensors_declares_none_and_a_bad_tolerance_is_refused() -> None:
    caps = BridgeCapabilities(joints=("knee", "ankle"), rate_hz=1000.0,
                              torque_limits=(20.0, 5.6))
    assert len(caps.redundancy_tolerance) == 2 and all(map(math.isnan,
                                                           caps.redundancy_tolerance))
    with pytest.raises(ConfigError) as err:
        BridgeCapabilities(joints=("knee", "ankle"), rate_hz=1000.0, torque_limits=(20.0, 5.6),
                           redundancy_tolerance=(0.01, -0.01))
    assert err.value.field == "redundancy_tolerance[1]"
    with pytest.raises(ConfigError) as err:
        BridgeCapabilities(joints=("knee", "ankle"), rate_hz=1000.0, torque_limits=(20.0, 5.6),
                           redundancy_tolerance=(0.01,))
    assert err.value.field == "redundancy_tolerance"
    with pytest.raises(ConfigError) as err:
        series_elastic_tolerance(20.0, 0.0, 0.003)
    assert err.value.field == "stiffness"
    assert series_elastic_tolerance(20.0, 1719.0, 0.003) == pytest.approx(20.0 / 1719.0 + 0.003)
