"""From a stored patient profile and a session request to the runtime's exact configuration.

The API takes the same documents the CLI takes: what this module builds is a
:class:`~exocore.runtime.session_runtime.RuntimeConfig`, checked by the core's own
``build_parts`` (the same checks the CLI's ``run`` gets). The core's :class:`ConfigError`
names a dotted field; :func:`error_loc` turns it into the 422 ``loc``.

Decisions (README "Server and REST API"):

* The patient's lengths and ROM map onto the routine's device: ACL (knee–ankle device) takes
  (shank, foot) as its (calf, foot) links and the knee and ankle ROM; gait takes (thigh,
  shank) and the hip and knee ROM. A length or ROM the profile lacks falls back to the
  core's default (lengths from height by de Leva, ROM the device's): the core needs both
  joints of a pair, so a pair with one side missing is taken as missing.
* A patient's torque cap above the actuator's is not an error of the profile (the profile
  does not know the device); the stricter of the two applies.
* Bilateral: when the runtime refuses ``legs = "both"`` (one loop drives one leg on one
  bridge until bilateral runtime sessions land), the session runs the patient's affected
  side — or the right leg when both are affected — and every response says so.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from typing import Any

from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig
from exocore.bridges.simulated import SimulatorBridgeConfig
from exocore.catalogue import Catalogue
from exocore.runtime.loop import LoopConfig
from exocore.runtime.session_runtime import LimitOverrides, RuntimeConfig, build_parts
from exocore.session import DEFAULT_CONTROLLER, ROUTINE_DEVICES, SessionConfig
from exocore.validation import ConfigError

#: The fields the request itself sets; ``options`` may not set them again.
MANAGED_FIELDS = frozenset({"routine", "controller", "gains", "legs", "patient", "repetitions",
                            "duration", "cycle_duration", "amplitude", "routine_table"})
#: [s] of samples the ring holds at the fast pace, which outruns the drain thread's reads.
FAST_RING_SECONDS = 120.0
ROUTINE_JOINTS = {"acl": ("knee", "ankle"), "gait": ("hip", "knee")}
ROUTINE_LINKS = {"acl": ("shank_m", "foot_m"), "gait": ("thigh_m", "shank_m")}


@dataclass(frozen=True, slots=True)
class PlannedSession:
    runtime: RuntimeConfig
    legs_requested: str
    legs_run: str
    bilateral_note: str | None
    config_hash: str

    @property
    def device(self) -> str:
        return "sim" if self.runtime.bridge == "simulator" else self.runtime.bridge


def error_loc(field: str, nested: dict[str, dict[str, Any]] | None = None
              ) -> list[str | int]:
    """``patient.rom_min[0]`` → ``["body", "patient", "rom_min", 0]``; a field the request
    sent inside one of its ``nested`` dicts (``options``, ``gains``: the core names a gain
    ``K[1]``) is put under that dict's name."""
    parts: list[str | int] = []
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", field):
        parts.append(int(index) if index else name)
    for prefix, sent in (nested or {}).items():
        if parts and parts[0] in sent:
            parts.insert(0, prefix)
            break
    return ["body", *parts]


def config_hash(runtime: RuntimeConfig) -> str:
    """What a preview vouches for: the session (patient model, routine, controller, gains)
    and the limits — not the bridge or the pace, which a preview on the simulator stands
    in for."""
    doc = {"session": runtime.session.to_dict(), "limits": runtime.limits.to_dict()}
    text = json.dumps(doc, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _pair(profile: dict[str, Any], names: tuple[str, str]) -> tuple[float, float] | None:
    values = [profile.get(n) for n in names]
    if any(v is None for v in values):
        return None
    return (float(values[0]), float(values[1]))  # type: ignore[arg-type]


def _rom(profile: dict[str, Any], routine: str
         ) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    rom = profile.get("rom") or {}
    joints = ROUTINE_JOINTS[routine]
    if any(rom.get(j) is None for j in joints):
        return None, None
    lo = tuple(math.radians(rom[j]["min_deg"]) for j in joints)
    hi = tuple(math.radians(rom[j]["max_deg"]) for j in joints)
    return (lo[0], lo[1]), (hi[0], hi[1])


def _torque_cap(profile: dict[str, Any], routine: str) -> tuple[float, float] | None:
    caps = profile.get("torque_caps") or {}
    device = ROUTINE_DEVICES[routine]
    joints = ROUTINE_JOINTS[routine]
    if all(caps.get(j) is None for j in joints):
        return None
    act = device.torque_limits
    out = [float(act[i]) if caps.get(j) is None else min(float(caps[j]), float(act[i]))
           for i, j in enumerate(joints)]
    return (out[0], out[1])


def _one_leg(profile: dict[str, Any]) -> str:
    side = profile.get("affected_side", "right")
    return side if side in ("left", "right") else "right"


def plan_session(profile: dict[str, Any], request: dict[str, Any],
                 catalogue: Catalogue | None = None) -> PlannedSession:
    """The exact runtime configuration (raises :class:`ConfigError` naming the field); the
    controller is resolved against ``catalogue`` (the server's, plug-ins included).

    ``routine = "custom"``: ``request["custom_routine"]`` is the stored custom routine (the
    router resolves ``custom_routine_id`` for the patient); its table is the core's
    ``routine_table`` on its device's routine, played once unless ``repetitions`` says
    otherwise; by default on one leg (the affected side, or the right one) for a one-leg
    table, on the affected side(s) for a two-leg table (``legs = "both"`` with a one-leg
    table is the core's refusal at ``legs``)."""
    routine = request["routine"]
    custom = request.get("custom_routine")
    if routine == "custom":
        if custom is None:
            raise ConfigError("custom_routine_id", "routine 'custom' needs custom_routine_id: "
                                                   "a routine uploaded for this patient "
                                                   "(POST /api/v1/patients/{id}/routines)")
        if request.get("duration_s") is not None:
            raise ConfigError("duration_s", "a custom routine lasts as long as its table "
                                            "(times repetitions): duration_s must be null")
        routine = str(custom["routine"])
    elif request.get("custom_routine_id") is not None:
        raise ConfigError("custom_routine_id", "custom_routine_id is given only with "
                                               "routine 'custom'")
    options = dict(request.get("options") or {})
    for key in options:
        if key in MANAGED_FIELDS:
            raise ConfigError(f"options.{key}", f"options.{key}: {key} is set by the "
                                                "request's own field or the patient profile")
    rom_min, rom_max = _rom(profile, routine)
    patient = {"body_mass": profile["mass_kg"], "height": profile["height_m"],
               "sex": profile["sex"], "link_lengths": _pair(profile, ROUTINE_LINKS[routine]),
               "rom_min": rom_min, "rom_max": rom_max}
    one_leg_table = custom is not None and len(custom["angle_table"][0]) == 3
    legs_requested = request.get("legs") or (_one_leg(profile) if one_leg_table
                                             else profile.get("affected_side", "right"))
    session: dict[str, Any] = {
        "routine": routine,
        "controller": request.get("controller") or DEFAULT_CONTROLLER[routine],
        "gains": request.get("gains") or {},
        "legs": legs_requested,
        "patient": patient,
        "repetitions": request.get("repetitions") or (profile.get("acl_repetitions", 3)
                                                      if routine == "acl" else 3),
        "duration": request.get("duration_s"),
        "cycle_duration": profile.get("acl_cycle_s" if routine == "acl" else "gait_period_s"),
        **options,
    }
    if custom is not None:
        session["routine_table"] = custom["angle_table"]
        session["repetitions"] = request.get("repetitions") or 1
        del session["cycle_duration"], session["duration"]
    elif routine == "gait":
        session["amplitude"] = profile.get("gait_amplitude", 0.6)
    limits = dict(request.get("limits") or {})
    if "torque_cap" in limits:
        # One place for a patient's caps: the profile (versioned, shown to the therapist).
        raise ConfigError("limits.torque_cap", "limits.torque_cap: torque caps are set by the "
                                               "patient profile's torque_caps")
    limits["torque_cap"] = _torque_cap(profile, routine)
    device = request.get("device", "sim")
    pace = request.get("pace", "realtime")
    if pace == "fast" and device != "sim":
        raise ConfigError("pace", "pace 'fast' runs only on the simulator (device 'sim')")
    sim = dict(request.get("simulator") or {})
    runtime_doc: dict[str, Any] = {
        "pace": pace,
        "bridge": "simulator" if device == "sim" else device,
        "limits": LimitOverrides.from_dict(limits, path="limits"),
        "loop": LoopConfig(pace=pace, exit_when_latched=pace == "fast"),
        "ring_seconds": FAST_RING_SECONDS if pace == "fast" else 10.0,
        "simulator": (SimulatorBridgeConfig.from_dict(sim, path="simulator") if sim
                      else SimulatorBridgeConfig()),
        "hardware": (KneeAnkleHardwareConfig.from_dict(request["hardware"], path="hardware")
                     if request.get("hardware") else KneeAnkleHardwareConfig()),
    }
    note = None
    cfg = RuntimeConfig(session=SessionConfig.from_dict(session, catalogue), **runtime_doc)
    legs_run = legs_requested
    try:
        build_parts(cfg)
    except ConfigError as err:
        if legs_requested != "both" or err.field != "session.legs":
            raise
        legs_run = _one_leg(profile)
        note = (f"bilateral sessions are not yet run by the real-time runtime (one loop "
                f"drives one leg); this session runs the {legs_run} leg only")
        session["legs"] = legs_run
        cfg = RuntimeConfig(session=SessionConfig.from_dict(session, catalogue), **runtime_doc)
        build_parts(cfg)
    return PlannedSession(cfg, legs_requested, legs_run, note, config_hash(cfg))
