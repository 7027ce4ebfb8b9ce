"""From a front end's request (and a patient's profile) to the runtime's exact configuration.

The one path of every front end: the CLI's ``run``, the REST API's sessions and previews,
and the sweep's sessions all describe what they want as a :class:`SessionRequest`;
:func:`plan_runtime` turns it, with the patient's :class:`~exocore.session.patient.
PatientProfile` when there is one, into a :class:`RuntimePlan` whose
:class:`~exocore.runtime.session_runtime.RuntimeConfig` the core's own
:func:`~exocore.runtime.session_runtime.build_parts` has checked. A refusal is a
:class:`~exocore.validation.ConfigError` naming the field, before anything runs.

Decisions:

* The controller left unnamed is the routine's default (:func:`routine_controller`; why each
  default: :mod:`exocore.lab.report_card`).
* With a profile, the session's legs default to the affected side (a one-leg custom table:
  the affected leg, or the right one when both are affected), its patient model, ROM,
  repetitions, cycle and gait amplitude come from the profile, and the torque caps are the
  profile's only (``limits.torque_cap`` is refused: one place for them, versioned and shown
  to the therapist). Without one (a script, the CLI) the core's defaults apply and
  ``limits.torque_cap`` may be given.
* A bilateral request on a one-leg device (the knee–ankle bridges) is not refused when a
  profile names the leg: the device's refusal (:class:`~exocore.runtime.session_runtime.
  OneLegDeviceError`) is caught by its type and the session runs the profile's one leg, which
  :attr:`RuntimePlan.note` says.
* ``options`` are further :class:`~exocore.session.config.SessionConfig` fields; those the
  request or the profile sets (:data:`MANAGED_FIELDS`) are refused there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig
from exocore.bridges.simulated import SimulatorBridgeConfig
from exocore.catalogue import Catalogue
from exocore.runtime.loop import LoopConfig
from exocore.runtime.session_runtime import (
    GAIT_BRIDGES,
    LimitOverrides,
    OneLegDeviceError,
    RuntimeConfig,
    build_parts,
)
from exocore.session.config import DEFAULT_CONTROLLER, ROUTINE_DEVICES, SessionConfig
from exocore.session.patient import PatientProfile
from exocore.validation import ConfigError

#: The session fields the request itself or the profile sets; ``options`` may not set them.
MANAGED_FIELDS = frozenset({"routine", "controller", "gains", "legs", "patient", "repetitions",
                            "duration", "cycle_duration", "amplitude", "routine_table"})
#: [s] of samples the ring holds at the fast pace, which outruns a front end's reads.
FAST_RING_SECONDS = 120.0
#: [s] the ring at the real-time pace (the runtime's default).
REALTIME_RING_SECONDS = 10.0

Legs = Literal["left", "right", "both"]


def routine_controller(routine: str, controller: str | None) -> str:
    """``controller``, or the routine's default one when none is named."""
    return controller or DEFAULT_CONTROLLER[routine]


def leg_names(legs: str) -> tuple[str, ...]:
    """The legs a session of ``legs`` runs, each by name (``both``: left, then right)."""
    return ("left", "right") if legs == "both" else (legs,)


def one_leg_note(bridge: str, leg: str) -> str:
    """What a response says when a bilateral request runs one leg."""
    return (f"the {bridge} bridge drives one leg: this session runs the {leg} leg only "
            "(both legs run on the simulator)")


@dataclass(frozen=True, slots=True)
class SessionRequest:
    """What a front end asks for (SI; a ``None`` is "the default": the profile's, else the
    core's)."""

    routine: Literal["acl", "gait"] = "acl"
    controller: str | None = None
    gains: Mapping[str, Any] = field(default_factory=dict)
    legs: Legs | None = None
    repetitions: int | None = None
    duration: float | None = None  # [s] the routine's (else its repetitions)
    #: A custom routine's angle table (rows ``t, q1, q2`` or ``t, q1L, q2L, q1R, q2R``, [s,
    #: rad]) on ``routine``'s device, played ``repetitions`` times (default once).
    routine_table: Any = None
    options: Mapping[str, Any] = field(default_factory=dict)
    limits: Mapping[str, Any] = field(default_factory=dict)
    bridge: str = "simulator"
    pace: Literal["realtime", "fast"] = "realtime"
    simulator: Mapping[str, Any] = field(default_factory=dict)
    hardware: Mapping[str, Any] | None = None
    #: the hip–knee gait exoskeleton's configuration (bridge gait_hip_knee or
    #: emulated_gait_rig)
    gait_hardware: Mapping[str, Any] | None = None
    #: Leave the loop once latched (faulted, e-stopped): default at the fast pace, where
    #: nobody is there to acknowledge.
    exit_when_latched: bool | None = None


@dataclass(frozen=True, slots=True)
class RuntimePlan:
    """The checked runtime configuration, the legs asked for and run, and why they differ."""

    runtime: RuntimeConfig
    legs_requested: str
    legs_run: str
    note: str | None = None

    @property
    def legs(self) -> tuple[str, ...]:
        return leg_names(self.legs_run)


def session_document(request: SessionRequest, profile: PatientProfile | None) -> dict[str, Any]:
    """The :class:`SessionConfig` document of ``request`` (with ``profile``'s parts)."""
    routine = request.routine
    for key in request.options:
        if key in MANAGED_FIELDS:
            raise ConfigError(f"options.{key}", f"options.{key}: {key} is set by the "
                                                "request's own field or the patient profile")
    session: dict[str, Any] = {"routine": routine,
                               "controller": routine_controller(routine, request.controller),
                               "gains": dict(request.gains)}
    custom = request.routine_table is not None
    if profile is None:
        legs = request.legs
    else:
        one_leg_table = custom and len(request.routine_table[0]) == 3
        legs = request.legs or (profile.one_leg() if one_leg_table else profile.affected_side)
        session["patient"] = profile.session_patient(routine)
    if legs is not None:
        session["legs"] = legs
    if custom:
        session["routine_table"] = request.routine_table
        session["repetitions"] = request.repetitions or 1
    else:
        repetitions = request.repetitions or (profile.repetitions(routine) if profile else None)
        if repetitions is not None:
            session["repetitions"] = repetitions
        if request.duration is not None:
            session["duration"] = request.duration
        if profile is not None:
            session["cycle_duration"] = profile.cycle_duration(routine)
            if routine == "gait":
                session["amplitude"] = profile.gait_amplitude
    if request.bridge in GAIT_BRIDGES:
        # the gait exoskeleton's joints are series elastic: its model is paper 001's
        session["plant"] = "sea"
    session.update(request.options)
    return session


def plan_runtime(request: SessionRequest, profile: PatientProfile | None = None,
                 catalogue: Catalogue | None = None) -> RuntimePlan:
    """The exact runtime configuration of ``request`` (raises :class:`ConfigError` naming
    the field); the controller is resolved against ``catalogue`` (None: the built-ins)."""
    session = session_document(request, profile)
    limits = dict(request.limits)
    if profile is not None:
        if "torque_cap" in limits:
            raise ConfigError("limits.torque_cap", "limits.torque_cap: torque caps are set by "
                                                   "the patient profile's torque_caps")
        limits["torque_cap"] = profile.torque_cap(
            request.routine, tuple(ROUTINE_DEVICES[request.routine].torque_limits))
    if request.pace == "fast" and request.bridge != "simulator":
        raise ConfigError("pace", "pace 'fast' runs only on the simulator")
    fast = request.pace == "fast"
    exit_when_latched = fast if request.exit_when_latched is None else request.exit_when_latched
    parts: dict[str, Any] = {
        "pace": request.pace,
        "bridge": request.bridge,
        "limits": LimitOverrides.from_dict(limits, path="limits"),
        "loop": LoopConfig(pace=request.pace, exit_when_latched=exit_when_latched),
        "ring_seconds": FAST_RING_SECONDS if fast else REALTIME_RING_SECONDS,
        "simulator": (SimulatorBridgeConfig.from_dict(dict(request.simulator), path="simulator")
                      if request.simulator else SimulatorBridgeConfig()),
        "hardware": (KneeAnkleHardwareConfig.from_dict(dict(request.hardware), path="hardware")
                     if request.hardware else KneeAnkleHardwareConfig()),
        "gait_hardware": (GaitHipKneeHardwareConfig.from_dict(dict(request.gait_hardware),
                                                              path="gait_hardware")
                          if request.gait_hardware else GaitHipKneeHardwareConfig()),
    }
    runtime = RuntimeConfig(session=SessionConfig.from_dict(session, catalogue), **parts)
    legs_requested = runtime.session.legs
    try:
        build_parts(runtime)
    except OneLegDeviceError:
        if profile is None:
            raise
        leg = profile.one_leg()
        session["legs"] = leg
        runtime = RuntimeConfig(session=SessionConfig.from_dict(session, catalogue), **parts)
        build_parts(runtime)
        return RuntimePlan(runtime, legs_requested, leg, one_leg_note(request.bridge, leg))
    return RuntimePlan(runtime, legs_requested, legs_requested)
