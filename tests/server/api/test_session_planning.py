"""The API plans sessions on the core's path: the stored profile read as the core's
PatientProfile, the request as its SessionRequest, the profile form's defaults the core's."""

from __future__ import annotations

import pytest

from exocore.service import SessionRequest, plan_runtime, routine_controller
from exocore.session import DEFAULT_CONTROLLER, ROUTINE_DEVICES
from exocore.session.patient import DEFAULT_PROFILE, PatientProfile
from server.app.core.schemas import PatientIn
from server.app.services.session_configs import plan_session
from tests.exocore.test_planning import STORED


def test_the_profile_form_defaults_are_the_cores() -> None:
    """Written once: the server's profile form takes its defaults from DEFAULT_PROFILE."""
    assert PatientProfile.from_document(PatientIn(code="x").model_dump()) == DEFAULT_PROFILE

@pytest.mark.parametrize("routine", ["acl", "gait"])
def test_an_unnamed_controller_is_the_routines_default_on_every_path(routine: str) -> None:
    assert routine_controller(routine, None) == DEFAULT_CONTROLLER[routine]
    assert routine_controller(routine, "pd") == "pd"
    script = plan_runtime(SessionRequest(routine=routine))
    api = plan_session(STORED, {"routine": routine})
    assert script.runtime.session.controller == api.runtime.session.controller \
        == DEFAULT_CONTROLLER[routine]

def test_the_api_plans_the_profile_the_core_reads() -> None:
    planned = plan_session(STORED, {"routine": "acl", "legs": "left"})
    direct = plan_runtime(SessionRequest(routine="acl", legs="left"),
                          PatientProfile.from_document(STORED))
    assert planned.runtime == direct.runtime
    s = planned.runtime.session
    assert (s.repetitions, s.cycle_duration, s.legs) == (4, 14.0, "left")
    assert s.patient.link_lengths == (0.40, 0.26)
    assert planned.runtime.limits.torque_cap == (9.0, ROUTINE_DEVICES["acl"].torque_limits[1])


def test_a_preview_vouches_for_the_period_it_rehearsed_not_the_bridge_or_the_pace() -> None:
    gait = {"routine": "gait", "legs": "both", "options": {"plant": "sea"}}
    sim = plan_session(STORED, gait)
    fast = plan_session(STORED, {**gait, "pace": "fast"})
    rig = plan_session(STORED, {**gait, "device": "emulated_gait_rig"})
    hardware = plan_session(STORED, {**gait, "device": "gait_hip_knee"})
    assert sim.config_hash == fast.config_hash  # the same session at the same 1 kHz
    # the rig's 6 ms and the hardware's 5.3 ms are other rehearsals than the simulator's
    assert len({sim.config_hash, rig.config_hash, hardware.config_hash}) == 3
