"""The emulated hip–knee gait exoskeleton at the runtime level: real-time gait sessions on
the gait bridge's own code (one shared CANopen bus, four CiA 402 drives, eight AMT20s,
the springs' torque) against the emulated rig, in the loop's own process; a frozen encoder on
either side of a spring caught by the other."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.bridges.base import ActuatorBridge, BridgeReading
from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig
from exocore.clock import MonotonicClock
from exocore.emulators.gait_rig import GAIT_RIG_PERIODS
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import ControlLoop, LoopConfig, run_loop
from exocore.runtime.process import SessionProcess
from exocore.runtime.session_runtime import (
    LimitOverrides,
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.runtime.states import Fault
from exocore.session import SessionConfig
from exocore.validation import ConfigError
from tests.support.runtime import ConsoleBeats

#: an SLCAN interface name the host never opens (the rig's bus is its own); the drives'
#: heartbeat watchdog at 0.3 s, so a loaded test machine's stall is not a heartbeat loss
RIG = GaitHipKneeHardwareConfig(interface="slcan", channel="rig", heartbeat_timeout=0.3)


def _session(legs: str, duration: float | None = 4.0) -> SessionConfig:
    return SessionConfig(routine="gait", plant="sea", controller="antsmc", legs=legs,
                         duration=duration)


@pytest.mark.parametrize("legs", ["both", "right"])
def test_a_real_time_gait_session_on_the_emulated_rig_finishes_without_a_fault(legs: str
                                                                              ) -> None:
    # The default session, whole (three gait cycles, the amplitude ramped up: 22 s): a
    # slow bridge's error grows with the amplitude, and a 4 s session never reached it.
    cfg = RuntimeConfig(session=_session(legs, duration=None), bridge="emulated_gait_rig",
                        gait_hardware=RIG, loop=LoopConfig(exit_when_latched=True))
    chunks: list[np.ndarray] = []
    with SessionProcess(cfg, watchdog_timeout=0.5) as sp:
        sp.start()
        sp.send("start")
        result = sp.wait(timeout=120, on_samples=chunks.append)
    assert result is not None
    assert result["state"] == "finished", (result["fault"], result.get("message"))
    assert result["fault"] in (None, "none", ""), result
    samples = np.concatenate(chunks)
    assert set(np.unique(samples["leg"]).tolist()) == ({0, 1} if legs == "both" else {1})
    on = samples["torque_on"] == 1
    assert on.any() and samples["torque_on"][-1] == 0
    # the loop ran at the bus's rate: both legs' drives and encoders at 1 Mbit/s, or the
    # rig's floor for its legs
    period = float(np.median(np.diff(np.unique(samples["t"]))))
    run = ("left", "right") if legs == "both" else (legs,)
    expected = max(RIG.loop_period(run), GAIT_RIG_PERIODS[len(run)])
    assert period == pytest.approx(expected, rel=1e-6)
    error = np.abs(samples["q_ref"][on] - samples["q"][on])
    assert np.degrees(error.max()) < 8.0, np.degrees(error.max(axis=0))
    # the hips and knees moved with their references
    ref = np.ptp(samples["q_ref"][on], axis=0)
    assert (ref > 0.1).all() and (np.ptp(samples["q"][on], axis=0) > 0.8 * ref).all()
    # the torque read is the springs': finite in every period
    assert np.isfinite(samples["tau_meas"][on]).all()


def test_the_gait_rig_is_refused_the_rigid_plant_the_acl_routine_and_the_fast_pace() -> None:
    for change, field in (({"session": SessionConfig(routine="gait", controller="antsmc")},
                           "session.plant"),
                          ({"session": SessionConfig()}, "bridge"),
                          ({"pace": "fast"}, "pace")):
        for bridge in ("emulated_gait_rig", "gait_hip_knee"):
            kwargs = {"session": _session("both"), "bridge": bridge} | change
            with pytest.raises(ConfigError) as err:
                build_leg_parts(RuntimeConfig(**kwargs))  # type: ignore[arg-type]
            assert err.value.field == field, err.value
    # both legs, either leg: the gait exoskeleton is bilateral; the knee–ankle device is not
    for legs in ("both", "left", "right"):
        build_leg_parts(RuntimeConfig(session=_session(legs), bridge="emulated_gait_rig"))
    with pytest.raises(ConfigError) as err:
        build_leg_parts(RuntimeConfig(session=SessionConfig(legs="both"),
                                      bridge="emulated_rig"))
    assert err.value.field == "session.legs"


#: [s] session time of the freezes: the lead-in's end, swing, the reversal, stance
FREEZE_AT = (1.2, 2.3, 3.0, 3.8)


@pytest.mark.parametrize("side", ["link", "motor"])
@pytest.mark.parametrize("at", FREEZE_AT)
def test_a_frozen_encoder_on_either_side_of_a_spring_is_caught_by_the_other(
        side: str, at: float) -> None:
    # The knee of the left leg; the other side's encoder follows the joint the controller
    # drives on. Caught once the two part by the tolerance (the spring's winding at the
    # actuator's peak torque plus both encoders' accuracy, 26 mrad at the knee): at a slow
    # moment of the gait that can take a while, but the shaft has not gone further than
    # the tolerance from its frozen reading until then.
    cfg = RuntimeConfig(session=_session("left", duration=at + 1.0), bridge="emulated_gait_rig",
                        gait_hardware=RIG, loop=LoopConfig(exit_when_latched=True),
                        # the emulators are threads of this, the loop's, process, with the
                        # test's own work besides (the session-process tests run without room)
                        limits=LimitOverrides(stall_time=0.5, overrun_budget=50))
    parts, plan = build_leg_parts(cfg)
    clock = MonotonicClock()
    (bridge,) = make_bridges(cfg, plan, clock)
    assert isinstance(bridge, ActuatorBridge)
    rig = bridge.rig  # type: ignore[attr-defined]
    encoder = rig.encoder("left", "knee", side)
    plant = rig.plants["left"]
    shaft = (lambda: plant.link(1)) if side == "link" else (lambda: plant.motor(1))
    ring, status, flight = SampleRing(20_000), StatusBlock(), FlightRecorder(500)
    loop = make_loop(cfg, parts, (bridge,), clock, ring, LatestSample(), status, flight,
                     ConsoleBeats(clock))
    assert isinstance(loop, ControlLoop)
    seen: list[tuple[float, float]] = []  # (t, the frozen encoder's true shaft)
    frozen_at: list[float] = []
    read = bridge.read

    def observed() -> BridgeReading:
        t = loop.k * loop.period
        if not frozen_at and loop.torque_on and t >= at:
            encoder.freeze()
            frozen_at.append(t)
        reading = read()
        seen.append((t, shaft()))
        return reading

    bridge.read = observed  # type: ignore[method-assign]
    outcome = run_loop(loop)
    assert frozen_at, f"the session ended before the freeze: {outcome.fault} {outcome.message}"
    if side == "motor":
        # The drive's own motor encoder reads the same shaft: caught once the motor has
        # turned past the shaft tolerance (15 mrad and the skew), a category-0 cut.
        assert outcome.fault is Fault.BRIDGE, (outcome.fault, outcome.message)
        assert "motor-side encoder" in outcome.message, outcome.message
    else:
        assert outcome.fault in (Fault.SENSOR_DISAGREE, Fault.NONE), outcome.message
    s = ring.drain()
    faulted = np.nonzero(s["fault"] != 0)[0]
    caught = float(s["t"][faulted[0]]) if faulted.size else math.inf
    t, q = (np.array(c) for c in zip(*seen, strict=True))
    blind = q[(t >= frozen_at[0]) & (t <= caught)]
    step = float(np.abs(np.diff(q)).max())  # [rad] the most the shaft turned in a period
    period = bridge.capabilities.period
    # link: across the spring; motor: against the drive's encoder on the same shaft, at the
    # fastest the shaft turned and a whole period's skew
    tolerance = (bridge.capabilities.redundancy_tolerance[1] if side == "link"
                 else bridge.joints[1].shaft_tolerance(  # type: ignore[attr-defined]
                     step / period, period))
    count = 2.0 * math.pi / 4096
    travel = float(np.abs(blind - blind[0]).max())
    print(f"frozen {side} encoder at {frozen_at[0]:.3f} s: "
          + (f"caught after {1e3 * (caught - frozen_at[0]):.0f} ms" if faulted.size
             else f"not caught in {t[-1] - frozen_at[0]:.2f} s")
          + f", shaft travel {math.degrees(travel):.2f}° (tolerance "
          f"{math.degrees(tolerance):.2f}°)")
    # The frozen reading's shaft never goes further from it than the tolerance, plus the
    # period in which the other encoder's reading crossed it: caught then, or, if it never
    # went that far, there was nothing yet to catch.
    assert travel <= tolerance + step + 2.0 * count
    if side == "motor":
        assert faulted.size, "a frozen motor-side encoder must be caught at any moment"
    if not faulted.size:
        assert travel <= tolerance + 2.0 * count
