"""From a stored patient profile and a session request to the runtime's exact configuration.

The API takes the same documents the CLI takes, and plans them on the same path: the body
becomes the core's :class:`~exocore.service.SessionRequest`, the stored profile its
:class:`~exocore.session.patient.PatientProfile`, and :func:`~exocore.service.plan_runtime`
builds and checks the :class:`~exocore.runtime.session_runtime.RuntimeConfig` (its decisions:
the profile's lengths, ROM and caps, the default controller and legs, a bilateral request
on a one-leg device). What is the API's own is here: the custom routine the router resolved
for the patient and the ``device`` names (the 422 ``loc`` of the core's dotted
:class:`ConfigError` field is :func:`server.app.core.errors.error_loc`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

from exocore.catalogue import Catalogue
from exocore.runtime.session_runtime import RuntimeConfig, bridge_period
from exocore.service import MANAGED_FIELDS, SessionRequest, plan_runtime
from exocore.session.patient import ROUTINE_JOINTS, PatientProfile
from exocore.session.patient import ROUTINE_LINKS as _CORE_LINKS
from exocore.validation import ConfigError

__all__ = ["MANAGED_FIELDS", "ROUTINE_JOINTS", "ROUTINE_LINKS", "PlannedSession", "config_hash",
           "plan_session"]

#: The API's device names → the runtime's bridges.
DEVICE_BRIDGES = {"sim": "simulator", "knee_ankle": "knee_ankle", "emulated_rig": "emulated_rig",
                  "gait_hip_knee": "gait_hip_knee", "emulated_gait_rig": "emulated_gait_rig"}
#: The stored profile's fields that set each routine's device links (``shank_m``…).
ROUTINE_LINKS = {routine: tuple(f"{name}_m" for name in names)
                 for routine, names in _CORE_LINKS.items()}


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


def config_hash(runtime: RuntimeConfig) -> str:
    """What a preview vouches for: the session (patient model, routine, controller, gains),
    the limits and the control period the preview rehearsed it at (the bridge's:
    :func:`exocore.runtime.session_runtime.bridge_period`) — not the bridge or the pace as
    such. A preview at the simulator's 1 kHz does not vouch for the same session on a
    bridge whose bus allows 6 ms: a controller's tracking can differ, and did."""
    doc = {"session": runtime.session.to_dict(), "limits": runtime.limits.to_dict(),
           "period": bridge_period(runtime)}
    text = json.dumps(doc, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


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
    device = request.get("device", "sim")
    if request.get("pace") == "fast" and device != "sim":
        raise ConfigError("pace", "pace 'fast' runs only on the simulator (device 'sim')")
    wanted = SessionRequest(
        routine=routine, controller=request.get("controller"),
        gains=request.get("gains") or {}, legs=request.get("legs"),
        repetitions=request.get("repetitions"), duration=request.get("duration_s"),
        routine_table=None if custom is None else custom["angle_table"],
        options=request.get("options") or {}, limits=request.get("limits") or {},
        bridge=DEVICE_BRIDGES.get(device, device), pace=request.get("pace", "realtime"),
        simulator=request.get("simulator") or {}, hardware=request.get("hardware"),
        gait_hardware=request.get("gait_hardware"))
    plan = plan_runtime(wanted, PatientProfile.from_document(profile), catalogue)
    return PlannedSession(plan.runtime, plan.legs_requested, plan.legs_run, plan.note,
                          config_hash(plan.runtime))
