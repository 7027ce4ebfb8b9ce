"""The emulated knee–ankle rig at the runtime level: a whole real-time ACL session in the
loop's own process (SessionProcess), the knee through python-can's SLCAN interface to the
emulated CiA 402 drive behind the emulated adapter (both in the loop process), the ankle an
emulated MX-106 on a pseudo-terminal in this process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.bridges.base import ActuatorBridge, BridgeReading
from exocore.bridges.dynamixel import Mx106Config
from exocore.bridges.dynamixel.tables import P2Table
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, KneeConfig
from exocore.clock import MonotonicClock
from exocore.emulators.mx106 import Mx106Emulator, ServoParams
from exocore.emulators.rig import RIG_PERIOD, EmulatedCia402Knee, build_emulated_rig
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
from exocore.session.plan import build_session
from tests.support.runtime import ConsoleBeats

ANKLE_REST = math.radians(35.0)  # [rad] model ankle angle the emulated servo powers up at


class _WeightedFoot(Mx106Emulator):
    """The emulated MX-106 with the foot's weight on it while its torque is on, as the
    session's model has it (``g·m2·lc2·sin(φ1 + q2 + α)`` with the knee hanging, φ1 = 0: the
    ACL routine below keeps the knee's excursion small); with torque off the foot rests on a
    footrest. The plain emulator is an unloaded servo, against which a controller's gravity
    feed-forward drives the ankle away; this is a test's load, not the emulator's."""

    def __init__(self, weight: float, alpha: float, inertia: float) -> None:
        # the foot's inertia as the model has it and little friction (the model has none):
        # the supervisor's frozen-sensor watch predicts the ankle's motion from that model
        super().__init__(2, MonotonicClock(), params=ServoParams(inertia=inertia, damping=0.05))
        self.weight, self.alpha = weight, alpha  # [N·m], [rad]
        self.zero = self.params.initial_position - ANKLE_REST  # [rad] raw angle at q2 = 0

    def _integrate(self, dt: float) -> None:
        if self._table[P2Table.TORQUE_ENABLE] != 1:
            super()._integrate(dt)
            return
        p = self.params
        steps = max(1, math.ceil(dt / 1e-3))
        for _ in range(steps):
            q2 = self._theta - self.zero
            tau = p.torque_constant * self._applied_current() - \
                self.weight * math.sin(q2 + self.alpha)
            self._omega += (tau - p.damping * self._omega) / p.inertia * (dt / steps)
            self._theta += self._omega * (dt / steps)


def _rig_config(emu: Mx106Emulator) -> KneeAnkleHardwareConfig:
    # The ankle at 35° (its rest), at the rate a pty allows (safety factor 5); the drive's
    # heartbeat watchdog at 0.3 s, so a loaded test machine's stall is not a heartbeat loss.
    ankle = Mx106Config(port=emu.port, protocol=2, bus_watchdog=0.0, safety_factor=5.0,
                        zero_offset=emu.params.initial_position - ANKLE_REST)
    return KneeAnkleHardwareConfig(knee=KneeConfig(heartbeat_timeout=0.3), ankle=ankle)


def test_the_rig_declares_the_knee_drives_rate_and_its_sensors() -> None:
    with Mx106Emulator(2, MonotonicClock()) as emu:
        bridge = build_emulated_rig(_rig_config(emu), MonotonicClock())
        try:
            caps = bridge.capabilities
            assert caps.joints == ("knee", "ankle")
            assert caps.period == RIG_PERIOD  # slower than the MX-106's 3.6 ms here
            assert caps.needs_homing and "velocity" in caps.sensors
            assert bridge.failsafe() is not None  # the MX-106's (the knee has none on SLCAN)
        finally:
            bridge.joints[1].close()


def test_a_real_time_acl_session_on_the_can_knee_rig_finishes_without_a_fault() -> None:
    # The controller's model is the plant's (uncertainty 0): the emulated foot's weight is
    # the model's; the knee's load is the rig's own (RIG_LOAD), which the controller rides.
    session = SessionConfig(duration=3.0, lead_in=0.5, lead_out=0.5, uncertainty=0.0)
    model = build_session(session).legs[0].plant
    foot = model.I2 + model.m2 * model.lc2 ** 2  # [kg·m²] about the ankle
    with _WeightedFoot(model.g * model.m2 * model.lc2, model.alpha, foot) as emu:
        # The ankle is the plain emulated servo with a test load, which may sag under the
        # foot's weight by several degrees: the tracking stop is widened to 20° for it; the
        # knee, the joint under test, is held to 5° below.
        cfg = RuntimeConfig(session=session, bridge="emulated_rig", hardware=_rig_config(emu),
                            limits=LimitOverrides(tracking_error=math.radians(20.0)),
                            loop=LoopConfig(exit_when_latched=True))
        chunks: list[np.ndarray] = []
        with SessionProcess(cfg, watchdog_timeout=0.5) as sp:
            sp.start()
            sp.send("start")
            result = sp.wait(timeout=60, on_samples=chunks.append)
        assert result is not None
        assert result["state"] == "finished", (result["fault"], result.get("message"))
        assert result["fault"] in (None, "none", ""), result
        samples = np.concatenate(chunks)
        assert samples["torque_on"].max() == 1 and samples["torque_on"][-1] == 0
        assert not emu.torque_enabled
        on = samples["torque_on"] == 1
        knee_error = np.abs(samples["q_ref"][on, 0] - samples["q"][on, 0])
        assert np.degrees(knee_error.max()) < 5.0
        # the knee moved with its reference (the first seconds of the ACL extension)
        assert np.ptp(samples["q_ref"][on, 0]) > 0.05
        assert np.ptp(samples["q"][on, 0]) > 0.5 * np.ptp(samples["q_ref"][on, 0])


def test_a_frozen_link_encoder_on_the_rigs_knee_is_caught_by_its_drives_motor_encoder(
        ) -> None:
    # The knee has two position sensors, so the model-based frozen-reading watch leaves it
    # to their comparison: the AMT203 frozen in the lead-in's rest, while the drive's own
    # encoder follows the knee the controller drives blind. Caught once the two part by the
    # tolerance — at the rig's 100 Hz 75.7 mrad (4.3°), most of it the sampling skew at the
    # drive's top speed — with the knee's true travel no more than that.
    session = SessionConfig(duration=3.0, lead_in=1.0, lead_out=0.5, uncertainty=0.0)
    model = build_session(session).legs[0].plant
    foot = model.I2 + model.m2 * model.lc2 ** 2
    with _WeightedFoot(model.g * model.m2 * model.lc2, model.alpha, foot) as emu:
        cfg = RuntimeConfig(session=session, bridge="emulated_rig", hardware=_rig_config(emu),
                            # a loaded test machine delays a period by tens of ms now and
                            # then: the emulators are Python threads in this, the loop's,
                            # process (the session-process test above runs without room)
                            limits=LimitOverrides(tracking_error=math.radians(20.0),
                                                  stall_time=0.5, overrun_budget=50),
                            loop=LoopConfig(exit_when_latched=True))
        parts, plan = build_leg_parts(cfg)
        clock = MonotonicClock()
        bridge = make_bridges(cfg, plan, clock)[0]
        assert isinstance(bridge, ActuatorBridge)
        knee = bridge.joints[0]
        assert isinstance(knee, EmulatedCia402Knee)
        ring, status, flight = SampleRing(20_000), StatusBlock(), FlightRecorder(500)
        loop = make_loop(cfg, parts, (bridge,), clock, ring, LatestSample(), status, flight,
                         ConsoleBeats(clock))
        assert isinstance(loop, ControlLoop)
        # per period: (t, the knee's true angle, its link reading, its motor reading)
        seen: list[tuple[float, float, float, float]] = []
        frozen_at: list[float] = []
        read = bridge.read

        def observed() -> BridgeReading:
            t = loop.k * loop.period
            if not frozen_at and loop.torque_on and t >= 1.5:
                knee.link_encoder.freeze()
                frozen_at.append(t)
            reading = read()
            if knee.emulated.drive is not None:
                seen.append((t, knee.emulated.drive.position, float(reading.q[0]),
                             float(reading.q_redundant[0])))
            return reading

        bridge.read = observed  # type: ignore[method-assign]
        outcome = run_loop(loop)
    assert frozen_at, f"the session ended before the freeze: {outcome.fault} {outcome.message}"
    assert outcome.fault is Fault.SENSOR_DISAGREE, outcome.message
    s = ring.drain()
    caught = float(s["t"][np.nonzero(s["fault"] != 0)[0][0]])
    tolerance = bridge.capabilities.redundancy_tolerance[0]
    assert tolerance == pytest.approx(0.015 + RIG_PERIOD * 58.0 * 2 * math.pi / 60.0)  # 58 r/min
    t, q_true, link, motor = (np.array(c) for c in zip(*seen, strict=True))
    after = t >= frozen_at[0]
    # Caught at the first evidence: the first period after the freeze whose motor reading
    # (finite: a period whose TPDOs came late has none, and is not evidence) parts from
    # the frozen link reading by more than the tolerance.
    evidence = after & np.isfinite(motor) & (np.abs(motor - link) > tolerance)
    assert evidence.any()
    first = int(np.nonzero(evidence)[0][0])
    assert caught == pytest.approx(float(t[first]))
    # Until then the knee went no further than the tolerance and one period's step (the
    # motor reading that crossed it), plus the emulated link encoder's count and the homing
    # offset's (the link's count at enable).
    blind = q_true[int(np.argmax(after)): first + 1]  # the true knee, freeze to catch
    step = float(np.abs(np.diff(blind)).max())
    count = 2.0 * math.pi / 4096
    assert float(np.abs(blind - blind[0]).max()) <= tolerance + step + 2.0 * count
