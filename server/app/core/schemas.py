"""The API's request and response models (pydantic): what a client may send, and its units.

Every request model forbids unknown fields and NaN/inf, so a typo or a NaN is refused with
its field named in the 422 ``loc`` before anything is stored. Units are in the field names
where they are not SI-obvious (``_deg`` for the clinical angles clinicians read and enter;
everything else SI: m, kg, s, N·m).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetCoreSchemaHandler,
    GetPydanticSchema,
    ValidationInfo,
    field_validator,
)
from pydantic_core import CoreSchema
from pydantic_core import core_schema as cs

from exocore.anthropometry import BodyMeasurements
from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig
from exocore.bridges.simulated import SimulatorBridgeConfig
from exocore.config import json_schema
from exocore.runtime.session_runtime import LimitOverrides
from exocore.service import MANAGED_FIELDS
from exocore.session import SessionConfig
from exocore.session.patient import DEFAULT_PROFILE
from exocore.validation import ConfigError

#: The largest id a body may name (SQLite's rowid is a signed 64-bit integer).
MAX_ID = 2**63 - 1


class Strict(BaseModel):
    """A request document. Strict: pydantic's lax mode reads ``true`` as 1 for a number
    and ``1`` as ``True`` for a flag, so a client's type error would be stored as a value
    it never meant; strict refuses it with the field named. (An integer is still a valid
    float: JSON has one number type.)"""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


# -- setup, auth, users --------------------------------------------------------------------
class SetupIn(Strict):
    token: str = Field(min_length=1, max_length=200)
    clinic: str = Field(min_length=1, max_length=120)
    username: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=10, max_length=200)


class SetupStatus(BaseModel):
    needed: bool
    notice: str


class LoginIn(Strict):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=200)


class Me(BaseModel):
    id: int
    username: str
    role: str
    clinic_id: int
    clinic: str
    via: str
    csrf_token: str | None = None
    notice: str


class TokenIn(Strict):
    name: str = Field(min_length=1, max_length=80)


class TokenOut(BaseModel):
    id: int
    name: str
    created_at: float
    revoked_at: float | None = None
    token: str | None = Field(None, description="shown once, at creation")


#: The roles (docs/security.md): a therapist works with their clinic's patients; a clinic
#: admin also manages their clinic's users, tokens and audit; the system administrator (the
#: account made at setup) creates clinics and manages users and audit across clinics.
Role = Literal["therapist", "admin", "system"]


class UserIn(Strict):
    username: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=10, max_length=200)
    role: Role = "therapist"
    clinic_id: int | None = Field(None, ge=1, le=2**63 - 1,
                                  description="default: the administrator's own clinic "
                                              "(a clinic admin may name only their own)")


class UserPatch(Strict):
    password: str | None = Field(None, min_length=10, max_length=200)
    disabled: bool | None = None
    role: Role | None = None


class UserOut(BaseModel):
    id: int
    clinic_id: int
    username: str
    role: str
    disabled: bool
    created_at: float


class ClinicIn(Strict):
    name: str = Field(min_length=1, max_length=120)


class ClinicOut(BaseModel):
    id: int
    name: str
    created_at: float


class AuditOut(BaseModel):
    id: int
    at: float
    user_id: int | None
    action: str
    object_type: str
    object_id: int | None
    detail: dict[str, Any]


class AuditPage(BaseModel):
    items: list[AuditOut]
    total: int


# -- patients ------------------------------------------------------------------------------
class JointRom(Strict):
    """A measured ROM [°, clinical]: it may exceed the device's (the effective ROM is the
    intersection)."""

    min_deg: float = Field(ge=-180.0, le=180.0)
    max_deg: float = Field(ge=-180.0, le=180.0)

    @field_validator("max_deg")
    @classmethod
    def _above_min(cls, v: float, info: ValidationInfo) -> float:
        lo = info.data.get("min_deg")
        if lo is not None and not v > lo:
            raise ValueError(f"max_deg ({v:g}°) must be above min_deg ({lo:g}°)")
        return v


class RomSet(Strict):
    """The patient's measured range of motion per joint [°, clinical]."""

    model_config = ConfigDict(title="Measured range of motion")

    hip: JointRom | None = None
    knee: JointRom | None = None
    ankle: JointRom | None = None


class TorqueCaps(Strict):
    """Per-patient torque caps [N·m] (None: the actuator's); never above the actuator's."""

    model_config = ConfigDict(title="Torque caps")

    hip: float | None = Field(None, gt=0.0, le=500.0)
    knee: float | None = Field(None, gt=0.0, le=500.0)
    ankle: float | None = Field(None, gt=0.0, le=500.0)


class PatientIn(Strict):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$",
                      description="pseudonymous code, unique in the clinic")
    name: str | None = Field(None, max_length=120, description="optional real name")
    birth_year: int | None = Field(None, ge=1900, le=2100)
    # The defaults are the core's (DEFAULT_PROFILE), written once there.
    sex: Literal["male", "female"] = DEFAULT_PROFILE.sex
    height_m: float = Field(DEFAULT_PROFILE.height, ge=1.0, le=2.3, description="[m] body height")
    mass_kg: float = Field(DEFAULT_PROFILE.body_mass, ge=20.0, le=250.0,
                           description="[kg] body mass")
    affected_side: Literal["left", "right", "both"] = DEFAULT_PROFILE.affected_side
    diagnosis: str | None = Field(None, max_length=200)
    acl_grade: int | None = Field(None, ge=1, le=3, description="ACL injury grade 1–3")
    thigh_m: float | None = Field(None, ge=0.2, le=0.65, description="[m] thigh length")
    shank_m: float | None = Field(None, ge=0.2, le=0.65, description="[m] shank (calf) length")
    foot_m: float | None = Field(None, ge=0.12, le=0.35, description="[m] foot length")
    rom: RomSet = Field(default_factory=lambda: RomSet())
    gait_amplitude: float = Field(DEFAULT_PROFILE.gait_amplitude, ge=0.0, le=1.0,
                                  description="gait amplitude A [-]")
    gait_period_s: float | None = Field(None, ge=0.5, le=30.0, description="[s] gait period")
    acl_cycle_s: float | None = Field(None, ge=1.0, le=120.0, description="[s] ACL cycle")
    acl_repetitions: int = Field(DEFAULT_PROFILE.acl_repetitions, ge=1, le=1000)
    torque_caps: TorqueCaps = Field(default_factory=lambda: TorqueCaps())

    @field_validator("mass_kg")
    @classmethod
    def _plausible_body(cls, v: float, info: ValidationInfo) -> float:
        # The core's anthropometry judges mass and height together (de Leva's tables).
        try:
            BodyMeasurements(v, info.data.get("height_m", DEFAULT_PROFILE.height),
                             info.data.get("sex", DEFAULT_PROFILE.sex))
        except ConfigError as err:
            raise ValueError(str(err)) from None
        return v


class PatientOut(BaseModel):
    id: int
    clinic_id: int
    code: str
    name: str | None
    version: int
    archived: bool
    created_at: float
    updated_at: float
    profile: dict[str, Any]


class PatientPage(BaseModel):
    items: list[PatientOut]
    total: int
    offset: int
    limit: int


class PatientVersion(BaseModel):
    version: int
    profile: dict[str, Any]
    changed_by: int | None
    changed_at: float


# -- sessions ------------------------------------------------------------------------------
def core_section(name: str, schema: dict[str, Any]) -> GetPydanticSchema:
    """For ``Annotated[dict[str, Any], core_section(...)]``: a free-form object the core
    validates (its ``from_dict``: a ConfigError names the field, a 422), published in the
    OpenAPI as the component ``name`` with the core's own declared fields, units and ranges
    (``schema``), so clients and fuzzers see them."""
    published = {k: v for k, v in schema.items() if k != "x-controllers"}

    def core(source: Any, handler: GetCoreSchemaHandler) -> CoreSchema:
        inner = cs.dict_schema(keys_schema=cs.str_schema(), values_schema=cs.any_schema())
        return {**inner, "ref": name,
                "metadata": {"pydantic_js_functions": [lambda _c, _h: dict(published)]}}

    return GetPydanticSchema(core)


def _without(schema: dict[str, Any], names: frozenset[str] | set[str]) -> dict[str, Any]:
    """``schema`` without the properties ``names`` (set elsewhere in the request)."""
    props = {k: v for k, v in schema["properties"].items() if k not in names}
    out = {**schema, "properties": props}
    if "required" in out:
        out["required"] = [r for r in out["required"] if r not in names]
    return out


_FAULT = json_schema(SimulatorBridgeConfig)["properties"]["faults"]["items"]
SessionOptions = Annotated[dict[str, Any], core_section("SessionOptions", {
    **_without(json_schema(SessionConfig), MANAGED_FIELDS), "title": "SessionOptions",
    "description": "further SessionConfig fields (the core's; the request's own fields and "
                   "the patient profile set the others)"})]
SessionLimits = Annotated[dict[str, Any], core_section("LimitOverrides", {
    **_without(json_schema(LimitOverrides), {"torque_cap"}),
    "description": "the supervisor's limits (the core's LimitOverrides; torque caps come "
                   "from the patient profile's torque_caps)"})]
HardwareConfig = Annotated[dict[str, Any], core_section(
    "KneeAnkleHardwareConfig", json_schema(KneeAnkleHardwareConfig))]
GaitHardwareConfig = Annotated[dict[str, Any], core_section(
    "GaitHipKneeHardwareConfig", json_schema(GaitHipKneeHardwareConfig))]
FaultInjection = Annotated[dict[str, Any], core_section("FaultInjection", _FAULT)]


class SimulatorIn(Strict):
    position_noise: float = Field(2e-4, ge=0.0, le=0.1, description="[rad] encoder noise")
    seed: int = Field(0, ge=0, le=2**53)
    settle: bool = True
    faults: list[FaultInjection] = Field(default_factory=list,
                                         description="fault injections (exoconsole faults)")


class SessionIn(Strict):
    patient_id: int = Field(ge=1, le=MAX_ID, description="the patient's id (1 to 2^63 - 1)")
    routine: Literal["acl", "gait", "custom"] = "acl"
    custom_routine_id: int | None = Field(
        None, ge=1, le=MAX_ID, description="routine 'custom': one of the patient's uploaded "
                                          "routines (GET /patients/{id}/routines)")
    controller: str | None = Field(None, max_length=32, description="default: the routine's")
    gains: dict[str, float | bool | list[float]] = Field(default_factory=dict)
    legs: Literal["left", "right", "both"] | None = Field(
        None, description="default: the patient's affected side")
    device: Literal["sim", "knee_ankle", "emulated_rig", "gait_hip_knee",
                    "emulated_gait_rig"] = Field(
        "sim", description="sim (the simulated leg), knee_ankle (the knee–ankle hardware), "
                           "emulated_rig (an emulated knee, the MX-106 on hardware.ankle.port), "
                           "gait_hip_knee (the hip–knee gait exoskeleton's hardware) or "
                           "emulated_gait_rig (its emulated drives and encoders)")
    pace: Literal["realtime", "fast"] = "realtime"
    duration_s: float | None = Field(None, gt=0.0, le=36000.0,
                                     description="[s] routine duration (else repetitions)")
    repetitions: int | None = Field(None, ge=1, le=1000)
    simulator: SimulatorIn = Field(default_factory=lambda: SimulatorIn())
    hardware: HardwareConfig | None = Field(None, description="the knee_ankle or "
                                                              "emulated_rig bridge's "
                                                              "configuration")
    gait_hardware: GaitHardwareConfig | None = Field(
        None, description="the gait_hip_knee or emulated_gait_rig bridge's configuration")
    options: SessionOptions = Field(default_factory=dict,
                                    description="further SessionConfig fields (advanced)")
    limits: SessionLimits = Field(
        default_factory=dict,
        description="the supervisor's limits for this session, as the core's LimitOverrides "
                    "(advanced; units and ranges: runtime_config.limits in GET "
                    "/api/v1/schema); not torque_cap, which comes from the patient's "
                    "torque_caps. A hardware start needs a passing preview with the same "
                    "limits")
    start: bool = Field(True, description="send 'start' once the loop is ready")


class PreviewOut(BaseModel):
    id: int
    passed: bool
    config_hash: str
    legs_run: list[str]
    bilateral_note: str | None
    violations: list[dict[str, Any]] = Field(
        description="every limit broken: the core's (exocore.limits_preview.preview_limits, "
                    "source 'core') and the closed loop's (source 'simulation')")
    warnings: list[dict[str, Any]] = Field(
        default_factory=list, description="the core's near-limit predictions (do not fail)")
    not_predicted: list[str] = Field(default_factory=list,
                                     description="what the core's prediction leaves out")
    joints: dict[str, dict[str, Any]]
    duration_s: float
    period_s: float = Field(description="[s] the control period rehearsed: the one the "
                                        "session's bridge runs at (the simulator's dt, or "
                                        "what a hardware bus and its encoders allow)")
    metrics: dict[str, Any]


class SessionOut(BaseModel):
    id: int
    patient_id: int
    status: str
    routine: str
    device: str
    pace: str
    legs_requested: str
    legs_run: str
    bilateral_note: str | None = None
    config_hash: str
    software_version: str
    preview_id: int | None
    rate_hz: float | None
    created_at: float
    started_at: float | None
    ended_at: float | None
    fault: str | None
    fault_message: str | None
    stop_category: str | None
    skipped_periods: int | None
    metrics: dict[str, Any] | None
    outcome: dict[str, Any] | None
    notes: str
    pain_score: int | None
    comfort_score: int | None
    config: dict[str, Any]
    live: dict[str, Any] | None = None
    station: str | None = Field(None, description="the station (EXO_STATION_ID) that runs "
                                "the session, the only one that commands it (null: recorded "
                                "before stations were, by this database's embedded console)")


class SessionPage(BaseModel):
    items: list[SessionOut]
    total: int
    offset: int
    limit: int


class SessionPatch(Strict):
    # Not nullable: the notes column is text (absent: unchanged; "": cleared).
    notes: str = Field("", max_length=20000, description="absent: unchanged; '' clears")
    pain_score: int | None = Field(None, ge=0, le=10, description="0 (none) to 10")
    comfort_score: int | None = Field(None, ge=0, le=10, description="0 to 10 (best)")


class MarkerIn(Strict):
    label: str = Field(min_length=1, max_length=200)
    t: float | None = Field(None, ge=0.0, le=36000.0, description="[s] session time "
                                                                  "(default: now)")


class EventOut(BaseModel):
    id: int
    at: float
    t: float | None
    kind: str
    detail: dict[str, Any]
    user_id: int | None


class CommandOut(BaseModel):
    id: int
    command: str
    state: str | None = Field(description="the loop's own state when the command was answered "
                              "(the live socket's state follows the samples, behind it)")
    status: str
