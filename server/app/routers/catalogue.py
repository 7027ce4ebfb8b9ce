"""The published declarations clients build forms from: schema, routines, controllers, devices.

Every parameter comes with its default, unit and range. The controllers' gains are the
catalogue's own declarations (``gain()`` fields: default, range, unit, doc); the request
documents' JSON schemas are the API models' (pydantic), whose field descriptions carry the
units; the core's configuration schemas are :func:`exocore.config.json_schema`'s.
"""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter

from exocore.config import json_schema
from exocore.models.device import DeviceSpec
from exocore.routines import table
from exocore.routines.acl import PAPER_CYCLE
from exocore.runtime.session_runtime import RuntimeConfig
from exocore.session import DEFAULT_CONTROLLER, ROUTINE_DEVICES, SessionConfig
from server.app.access import ConsoleDep, UserDep
from server.app.core.errors import answers
from server.app.core.schemas import PatientIn, SessionIn
from server.app.services.custom_routines import SIDES
from server.app.services.device_ports import bridge_ports, bridge_state
from server.app.services.session_configs import DEVICE_BRIDGES, ROUTINE_JOINTS, ROUTINE_LINKS

router = APIRouter(prefix="/api/v1", tags=["catalogue"], responses=answers(401))

_DEFAULTS = SessionConfig()


def _param(name: str, default: Any, lo: float | None, hi: float | None, unit: str,
           doc: str) -> dict[str, Any]:
    return {"name": name, "default": default, "min": lo, "max": hi, "unit": unit, "doc": doc}


ROUTINES: dict[str, dict[str, Any]] = {
    "acl": {
        "name": "acl", "title": "ACL seated straight-leg extension (paper 000)",
        "device": ROUTINE_DEVICES["acl"].name, "joints": list(ROUTINE_JOINTS["acl"]),
        "default_controller": DEFAULT_CONTROLLER["acl"],
        "patient_links": list(ROUTINE_LINKS["acl"]),
        "parameters": [
            _param("repetitions", 3, 1, 1000, "", "ACL cycles (unless duration_s is given)"),
            _param("cycle_duration", PAPER_CYCLE, 1.0, 120.0, "s",
                   "one cycle (patient profile acl_cycle_s; default the paper's)"),
            _param("rom_margin", math.degrees(_DEFAULTS.rom_margin), 0.0, 20.0, "°",
                   "braking zone kept free at each end of the effective ROM"),
        ],
    },
    "gait": {
        "name": "gait", "title": "Gait cycles on the hip–knee device (paper 001)",
        "device": ROUTINE_DEVICES["gait"].name, "joints": list(ROUTINE_JOINTS["gait"]),
        "default_controller": DEFAULT_CONTROLLER["gait"],
        "patient_links": list(ROUTINE_LINKS["gait"]),
        "parameters": [
            _param("repetitions", 3, 1, 1000, "", "gait cycles (unless duration_s is given)"),
            _param("amplitude", _DEFAULTS.amplitude, 0.0, 1.0, "",
                   "A: 1 is the recorded healthy gait (patient profile gait_amplitude)"),
            _param("cycle_duration", 6.0, 0.5, 30.0, "s",
                   "one gait cycle (patient profile gait_period_s)"),
            _param("ramp_time", _DEFAULTS.ramp_time, 0.0, 120.0, "s",
                   "the amplitude ramps from 0 over this time"),
        ],
    },
}


def describe_device(device: DeviceSpec) -> dict[str, Any]:
    return {
        "name": device.name,
        "joints": [{"name": j.name, "rom_deg": [math.degrees(j.rom_min),
                                                math.degrees(j.rom_max)],
                    "torque_limit_nm": j.torque_limit, "actuator": j.actuator,
                    "model_sign": j.sign, "model_offset_rad": j.offset}
                   for j in device.joints],
        "links": [{"name": link.name, "range_m": [link.minimum, link.maximum]}
                  for link in device.links],
    }


CUSTOM: dict[str, Any] = {
    "name": "custom", "title": "A custom routine: the patient's uploaded CSV or OpenSim .mot, "
                               "played as recorded",
    "devices": [ROUTINE_DEVICES[r].name for r in ("acl", "gait")],
    "upload": "POST /api/v1/patients/{patient_id}/routines?name=…&device=…&format=csv|mot"
              "&side=r|l|both",
    # side: one leg's columns (r, l) or each leg's own (both: a two-leg table, for
    # sessions of both legs); server.app.services.custom_routines names the columns.
    "sides": list(SIDES),
    "session": "routine 'custom' with custom_routine_id",
    "parameters": [
        _param("sample_rate", None, table.MIN_RATE, table.MAX_RATE, "Hz",
               f"uniform (each step within {100 * table.RATE_JITTER:g} % of the mean)"),
        _param("samples", None, table.MIN_SAMPLES, table.MAX_SAMPLES, "", "rows"),
        _param("duration", None, table.MIN_DURATION, None, "s", "one play of the table"),
        _param("max_speed", None, 0.0, math.degrees(table.MAX_SPEED), "°/s",
               "smoothness: the spline's joint speed"),
        _param("max_acceleration", None, 0.0, math.degrees(table.MAX_ACCELERATION), "°/s²",
               "smoothness: the spline's joint acceleration"),
        _param("repetitions", 1, 1, 1000, "", "plays (a repeated table must end where it "
                                              f"starts, within "
                                              f"{math.degrees(table.CLOSE_TOLERANCE):g}°)"),
        _param("rom", None, None, None, "°", "must fit the patient's effective ROM minus the "
                                             "braking margin, unscaled"),
    ],
}


@router.get("/routines")
def routines(who: UserDep) -> dict[str, Any]:
    """The built-in routines (``routines``) and what a ``custom`` one must satisfy
    (``custom``: uploaded per patient, so not a choice of its own here)."""
    return {"routines": list(ROUTINES.values()), "custom": CUSTOM}


@router.get("/controllers")
def controllers(who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    cat = console.catalogue
    return {"controllers": [{"name": name, "summary": spec.summary, "origin": spec.origin,
                             "gains": spec.schema()} for name, spec in cat.specs.items()],
            "rejected_plugins": cat.rejected}


@router.get("/devices")
def devices(who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    """The devices, and the bridges a session can run on, each with the ports it opens by
    default (present or not) and its state: ready, not connected, in use
    (:mod:`server.app.services.device_ports`)."""
    in_use = console.sessions.bridges_in_use()
    out = []
    for b in _BRIDGES:
        runtime = DEVICE_BRIDGES[b["name"]]
        ports = bridge_ports(runtime)
        out.append(b | {"ports": ports, "state": bridge_state(runtime, ports, in_use)})
    return {"devices": [describe_device(d) for d in ROUTINE_DEVICES.values()],
            "bridges": out}


#: The bridges a session can run on (the API's ``device`` names).
_BRIDGES: tuple[dict[str, Any], ...] = (
    {"name": "sim", "kind": "simulator", "paces": ["realtime", "fast"]},
    {"name": "knee_ankle", "kind": "hardware", "paces": ["realtime"], "routines": ["acl"],
     "needs_passing_preview": True},
    {"name": "emulated_rig", "kind": "emulated knee + MX-106", "paces": ["realtime"],
     "routines": ["acl"], "needs_passing_preview": True},
    {"name": "gait_hip_knee", "kind": "hardware", "paces": ["realtime"], "routines": ["gait"],
     "legs": ["right", "left", "both"], "needs_passing_preview": True},
    {"name": "emulated_gait_rig", "kind": "emulated hip–knee gait exoskeleton",
     "paces": ["realtime"], "routines": ["gait"], "legs": ["right", "left", "both"],
     "needs_passing_preview": True},
)


@router.get("/schema")
def schema(who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    """The API's request documents (``patient``, ``session``) and the core's own
    configuration schemas (``session_config``: what ``options`` may set, with each
    controller's gains; ``runtime_config``), all with defaults, units and ranges."""
    cat = console.catalogue
    return {"patient": PatientIn.model_json_schema(), "session": SessionIn.model_json_schema(),
            "session_config": json_schema(SessionConfig, cat),
            "runtime_config": json_schema(RuntimeConfig, cat)}
