"""One planning path: a typed request and the patient's profile → the checked runtime
configuration (exocore.service.plan_runtime), the same for every front end."""

from __future__ import annotations

import math

import pytest

from exocore.runtime.session_runtime import OneLegDeviceError
from exocore.service import SessionRequest, leg_names, plan_runtime
from exocore.session import ROUTINE_DEVICES, Patient, SessionConfig
from exocore.session.patient import DEFAULT_PROFILE, ROUTINE_JOINTS, PatientProfile
from exocore.session.plan import build_session
from exocore.validation import ConfigError

STORED = {"mass_kg": 82.0, "height_m": 1.83, "sex": "female", "affected_side": "both",
          "diagnosis": "ACL reconstruction", "acl_grade": 2, "birth_year": 1980,
          "thigh_m": 0.42, "shank_m": 0.40, "foot_m": 0.26,
          "rom": {"knee": {"min_deg": -2.0, "max_deg": 110.0},
                  "ankle": {"min_deg": -15.0, "max_deg": 25.0},
                  "hip": {"min_deg": -10.0, "max_deg": 70.0}},
          "torque_caps": {"knee": 9.0, "ankle": 500.0}, "gait_amplitude": 0.45,
          "gait_period_s": 2.5, "acl_cycle_s": 14.0, "acl_repetitions": 4}


def test_a_stored_profile_is_read_into_si_and_its_clinical_only_fields_left_out() -> None:
    p = PatientProfile.from_document(STORED)
    assert (p.body_mass, p.height, p.sex, p.affected_side) == (82.0, 1.83, "female", "both")
    assert p.knee_rom == pytest.approx((math.radians(-2.0), math.radians(110.0)))
    assert p.session_patient("acl")["link_lengths"] == (0.40, 0.26)  # (calf, foot)
    assert p.session_patient("gait")["link_lengths"] == (0.42, 0.40)  # (thigh, shank)
    assert p.session_patient("gait")["rom_min"] == pytest.approx(
        (math.radians(-10.0), math.radians(-2.0)))
    # A cap above the actuator's is the actuator's; an uncapped joint is the actuator's.
    act = tuple(ROUTINE_DEVICES["acl"].torque_limits)
    assert p.torque_cap("acl", act) == (9.0, act[1])
    assert PatientProfile.from_document({}) == DEFAULT_PROFILE


def test_lengths_with_one_side_missing_fall_back_to_the_core_default() -> None:
    p = PatientProfile.from_document({"thigh_m": 0.45})
    assert p.session_patient("gait")["link_lengths"] is None  # no shank
    assert p.session_patient("acl")["rom_min"] is None  # no ROM measured at all


@pytest.mark.parametrize("routine", ["acl", "gait"])
def test_a_measured_joint_rom_applies_when_the_devices_other_joint_has_none(
        routine: str) -> None:
    """The knee measured 5–95°, the hip and ankle not: every session of either device runs
    the knee inside 5–95°, the other joint inside the device's own ROM."""
    p = PatientProfile.from_document({"rom": {"knee": {"min_deg": 5.0, "max_deg": 95.0}}})
    doc = p.session_patient(routine)
    knee = ROUTINE_JOINTS[routine].index("knee")
    other = ROUTINE_DEVICES[routine].joints[1 - knee]
    assert (doc["rom_min"][knee], doc["rom_max"][knee]) == pytest.approx(
        (math.radians(5.0), math.radians(95.0)))
    assert (doc["rom_min"][1 - knee], doc["rom_max"][1 - knee]) == (other.rom_min,
                                                                   other.rom_max)
    # the plan's effective ROM: the knee's usable range inside 5–95° less the margin
    config = SessionConfig(routine=routine, patient=Patient(**doc))  # type: ignore[arg-type]
    leg = build_session(config).legs[0]
    usable = ROUTINE_DEVICES[routine].joints[knee].model_rom(
        math.radians(5.0) + config.rom_margin, math.radians(95.0) - config.rom_margin)
    assert (leg.rom_low[knee], leg.rom_high[knee]) == pytest.approx(usable)


@pytest.mark.parametrize(("doc", "field", "words"), [
    ({"mass_kg": 5.0}, "body_mass", "20 to 250 kg"),
    ({"affected_side": "up"}, "affected_side", "'left', 'right', 'both'"),
    ({"rom": {"knee": {"min_deg": 50.0, "max_deg": 10.0}}}, "knee_rom", "below"),
    ({"acl_repetitions": 0}, "acl_repetitions", "1 to 1000"),
    ({"torque_caps": {"hip": 900.0}}, "hip_torque_cap", "500"),
])
def test_a_bad_profile_is_refused_naming_the_field_and_its_range(doc: dict, field: str,
                                                                 words: str) -> None:
    with pytest.raises(ConfigError) as err:
        PatientProfile.from_document(doc)
    assert err.value.field == field and words in str(err.value)


def test_a_bilateral_request_on_a_one_leg_device_runs_the_profiles_leg_and_says_why() -> None:
    right = {**STORED, "affected_side": "both"}
    plan = plan_runtime(SessionRequest(routine="acl", bridge="knee_ankle"),
                        PatientProfile.from_document(right))
    assert (plan.legs_requested, plan.legs_run, plan.legs) == ("both", "right", ("right",))
    assert plan.note is not None and "knee_ankle bridge drives one leg" in plan.note
    assert "not yet" not in plan.note
    # Without a profile nobody names the leg: the device's refusal, by its type.
    with pytest.raises(OneLegDeviceError) as err:
        plan_runtime(SessionRequest(routine="acl", legs="both", bridge="knee_ankle"))
    assert err.value.field == "session.legs"
    assert leg_names("both") == ("left", "right") and leg_names("left") == ("left",)


def test_the_torque_caps_come_from_the_profile_only_when_there_is_one() -> None:
    with pytest.raises(ConfigError) as err:
        plan_runtime(SessionRequest(limits={"torque_cap": [5.0, 5.0]}),
                     PatientProfile.from_document(STORED))
    assert err.value.field == "limits.torque_cap"
    script = plan_runtime(SessionRequest(limits={"torque_cap": [5.0, 4.0]}))
    assert script.runtime.limits.torque_cap == (5.0, 4.0)


def test_options_may_not_set_what_the_request_or_the_profile_sets() -> None:
    with pytest.raises(ConfigError) as err:
        plan_runtime(SessionRequest(options={"repetitions": 9}))
    assert err.value.field == "options.repetitions"


def test_the_fast_pace_runs_on_the_simulator_only_and_leaves_once_latched() -> None:
    with pytest.raises(ConfigError) as err:
        plan_runtime(SessionRequest(pace="fast", bridge="knee_ankle"))
    assert err.value.field == "pace"
    fast = plan_runtime(SessionRequest(pace="fast")).runtime
    assert fast.loop.exit_when_latched and fast.ring_seconds > 10.0
    assert not plan_runtime(SessionRequest()).runtime.loop.exit_when_latched
