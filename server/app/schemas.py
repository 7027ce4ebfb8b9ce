"""The API's request and response models (pydantic): what a client may send, and its units.

Every request model forbids unknown fields and NaN/inf, so a typo or a NaN is refused with
its field named in the 422 ``loc`` before anything is stored. Units are in the field names
where they are not SI-obvious (``_deg`` for the clinical angles clinicians read and enter;
everything else SI: m, kg, s, N·m).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from exocore.anthropometry import BodyMeasurements
from exocore.validation import ConfigError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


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


class UserIn(Strict):
    username: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=10, max_length=200)
    role: Literal["admin", "therapist"] = "therapist"
    clinic_id: int = Field(ge=1)


class UserPatch(Strict):
    password: str | None = Field(None, min_length=10, max_length=200)
    disabled: bool | None = None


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
    hip: JointRom | None = None
    knee: JointRom | None = None
    ankle: JointRom | None = None


class TorqueCaps(Strict):
    """Per-patient torque caps [N·m] (None: the actuator's); never above the actuator's."""

    hip: float | None = Field(None, gt=0.0, le=500.0)
    knee: float | None = Field(None, gt=0.0, le=500.0)
    ankle: float | None = Field(None, gt=0.0, le=500.0)


class PatientIn(Strict):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$",
                      description="pseudonymous code, unique in the clinic")
    name: str | None = Field(None, max_length=120, description="optional real name")
    birth_year: int | None = Field(None, ge=1900, le=2100)
    sex: Literal["male", "female"] = "male"
    height_m: float = Field(1.75, ge=1.0, le=2.3, description="[m] body height")
    mass_kg: float = Field(75.0, ge=20.0, le=250.0, description="[kg] body mass")
    affected_side: Literal["left", "right", "both"] = "right"
    diagnosis: str | None = Field(None, max_length=200)
    acl_grade: int | None = Field(None, ge=1, le=3, description="ACL injury grade 1–3")
    thigh_m: float | None = Field(None, ge=0.2, le=0.65, description="[m] thigh length")
    shank_m: float | None = Field(None, ge=0.2, le=0.65, description="[m] shank (calf) length")
    foot_m: float | None = Field(None, ge=0.12, le=0.35, description="[m] foot length")
    rom: RomSet = Field(default_factory=lambda: RomSet())
    gait_amplitude: float = Field(0.6, ge=0.0, le=1.0, description="gait amplitude A [-]")
    gait_period_s: float | None = Field(None, ge=0.5, le=30.0, description="[s] gait period")
    acl_cycle_s: float | None = Field(None, ge=1.0, le=120.0, description="[s] ACL cycle")
    acl_repetitions: int = Field(3, ge=1, le=1000)
    torque_caps: TorqueCaps = Field(default_factory=lambda: TorqueCaps())

    @field_validator("mass_kg")
    @classmethod
    def _plausible_body(cls, v: float, info: ValidationInfo) -> float:
        # The core's anthropometry judges mass and height together (de Leva's tables).
        try:
            BodyMeasurements(v, info.data.get("height_m", 1.75), info.data.get("sex", "male"))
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
class SimulatorIn(Strict):
    position_noise: float = Field(2e-4, ge=0.0, le=0.1, description="[rad] encoder noise")
    seed: int = Field(0, ge=0, le=2**53)
    settle: bool = True
    faults: list[dict[str, Any]] = Field(default_factory=list,
                                         description="fault injections (exoconsole faults)")


class SessionIn(Strict):
    patient_id: int = Field(ge=1)
    routine: Literal["acl", "gait", "custom"] = "acl"
    custom_routine_id: int | None = Field(
        None, ge=1, le=2**62, description="routine 'custom': one of the patient's uploaded "
                                          "routines (GET /patients/{id}/routines)")
    controller: str | None = Field(None, max_length=32, description="default: the routine's")
    gains: dict[str, float | bool | list[float]] = Field(default_factory=dict)
    legs: Literal["left", "right", "both"] | None = Field(
        None, description="default: the patient's affected side")
    device: Literal["sim", "knee_ankle", "emulated_rig"] = Field(
        "sim", description="sim (the simulated leg), knee_ankle (the hardware) or "
                           "emulated_rig (an emulated knee, the MX-106 on hardware.ankle.port)")
    pace: Literal["realtime", "fast"] = "realtime"
    duration_s: float | None = Field(None, gt=0.0, le=36000.0,
                                     description="[s] routine duration (else repetitions)")
    repetitions: int | None = Field(None, ge=1, le=1000)
    simulator: SimulatorIn = Field(default_factory=lambda: SimulatorIn())
    hardware: dict[str, Any] | None = Field(None, description="the knee_ankle or "
                                                              "emulated_rig bridge's "
                                                              "configuration")
    options: dict[str, Any] = Field(default_factory=dict,
                                    description="further SessionConfig fields (advanced)")
    limits: dict[str, Any] = Field(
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
        description="every limit broken: the core's (exocore.preview.preview_limits, "
                    "source 'core') and the closed loop's (source 'simulation')")
    warnings: list[dict[str, Any]] = Field(
        default_factory=list, description="the core's near-limit predictions (do not fail)")
    not_predicted: list[str] = Field(default_factory=list,
                                     description="what the core's prediction leaves out")
    joints: dict[str, dict[str, Any]]
    duration_s: float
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


class SessionPage(BaseModel):
    items: list[SessionOut]
    total: int
    offset: int
    limit: int


class SessionPatch(Strict):
    notes: str | None = Field(None, max_length=20000)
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
    state: str | None
    status: str
