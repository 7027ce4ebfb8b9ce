"""From a serialisable runtime configuration to a loop that can be put on a patient.

:class:`RuntimeConfig` = the session (patient model, routine, controller — the same
:class:`~exocore.session.SessionConfig` the simulator takes) + the bridge + the limits +
the pace. :func:`build_parts` resolves and checks it *before* anything moves: a routine that
cannot be fitted into the effective ROM, a gain outside its range, a torque cap above the
actuator's, ``fast`` on hardware, both legs on the one-leg knee–ankle device — each is refused
with the field and the limit named.

A bilateral session (``legs = "both"``, the simulator bridge) runs one
:class:`~exocore.runtime.loop.ControlLoop` per leg, each on its own simulated leg with its
own limits, stepped together by one :class:`~exocore.runtime.bilateral.BilateralLoop`
(:func:`make_loop`; why one loop: see that module).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal, get_args

import numpy as np

from exocore.bridges.base import Bridge
from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig, build_gait_hip_knee_bridges
from exocore.bridges.harmonic_drive import FHA_14C_100
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, build_knee_ankle_bridge
from exocore.bridges.simulated import SimulatorBridge, SimulatorBridgeConfig
from exocore.clock import Clock
from exocore.config import (
    Document,
    Section,
    check_fields,
    param,
)
from exocore.models.sea import SeaParams
from exocore.runtime.bilateral import BilateralLoop
from exocore.runtime.channels import (
    FlightRecorder,
    LatestSample,
    MessageSlot,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.loop import (
    CommandSource,
    ControlLoop,
    LoopConfig,
    LoopParts,
    Pace,
    QueueCommands,
    StopSource,
)
from exocore.runtime.samples import LEG_CODES
from exocore.session.config import SessionConfig
from exocore.session.plan import SessionPlan, build_session
from exocore.supervisor import SafetyLimits
from exocore.validation import ConfigError, check_range

#: The bridge kinds: the simulated leg; the knee–ankle hardware; the emulated knee–ankle rig
#: (the hardware bridge's protocols with an emulated knee, the MX-106 on ``hardware.ankle``);
#: the hip–knee gait exoskeleton's hardware; its emulated rig (the hardware bridge's code
#: with emulated drives and encoders).
BridgeKind = Literal["simulator", "knee_ankle", "emulated_rig", "gait_hip_knee",
                     "emulated_gait_rig"]
BRIDGE_KINDS: tuple[str, ...] = get_args(BridgeKind)
#: The kinds that drive the knee–ankle device (one leg, the ACL routine, real time).
KNEE_ANKLE_BRIDGES = ("knee_ankle", "emulated_rig")
#: The kinds that drive the hip–knee gait exoskeleton (either leg or both, the gait routine
#: on paper 001's series elastic joints, real time).
GAIT_BRIDGES = ("gait_hip_knee", "emulated_gait_rig")
#: The kinds whose plant is the session's model, run in the loop process.
MODEL_PLANT_BRIDGES = ("simulator", "emulated_gait_rig")


@dataclass(frozen=True, slots=True)
class LimitOverrides(Section):
    """Per-patient limits on top of the device's (None: the device's / the default)."""

    # A cap of 0 is refused: the joint could not be driven at all, and the supervisor would
    # then read the unmoving joint as a stuck sensor (a misattributed fault).
    torque_cap: tuple[float, float] | None = param(
        None, 0.1, 200.0, "N·m", "per-joint torque cap, at most the actuator's; null: the "
                                 "actuator's")
    max_speed: tuple[float, float] = param((math.pi, math.pi), 0.01, 20.0, "rad/s",
                                           "joint speed limit")
    torque_rate: tuple[float, float] = param((2000.0, 2000.0), 1.0, 1e5, "N·m/s",
                                             "torque slew-rate limit")
    tracking_error: float = param(math.radians(10.0), 1e-3, math.pi, "rad",
                                  "protective stop when the error stays above this…")
    tracking_time: float = param(0.5, 0.0, 10.0, "s", "…this long")
    heartbeat_timeout: float = param(1.0, 0.05, 600.0, "s",
                                     "protective stop when the console is silent this long")
    overrun_budget: int = param(5, 0, 100000, "", "missed deadlines in a row before a fault")
    stall_time: float = param(0.05, 1e-4, 10.0, "s", "a period this late is a stalled loop")

    def __post_init__(self) -> None:
        check_fields(self)




@dataclass(frozen=True, slots=True)
class RuntimeConfig(Document):
    """A session put on a device: the session, the bridge, the limits, the loop, the pace."""

    session: SessionConfig = param(factory=SessionConfig, doc="the session (as simulated)")
    # The pace is stored here only; the loop's own copy (LoopConfig.pace) is set from it.
    pace: Pace = param("realtime", doc="realtime (the wall clock) or fast (as fast as it "
                                       "computes; simulator only)")
    bridge: BridgeKind = param(
        "simulator", doc="the device: the simulated leg, the knee–ankle hardware, or the "
                         "emulated rig (an emulated knee, the MX-106 on hardware.ankle.port)")
    simulator: SimulatorBridgeConfig = param(factory=SimulatorBridgeConfig,
                                             doc="the simulated device (bridge = simulator)")
    hardware: KneeAnkleHardwareConfig = param(factory=KneeAnkleHardwareConfig,
                                              doc="the knee–ankle device (bridge = knee_ankle "
                                                  "or emulated_rig)")
    gait_hardware: GaitHipKneeHardwareConfig = param(
        factory=GaitHipKneeHardwareConfig, doc="the hip–knee gait exoskeleton (bridge = "
                                               "gait_hip_knee or emulated_gait_rig)")
    limits: LimitOverrides = param(factory=LimitOverrides, doc="per-patient safety limits")
    loop: LoopConfig = param(factory=LoopConfig, doc="the control loop")
    ring_seconds: float = param(10.0, 0.01, 600.0, "s",
                                "of samples the lossless channel holds unread")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.pace != self.loop.pace:
            object.__setattr__(self, "loop", replace(self.loop, pace=self.pace))




class OneLegDeviceError(ConfigError):
    """A bilateral session asked of a one-leg device (a front end that knows the patient's
    affected leg may run that one instead: :func:`exocore.service.plan_runtime`)."""

    def __init__(self, bridge: str) -> None:
        super().__init__("session.legs", f"the {bridge} bridge is one leg's device: legs must "
                                         "be 'left' or 'right' (both legs run on the "
                                         "simulator bridge)")
        self.bridge = bridge


def safety_limits(plan: SessionPlan, overrides: LimitOverrides, leg: int = 0,
                  bridge_torque_limits: tuple[float, ...] | None = None) -> SafetyLimits:
    """The stricter of the device's and the patient's limits, for the plan's ``leg``-th
    leg (0: its first); with ``bridge_torque_limits`` (what the bridge declares), torque no
    higher than those either. (:class:`~exocore.runtime.loop.ControlLoop` applies its
    bridge's declaration again, so a loop never drives harder than its bridge takes whoever
    built its limits.)"""
    cfg = plan.config
    lp = plan.legs[leg]
    device = plan.device
    act = device.torque_limits
    cap = overrides.torque_cap
    if cap is not None:
        for i in range(2):
            check_range(f"limits.torque_cap[{i}]", cap[i], 0.0, float(act[i]), "N·m")
    torque = tuple(float(min(act[i], cap[i])) if cap is not None else float(act[i])
                   for i in range(2))
    margin = 0.0 if cfg.paper_conditions else cfg.rom_margin
    # The plan's ROM is the routine's (the effective ROM minus the braking zone); the hard
    # ends sit one braking zone further out.
    low = tuple(float(x) - margin for x in lp.rom_low)
    high = tuple(float(x) + margin for x in lp.rom_high)
    limits = SafetyLimits(
        rom_low=(low[0], low[1]), rom_high=(high[0], high[1]), braking_zone=margin,
        max_speed=overrides.max_speed, torque_limit=(torque[0], torque[1]),
        torque_rate=overrides.torque_rate, tracking_error=overrides.tracking_error,
        tracking_time=overrides.tracking_time, overrun_budget=overrides.overrun_budget,
        stall_time=overrides.stall_time, heartbeat_timeout=overrides.heartbeat_timeout)
    return limits if bridge_torque_limits is None else limits.within_actuators(
        bridge_torque_limits)


def build_parts(config: RuntimeConfig) -> tuple[LoopParts, SessionPlan]:
    """Resolve and check everything before the session starts (raises ConfigError); the
    parts of the session's first leg (every leg's: :func:`build_leg_parts`)."""
    legs, plan = build_leg_parts(config)
    return legs[0], plan


def build_leg_parts(config: RuntimeConfig) -> tuple[tuple[LoopParts, ...], SessionPlan]:
    """Every leg's loop parts (one, or two for ``legs = "both"``), checked before anything
    moves."""
    if config.session.legs == "both" and config.bridge in KNEE_ANKLE_BRIDGES:
        raise OneLegDeviceError(config.bridge)
    if config.pace == "fast" and config.bridge != "simulator":
        raise ConfigError("pace", "the 'fast' pace runs only on the simulator")
    if config.bridge in KNEE_ANKLE_BRIDGES and config.session.routine != "acl":
        raise ConfigError("bridge", f"the {config.bridge} bridge is the knee–ankle device: "
                                    "its routine is 'acl'")
    sess = config.session
    if config.bridge in GAIT_BRIDGES:
        if sess.routine != "gait":
            raise ConfigError("bridge", f"the {config.bridge} bridge is the hip–knee gait "
                                        "exoskeleton: its routine is 'gait'")
        if sess.plant != "sea":
            raise ConfigError("session.plant", f"session.plant = {sess.plant!r}: the "
                                               f"{config.bridge} bridge's joints are series "
                                               "elastic (paper 001); use 'sea'")
    if config.bridge in MODEL_PLANT_BRIDGES:
        # The simulator bridge runs the rigid leg or series elastic joints (paper 001's
        # hip–knee exoskeleton); a coupled virtual user and a force reference are the
        # offline simulator's (exoconsole simulate), not yet the runtime's.
        for name, value, plain in (("session.user", sess.user, "none"),
                                   ("session.force_reference", sess.force_reference, "none")):
            if value != plain:
                raise ConfigError(name, f"{name} = {value!r}: the runtime's {config.bridge} "
                                        f"bridge runs without it ({plain!r}); use "
                                        "'exoconsole simulate' for the lab's plants")
        if sess.plant == "sea" and sess.routine != "gait":
            raise ConfigError("session.plant", "session.plant = 'sea' is the hip–knee gait "
                                               "exoskeleton's series elastic joints (paper "
                                               "001): its routine is 'gait'")
        if sess.plant == "sea":
            _check_springs(sess.sea or SeaParams(), sess.dt, config.simulator)
        if sess.effects != type(sess.effects)() or sess.delays != type(sess.delays)():
            raise ConfigError("session.effects", "friction, backlash and delays are not yet "
                                                 f"modelled by the runtime's {config.bridge} "
                                                 "bridge")
    plan = build_session(sess)
    parts = tuple(
        LoopParts(controller=lp.controller, trajectory=lp.trajectory,
                  limits=safety_limits(plan, config.limits, i))
        for i, lp in enumerate(plan.legs))
    return parts, plan


#: [rad] the most two position sensors of a joint may be declared to disagree
#: (BridgeCapabilities.redundancy_tolerance): a spring softer than peak torque / this winds
#: further than any joint's range.
MAX_SPRING_TOLERANCE = 1.0


def _check_springs(sea: SeaParams, dt: float, simulator: SimulatorBridgeConfig) -> None:
    """Refuse, before the loop process starts, springs the simulator bridge cannot run.

    Too soft: at the actuator's peak torque the spring would wind more than
    :data:`MAX_SPRING_TOLERANCE` — no exoskeleton joint has such a spring, and its encoders'
    tolerance could not be declared. Too stiff: the motor's mode on its spring,
    ω = √(K/B), must be resolved by one RK4 step a period (ω·dt ≤ 2, inside RK4's stability
    limit of 2.8; the bridge integrates once per period); a stiffer spring's simulation
    diverges. Paper 001's springs (573 and 1719 N·m/rad, B = 0.1 kg·m²) are well inside both
    at 1 kHz.
    """
    peak = FHA_14C_100.peak_torque
    soft = peak / (MAX_SPRING_TOLERANCE - simulator.redundant_accuracy)
    for j, (k, b) in enumerate(zip(sea.stiffness, sea.motor_inertia, strict=True)):
        stiff = 4.0 * b / (dt * dt)  # ω·dt = 2
        if not soft <= k <= stiff:
            raise ConfigError(f"session.sea.stiffness[{j}]",
                              f"session.sea.stiffness[{j}] = {k:g} N·m/rad: the runtime's "
                              f"simulator runs springs from {soft:.1f} N·m/rad (softer ones "
                              f"wind more than {MAX_SPRING_TOLERANCE:g} rad at the actuator's "
                              f"{peak:g} N·m) to {stiff:.3g} N·m/rad (stiffer ones, with this "
                              f"motor inertia of {b:g} kg·m², are not resolved at dt = {dt:g} s)")


def make_bridge(config: RuntimeConfig, plan: SessionPlan, clock: Clock) -> Bridge:
    """The session's first leg's bridge (every leg's: :func:`make_bridges`)."""
    return make_bridges(config, plan, clock)[0]


def make_bridges(config: RuntimeConfig, plan: SessionPlan, clock: Clock
                 ) -> tuple[Bridge, ...]:
    """One bridge per leg. Simulated legs share the clock; each gets the faults injected
    into it (``FaultInjection.leg``; the e-stop button is the device's, on every leg) and
    its own noise seed."""
    if config.bridge in GAIT_BRIDGES:
        return _gait_bridges(config, plan, clock)
    return tuple(_leg_bridge(config, plan, clock, i) for i in range(len(plan.legs)))


def _session_legs(config: RuntimeConfig) -> tuple[str, ...]:
    legs = config.session.legs
    return ("left", "right") if legs == "both" else (legs,)


def _gait_bridges(config: RuntimeConfig, plan: SessionPlan, clock: Clock
                  ) -> tuple[Bridge, ...]:
    """Both legs' (or one leg's) bridges of the gait exoskeleton, on one shared CAN bus."""
    limits = plan.device.torque_limits
    torque = (float(limits[0]), float(limits[1]))
    spring = (config.session.sea or SeaParams()).stiffness
    legs = _session_legs(config)
    if config.bridge == "gait_hip_knee":
        return build_gait_hip_knee_bridges(config.gait_hardware, legs, spring, torque, clock)
    # Imported here: only a session on the rig loads emulator code.
    from exocore.emulators.gait_rig import GaitLegPlant, build_emulated_gait_rig

    plants = []
    for lp in plan.legs:
        assert lp.compiled is not None  # the gait bridges run series elastic joints only
        plants.append(GaitLegPlant(lp.compiled.deriv, lp.compiled.params, np.asarray(lp.x0)))
    return build_emulated_gait_rig(config.gait_hardware, legs, tuple(plants), spring, torque,
                                   clock)


def _leg_bridge(config: RuntimeConfig, plan: SessionPlan, clock: Clock, i: int) -> Bridge:
    lp = plan.legs[i]
    device = plan.device
    limits = device.torque_limits
    if config.bridge == "simulator":
        if config.simulator.rate_hz != round(1.0 / config.session.dt):
            rate = 1.0 / config.session.dt
            raise ConfigError("simulator.rate_hz", "the simulator's rate must match the "
                                                   f"session's 1/dt = {rate:g} Hz")
        # The simulated leg's passive ends: the effective ROM's (the patient's measured ROM
        # ∩ the device's; the device's alone for a patient with no ROM measured), plus a
        # little play. Decision: with the device's hard stops alone a patient's simulated
        # joint fell under gravity past the patient's own passive range, which no seated
        # patient can do, and then no start could go (the demo's ACL-001, ankle ROM from
        # 5°, rested at -2°: "more than 5° outside its range of motion"). These are the
        # supervisor's hard ends (safety_limits), so the two cannot disagree.
        ends = safety_limits(plan, config.limits, i)
        play = math.radians(2.0)  # the ends sit just beyond the ROM
        stops = ((ends.rom_low[0] - play, ends.rom_low[1] - play),
                 (ends.rom_high[0] + play, ends.rom_high[1] + play))
        sim = config.simulator
        if len(plan.legs) > 1:
            sim = replace(sim, seed=sim.seed + i, faults=tuple(
                f for f in sim.faults if f.leg == i or f.kind == "estop_button"))
        torque_limits = (float(limits[0]), float(limits[1]))
        if config.session.plant == "sea":
            # Series elastic joints: the motors behind paper 001's springs, each joint's
            # motor-side encoder the supervisor's second sensor (exocore.bridges.simulated).
            assert lp.compiled is not None
            spring = (config.session.sea or SeaParams()).stiffness
            return SimulatorBridge(lp.compiled.params, np.asarray(lp.x0), device.joint_names,
                                   torque_limits, clock, sim, plan.disturbance,
                                   plant_deriv=lp.compiled.deriv, stops=stops, spring=spring,
                                   spring_peak=FHA_14C_100.peak_torque)
        return SimulatorBridge(lp.plant.to_array(), np.asarray(lp.x0), device.joint_names,
                               torque_limits, clock, sim, plan.disturbance, stops=stops)
    if config.bridge == "knee_ankle":
        return build_knee_ankle_bridge(config.hardware, clock)
    if config.bridge == "emulated_rig":
        # Imported here: only a session on the rig loads emulator code.
        from exocore.emulators.rig import build_emulated_rig

        return build_emulated_rig(config.hardware, clock)
    raise ConfigError("bridge", f"unknown bridge {config.bridge!r}")  # pragma: no cover


def bridge_period(config: RuntimeConfig) -> float:
    """[s] the period the session's loop will run at on its bridge, known before anything
    opens: the session's ``dt`` on the simulator; on a hardware bridge the slower of ``dt``
    and what its bus and encoders allow (the loop runs at the bridge's rate, never faster
    than 1/dt); on an emulated rig, also its floor."""
    dt = config.session.dt
    bridge = config.bridge
    if bridge == "simulator":
        return dt
    if bridge == "knee_ankle":
        return max(config.hardware.loop_period(), dt)
    if bridge == "emulated_rig":
        # Imported here: only a session on the rig loads emulator code.
        from exocore.emulators.rig import RIG_PERIOD

        return max(config.hardware.loop_period(), RIG_PERIOD, dt)
    legs = _session_legs(config)
    if bridge == "gait_hip_knee":
        return max(config.gait_hardware.loop_period(legs), dt)
    from exocore.emulators.gait_rig import GAIT_RIG_PERIODS

    return max(config.gait_hardware.loop_period(legs), GAIT_RIG_PERIODS[len(legs)], dt)


def rehearsal_session(config: RuntimeConfig) -> SessionConfig:
    """The session as its bridge will run it, for an offline rehearsal (the preview): at
    :func:`bridge_period`. A controller that tracks at 1 kHz may not at a hardware bus's
    rate — the gait exoskeleton's four drives and eight encoders allow 2.6 to 8.1 ms —,
    and a rehearsal at the wrong rate would not show it."""
    period = bridge_period(config)
    return config.session if period == config.session.dt \
        else replace(config.session, dt=period)


def failsafe_for(config: RuntimeConfig) -> Callable[[], None] | None:
    """The action the watchdog runs from outside the loop process, built without opening
    anything (None: the device dies with the loop, as the simulator does)."""
    if config.bridge in KNEE_ANKLE_BRIDGES:
        # the rig's knee drive is emulated in the loop process: only the ankle needs one
        return config.hardware.failsafe(with_knee=config.bridge == "knee_ankle")
    if config.bridge == "gait_hip_knee":
        return config.gait_hardware.failsafe(_session_legs(config))
    return None  # the emulated gait rig dies with the loop process, as the simulator does


def make_loop(config: RuntimeConfig, parts: tuple[LoopParts, ...],
              bridges: tuple[Bridge, ...], clock: Clock, ring: SampleRing,
              latest: LatestSample, status: StatusBlock, flight: FlightRecorder,
              commands: CommandSource, stops: StopSource | None = None,
              note: MessageSlot | None = None) -> ControlLoop | BilateralLoop:
    """The session's loop: one leg's :class:`ControlLoop`, or both legs' in a
    :class:`BilateralLoop` (each leg freezing into its own flight-recorder section)."""
    names = ("left", "right") if len(parts) > 1 else (config.session.legs,)
    if len(parts) == 1:
        return ControlLoop(parts[0], bridges[0], clock, config.loop, ring, latest, status,
                           flight, commands, stops, leg=LEG_CODES[names[0]], note=note)
    if flight.sections < len(parts):
        raise ConfigError("flight", "a bilateral session needs one flight-recorder section "
                                    "per leg")
    legs = tuple(ControlLoop(p, b, clock, config.loop, ring, latest, status,
                             flight.section(i), QueueCommands(), leg=LEG_CODES[n])  # type: ignore[arg-type]
                 for i, (p, b, n) in enumerate(zip(parts, bridges, names, strict=True)))
    return BilateralLoop((legs[0], legs[1]), commands, stops, note=note)
