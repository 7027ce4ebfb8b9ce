"""From a serialisable runtime configuration to a loop that can be put on a patient.

:class:`RuntimeConfig` = the session (patient model, routine, controller — the same
:class:`~exocore.session.SessionConfig` the simulator takes) + the bridge + the limits +
the pace. :func:`build_parts` resolves and checks it *before* anything moves: a routine that
cannot be fitted into the effective ROM, a gain outside its range, a torque cap above the
actuator's, ``fast`` on hardware, both legs on one bridge — each is refused with the field
and the limit named.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.bridges.base import Bridge
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, build_knee_ankle_bridge
from exocore.bridges.simulated import SimulatorBridge, SimulatorBridgeConfig
from exocore.runtime.clock import Clock
from exocore.runtime.loop import LoopConfig, LoopParts, Pace, StopConfig
from exocore.session import SessionConfig, SessionPlan, build_session
from exocore.supervisor import SafetyLimits
from exocore.validation import ConfigError, check_choice, check_range

BRIDGE_KINDS = ("simulator", "knee_ankle")


@dataclass(frozen=True, slots=True)
class LimitOverrides:
    """Per-patient limits on top of the device's (None: the device's / the default)."""

    torque_cap: tuple[float, float] | None = None  # [N·m] must not exceed the actuator's
    max_speed: tuple[float, float] = (math.pi, math.pi)  # [rad/s]
    torque_rate: tuple[float, float] = (2000.0, 2000.0)  # [N·m/s]
    tracking_error: float = math.radians(10.0)  # [rad]
    tracking_time: float = 0.5  # [s]
    heartbeat_timeout: float = 1.0  # [s]
    overrun_budget: int = 5
    stall_time: float = 0.05  # [s]

    def to_dict(self) -> dict[str, Any]:
        return {"torque_cap": None if self.torque_cap is None else list(self.torque_cap),
                "max_speed": list(self.max_speed), "torque_rate": list(self.torque_rate),
                "tracking_error": self.tracking_error, "tracking_time": self.tracking_time,
                "heartbeat_timeout": self.heartbeat_timeout,
                "overrun_budget": self.overrun_budget, "stall_time": self.stall_time}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LimitOverrides:
        kw = dict(d)
        for name in ("torque_cap", "max_speed", "torque_rate"):
            if kw.get(name) is not None:
                kw[name] = tuple(float(x) for x in kw[name])
        return cls(**kw)


@dataclass(frozen=True, slots=True)
class RuntimeConfig:
    session: SessionConfig = field(default_factory=SessionConfig)
    pace: Pace = "realtime"
    bridge: str = "simulator"
    simulator: SimulatorBridgeConfig = field(default_factory=SimulatorBridgeConfig)
    hardware: KneeAnkleHardwareConfig = field(default_factory=KneeAnkleHardwareConfig)
    limits: LimitOverrides = field(default_factory=LimitOverrides)
    loop: LoopConfig = field(default_factory=LoopConfig)
    ring_seconds: float = 10.0  # [s] of samples the lossless channel holds unread

    def __post_init__(self) -> None:
        check_choice("bridge", self.bridge, BRIDGE_KINDS)
        check_range("ring_seconds", self.ring_seconds, 0.01, 600.0, "s")
        if self.pace != self.loop.pace:
            object.__setattr__(self, "loop", _with_pace(self.loop, self.pace))

    def to_dict(self) -> dict[str, Any]:
        lp = self.loop
        return {"session": self.session.to_dict(), "pace": self.pace, "bridge": self.bridge,
                "simulator": self.simulator.to_dict(), "hardware": self.hardware.to_dict(),
                "limits": self.limits.to_dict(),
                "loop": {"spin": lp.spin, "pause_ramp": lp.pause_ramp,
                         "flight_seconds": lp.flight_seconds,
                         "observer_bandwidth": lp.observer_bandwidth,
                         "max_lead_speed": lp.max_lead_speed,
                         "exit_when_done": lp.exit_when_done,
                         "exit_when_latched": lp.exit_when_latched,
                         "stop": {k: (list(v) if isinstance(v, tuple) else v) for k, v in (
                             (f, getattr(lp.stop, f)) for f in StopConfig.__slots__)}},
                "ring_seconds": self.ring_seconds}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RuntimeConfig:
        kw = dict(d)
        if isinstance(kw.get("session"), dict):
            kw["session"] = SessionConfig.from_dict(kw["session"])
        if isinstance(kw.get("simulator"), dict):
            kw["simulator"] = SimulatorBridgeConfig.from_dict(kw["simulator"])
        if isinstance(kw.get("hardware"), dict):
            kw["hardware"] = KneeAnkleHardwareConfig.from_dict(kw["hardware"])
        if isinstance(kw.get("limits"), dict):
            kw["limits"] = LimitOverrides.from_dict(kw["limits"])
        if isinstance(kw.get("loop"), dict):
            lk = dict(kw["loop"])
            if isinstance(lk.get("stop"), dict):
                stop_kw: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                           for k, v in lk["stop"].items()}
                lk["stop"] = StopConfig(**stop_kw)
            lk["pace"] = kw.get("pace", "realtime")
            kw["loop"] = LoopConfig(**lk)
        return cls(**kw)


def _with_pace(loop: LoopConfig, pace: Pace) -> LoopConfig:
    return LoopConfig(pace=pace, spin=loop.spin, pause_ramp=loop.pause_ramp,
                      flight_seconds=loop.flight_seconds, stop=loop.stop,
                      observer_bandwidth=loop.observer_bandwidth,
                      max_lead_speed=loop.max_lead_speed, exit_when_done=loop.exit_when_done,
                      exit_when_latched=loop.exit_when_latched)


def safety_limits(plan: SessionPlan, overrides: LimitOverrides,
                  bridge_torque_limits: tuple[float, ...] | None = None) -> SafetyLimits:
    """The stricter of the device's and the patient's limits, for the plan's one leg; with
    ``bridge_torque_limits`` (what the bridge declares), torque no higher than those either.
    (:class:`~exocore.runtime.loop.ControlLoop` applies its bridge's declaration again, so a
    loop never drives harder than its bridge takes whoever built its limits.)"""
    cfg = plan.config
    lp = plan.legs[0]
    device = plan.device
    act = device.torque_limits
    cap = overrides.torque_cap
    if cap is not None:
        if len(cap) != 2:
            raise ConfigError("limits.torque_cap", "torque_cap needs one value per joint (2)")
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
    """Resolve and check everything before the session starts (raises ConfigError)."""
    if config.session.legs == "both":
        raise ConfigError("session.legs", "a runtime loop drives one leg on one bridge: "
                                          "legs must be 'left' or 'right'")
    if config.pace == "fast" and config.bridge != "simulator":
        raise ConfigError("pace", "the 'fast' pace runs only on the simulator")
    if config.bridge == "knee_ankle" and config.session.routine != "acl":
        raise ConfigError("bridge", "the knee_ankle bridge is the knee–ankle device: its "
                                    "routine is 'acl'")
    sess = config.session
    if config.bridge == "simulator":
        # The simulator bridge runs the rigid leg; the lab's other plants are the offline
        # simulator's (exoconsole simulate), not yet the runtime's.
        for name, value, plain in (("session.plant", sess.plant, "rigid"),
                                   ("session.user", sess.user, "none"),
                                   ("session.force_reference", sess.force_reference, "none")):
            if value != plain:
                raise ConfigError(name, f"{name} = {value!r}: the runtime's simulator bridge "
                                        f"runs the rigid leg only ({plain!r}); use "
                                        "'exoconsole simulate' for the lab's plants")
        if sess.effects != type(sess.effects)() or sess.delays != type(sess.delays)():
            raise ConfigError("session.effects", "friction, backlash and delays are not yet "
                                                 "modelled by the runtime's simulator bridge")
    plan = build_session(sess)
    lp = plan.legs[0]
    limits = safety_limits(plan, config.limits)
    parts = LoopParts(controller=lp.controller, trajectory=lp.trajectory, limits=limits,
                      nominal=lp.controller.nominal_array(),
                      rest_pose=lp.trajectory.rest_pose,
                      effective_low=lp.rom_low.copy(), effective_high=lp.rom_high.copy())
    return parts, plan


def make_bridge(config: RuntimeConfig, plan: SessionPlan, clock: Clock) -> Bridge:
    lp = plan.legs[0]
    device = plan.device
    limits = device.torque_limits
    if config.bridge == "simulator":
        if config.simulator.rate_hz != round(1.0 / config.session.dt):
            rate = 1.0 / config.session.dt
            raise ConfigError("simulator.rate_hz", "the simulator's rate must match the "
                                                   f"session's 1/dt = {rate:g} Hz")
        lo, hi = device.model_rom()
        play = math.radians(2.0)  # the hard stops sit just beyond the device's ROM
        stops = ((float(lo[0]) - play, float(lo[1]) - play),
                 (float(hi[0]) + play, float(hi[1]) + play))
        return SimulatorBridge(lp.plant.to_array(), np.asarray(lp.x0), device.joint_names,
                               (float(limits[0]), float(limits[1])), clock, config.simulator,
                               plan.disturbance, stops=stops)
    if config.bridge == "knee_ankle":
        return build_knee_ankle_bridge(config.hardware, clock)
    raise ConfigError("bridge", f"unknown bridge {config.bridge!r}")  # pragma: no cover


def failsafe_for(config: RuntimeConfig) -> Callable[[], None] | None:
    """The action the watchdog runs from outside the loop process, built without opening
    anything (None: the device dies with the loop, as the simulator does)."""
    if config.bridge == "knee_ankle":
        return config.hardware.failsafe()
    return None
