"""Start on hardware, in headless Chromium on a real server and a real SQLite file: the
new-session form offers the hip–knee gait exoskeleton's emulated rig with both legs, its start
waits for a passing preview of the exact configuration, and the session then runs on the gait
bridge's own code (one CANopen bus, four CiA 402 drives, eight AMT20s) against the emulated
drives and encoders, to its end, recorded like any other."""

from __future__ import annotations

import json
import time
import warnings
from typing import Any

from playwright.sync_api import Page

from tests.support.console import (
    RETRY_PAUSE_S,
    START_ATTEMPTS,
    STARTED,
    TIMING_FAULTS,
    Served,
    api,
    end_started,
    machine_cannot_keep_time,
    set_up_and_sign_in,
    wait_state,
)

#: [s] the routine: short, the rig runs in real time
SHORT_S = 4.0


def _get(page: Page, path: str) -> Any:
    answer = api(page, "GET", path)
    assert answer["status"] == 200, answer
    return json.loads(answer["body"])


def test_a_patient_for_the_gait_exoskeleton(served: Served, page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic H")
    made = api(page, "POST", "/patients", {"code": "H-001", "height_m": 1.72, "mass_kg": 70.0,
                                           "affected_side": "both"})
    assert made["status"] == 201, made
    page.goto(served.base + f"/#/patients/{json.loads(made['body'])['id']}")
    page.wait_for_selector("h1:has-text('Patient H-001')")


def _form(page: Page) -> None:
    """The new-session form for a short bilateral gait session on the emulated gait rig,
    its preview passed: the hardware start waits for it."""
    page.click("a:has-text('New session')")
    page.wait_for_selector("#session-form")
    page.select_option("#f-routine", "gait")
    page.select_option("#f-device", "emulated_gait_rig")
    options = page.eval_on_selector_all("#f-legs option", "els => els.map((o) => o.value)")
    assert sorted(options) == ["both", "left", "right"]  # a bilateral device
    page.select_option("#f-legs", "both")
    page.fill("#f-duration_s", f"{SHORT_S:g}")
    assert page.text_content("#start-button") == "Start on hardware"
    assert page.is_disabled("#start-button")  # no preview of this configuration yet
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    assert "Passed" in (page.text_content("#preview-result") or ""), \
        page.text_content("#preview")
    assert page.is_enabled("#start-button")


def test_start_on_hardware_runs_a_bilateral_gait_session_on_the_emulated_rig(page: Page
                                                                            ) -> None:
    patient = page.url  # the patient's page, from the test before
    try:
        for attempt in range(START_ATTEMPTS):
            if attempt:  # a session the machine's timing stopped, as the live tests retry
                time.sleep(RETRY_PAUSE_S)
                page.goto(patient)
                page.wait_for_selector("a:has-text('New session')")
            _form(page)
            page.click("#start-button")
            page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
            sid = int(page.url.split("/sessions/")[1].split("/")[0])
            STARTED.append(sid)
            wait_state(page, ("finished", "faulted"), 90.0)
            row = _get(page, f"/sessions/{sid}")
            if row["status"] == "finished" or row.get("fault") not in TIMING_FAULTS:
                break
            warnings.warn(f"session {sid} faulted on timing ({row['fault']}); attempt "
                          f"{attempt + 1} of {START_ATTEMPTS}", stacklevel=2)
        else:
            machine_cannot_keep_time(f"no session kept its timing in {START_ATTEMPTS} "
                                     "attempts")
        assert row["status"] == "finished", (row.get("fault"), row.get("fault_message"))
        assert row["device"] == "emulated_gait_rig" and row["legs_run"] == "both"
        assert row["fault"] in (None, "none"), row
        # recorded like any other session: both legs' samples, the torque on, then off
        recorded = _get(page, f"/sessions/{sid}/samples?channels=torque_on,q")["legs"]
        assert set(recorded) == {"left", "right"}
        for leg in recorded.values():
            assert max(leg["torque_on"]) == 1 and leg["torque_on"][-1] == 0
    finally:
        end_started(page)
