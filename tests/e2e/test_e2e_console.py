"""The console end to end in headless Chromium, against `exoconsole serve` with a real
SQLite file: the first admin, login, a patient (a bad value refused at its field, nothing
saved), the session form with its preview (a hardware start disabled until it passes), a custom
routine's upload (a bad file refused at its line and column, nothing stored; a good one
selectable and previewed), a simulated session started from the form at the fast pace, replay
with the scrubber moving the 3D pose, the ROM reached on the progress chart, CSV export, the
printed report, a tablet layout, and axe-core on each screen.

Nothing here depends on the machine keeping a 1 kHz loop on time (that is
tests/e2e/test_e2e_live.py). The tests run in file order and share one server, browser and page,
as a therapist's afternoon would; screenshots land in ``screenshots/`` (gitignored).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time

import numpy as np
import pytest
from playwright.sync_api import Page

from tests.support.browser import pixels
from tests.support.console import (
    ADMIN,
    SCREENSHOTS,
    Served,
    api,
    serious_violations,
    session_form,
    shot,
    viewer_canvas,
    wait_changed,
    wait_drawn,
)


def test_set_up_the_first_administrator(served: Served, page: Page) -> None:
    token = served.setup_token
    assert token, "a fresh console has a one-time setup link"
    page.goto(f"{served.base}/setup?token={token}")
    page.wait_for_selector("#setup-title")
    assert page.input_value("#f-token") == token
    page.fill("#f-clinic", "Clinic A")
    page.fill("#f-username", ADMIN[0])
    page.fill("#f-password", "short")
    page.click("button[type=submit]")
    page.wait_for_selector("#f-password-error:not(:empty)")
    shot(page, "01-setup-error")
    assert "10" in page.text_content("#f-password-error")  # type: ignore[operator]
    page.fill("#f-password", ADMIN[1])
    page.click("button[type=submit]")
    page.wait_for_selector("h1:has-text('Patients')")
    assert json.loads(api(page, "GET", "/setup")["body"])["needed"] is False
    assert serious_violations(page) == []


def test_log_out_and_in(served: Served, page: Page) -> None:
    page.click("#logout")
    page.wait_for_selector("#login-title")
    page.fill("#f-username", ADMIN[0])
    page.fill("#f-password", "wrong password!")
    page.click("button[type=submit]")
    page.wait_for_selector(".error[role=alert]:not([hidden])")
    shot(page, "02-login-error")
    assert serious_violations(page) == []
    page.fill("#f-password", ADMIN[1])
    page.click("button[type=submit]")
    page.wait_for_selector("h1:has-text('Patients')")
    shot(page, "03-patients-empty")


def test_create_a_patient_bad_value_shown_at_its_field_and_nothing_saved(
        served: Served, page: Page) -> None:
    page.click("a:has-text('New patient')")
    page.wait_for_selector("#patient-form")
    page.fill("#f-code", "P-001")
    page.fill("#f-height_m", "2.9")  # the schema allows 1.0 … 2.3 m
    # checked as you type (the client's own message) …
    assert "allowed" in page.text_content("#f-height_m-error")  # type: ignore[operator]
    page.click("#patient-form button[type=submit]")
    # … and the server's refusal lands at that field
    page.wait_for_function("""() => {
        const e = document.querySelector('#f-height_m-error');
        return e && /less than or equal|2\\.3/.test(e.textContent);
    }""")
    assert page.get_attribute("#f-height_m", "aria-invalid") == "true"
    shot(page, "04-patient-form-error")
    listed = api(page, "GET", "/patients")
    assert json.loads(listed["body"])["total"] == 0
    assert serious_violations(page) == []
    page.select_option("#f-sex", "female")
    page.fill("#f-height_m", "1.72")
    page.fill("#f-mass_kg", "70")
    page.select_option("#f-affected_side", "both")
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector("h1:has-text('Patient P-001')")
    page.wait_for_selector(".rom-track")
    shot(page, "05-patient-page")
    assert serious_violations(page) == []
    assert json.loads(api(page, "GET", "/patients")["body"])["total"] == 1


def test_the_session_form_previews_and_gates_a_hardware_start(page: Page) -> None:
    session_form(page, "both", preview=True)
    assert page.is_enabled("#start-button")
    # the hardware bridge needs a passing preview of the exact configuration
    page.select_option("#f-device", "knee_ankle")
    assert not page.is_enabled("#start-button")
    page.select_option("#f-device", "sim")
    assert page.is_enabled("#start-button")
    shot(page, "06-new-session-preview")
    assert serious_violations(page) == []


def _lift_csv(jump_at: int | None = None) -> tuple[bytes, int | None]:
    """A knee–ankle routine for P-001, 6 s at 100 Hz: a smooth knee extension from near
    the seated rest pose (knee 90°) to 30° and back, twice, well inside the knee–ankle
    device's ROM (P-001 has no measured ROM). ``jump_at``: that row's knee angle 20° off (a
    step no leg can follow); returns the file and that row's 1-based line."""
    lines = ["# generated by the e2e test", "time [s],knee [deg],ankle [deg]"]
    bad_line = None
    for i in range(601):
        t = i / 100.0
        lift = 1.0 - math.cos(2.0 * math.pi * t / 3.0)
        knee = 90.0 - 15.0 * lift + (20.0 if i == jump_at else 0.0)
        if i == jump_at:
            bad_line = len(lines) + 1
        lines.append(f"{t:.2f},{knee:.5f},{35.0 - 10.0 * lift:.5f}")
    return ("\n".join(lines) + "\n").encode(), bad_line


def _new_session_screen(page: Page) -> int:
    page.goto(page.url.split("#")[0] + "#/patients")
    page.wait_for_selector("h1:has-text('Patients')")
    page.click("a:has-text('P-001')")
    page.click("a:has-text('New session')")
    page.wait_for_selector("#upload-form")
    return int(page.url.split("/patients/")[1].split("/")[0])


def _routines(page: Page, pid: int) -> list[dict[str, object]]:
    items: list[dict[str, object]] = json.loads(
        api(page, "GET", f"/patients/{pid}/routines")["body"])["items"]
    return items


def test_a_bad_routine_upload_is_refused_at_its_line_and_nothing_stored(page: Page) -> None:
    pid = _new_session_screen(page)
    # the side selector is built from what the server publishes (its OpenAPI document)
    published = json.loads(page.request.get(page.url.split("#")[0] + "openapi.json").text())
    params = published["paths"]["/api/v1/patients/{patient_id}/routines"]["post"]["parameters"]
    side = next(p for p in params if p["name"] == "side")["schema"]
    sides = next(x["enum"] for x in side.get("anyOf", [side]) if "enum" in x)
    options = page.eval_on_selector_all("#f-upload-side option", "els => els.map(e => e.value)")
    assert options == ["", *sides]
    data, line = _lift_csv(jump_at=200)
    page.set_input_files("#f-upload-file", files=[{"name": "jumpy lift.csv",
                                                   "mimeType": "text/csv", "buffer": data}])
    assert page.input_value("#f-upload-name") == "jumpy lift"  # from the file's name
    assert page.input_value("#f-upload-format") == "csv"
    page.select_option("#f-upload-device", "knee_ankle")
    page.click("#upload-button")
    page.wait_for_selector("#f-upload-file-error:not(:empty)")
    message = page.text_content("#f-upload-file-error") or ""
    assert f"line {line}" in message and "knee [deg]" in message and "°/s" in message, message
    assert page.get_attribute("#f-upload-file-error", "data-line") == str(line)
    assert page.get_attribute("#f-upload-file-error", "data-column") == "knee [deg]"
    assert page.get_attribute("#f-upload-file", "aria-invalid") == "true"
    assert _routines(page, pid) == []  # nothing stored
    assert page.eval_on_selector_all("#f-routine option[value^='custom:']",
                                     "els => els.length") == 0
    # a missing name is the server's refusal at the name's field
    page.fill("#f-upload-name", "")
    page.click("#upload-button")
    page.wait_for_selector("#f-upload-name-error:not(:empty)")
    assert "name" in (page.text_content("#f-upload-name-error") or "")
    assert _routines(page, pid) == []
    page.fill("#f-upload-name", "jumpy lift")
    page.click("#upload-button")
    page.wait_for_selector("#f-upload-file-error:not(:empty)")
    page.eval_on_selector("#upload-form", "(el) => el.scrollIntoView()")
    shot(page, "06b-upload-error")
    assert serious_violations(page) == []


def test_a_valid_routine_upload_is_selectable_and_previewed(page: Page) -> None:
    pid = _new_session_screen(page)
    data, _ = _lift_csv()
    page.set_input_files("#f-upload-file", files=[{"name": "knee lift.csv",
                                                   "mimeType": "text/csv", "buffer": data}])
    page.click("#upload-button")
    page.wait_for_selector("#upload-status.ok")
    (stored,) = _routines(page, pid)
    assert stored["name"] == "knee lift" and stored["n_samples"] == 601
    # selected as the session's routine, played once on one leg, no duration
    assert page.input_value("#f-routine") == f"custom:{stored['id']}"
    assert page.input_value("#f-legs") == "right"
    assert page.is_disabled("#f-duration_s")
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    assert "Passed" in (page.text_content("#preview-result") or "")
    # the preview simulated the table: the knee went down to the table's 60° (± the tracking
    # error) and up to its 90° or the seated rest pose the lead-in starts from (~95°)
    reached = page.evaluate("""() => [...document.querySelectorAll('#preview tbody tr')]
        .map((tr) => [tr.querySelector('th').textContent,
                      tr.querySelectorAll('td')[2].textContent])""")
    knee = dict(reached)["knee"].split(" of ")[0].split(" … ")
    assert float(knee[0]) == pytest.approx(60.0, abs=3.0)
    assert 87.0 <= float(knee[1]) <= 100.0
    # still listed after a reload, among the built-in routines
    page.reload()
    page.wait_for_selector(f"#f-routine option[value='custom:{stored['id']}']", state="attached")
    page.select_option("#f-routine", f"custom:{stored['id']}")
    assert "knee lift" in (page.text_content("#routine-params") or "")
    shot(page, "06c-upload-selected")
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    shot(page, "06d-upload-preview")
    assert serious_violations(page) == []


RECORDED: dict[str, int] = {}


def test_a_fast_paced_session_runs_to_its_end(page: Page) -> None:
    """The simulator at the fast pace (no heartbeat, no wall clock): the recording the
    replay, export and report below read, whatever the machine's load."""
    page.goto(page.url.split("#")[0] + "#/patients")
    page.click("a:has-text('P-001')")
    page.wait_for_selector("a:has-text('New session')")
    session_form(page, "right", preview=False)
    page.fill("#f-duration_s", "20")
    page.select_option("#f-pace", "fast")
    page.click("#start-button")
    page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
    sid = int(page.url.split("/sessions/")[1].split("/")[0])
    deadline = time.monotonic() + 120.0
    while True:
        status = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["status"]
        if status == "finished":
            break
        assert status not in ("faulted", "estopped", "failed", "stopped"), status
        assert time.monotonic() < deadline, f"still {status}"
        time.sleep(0.5)
    RECORDED["fast"] = sid


def test_replay_and_scrub_moves_the_3d_pose(served: Served, page: Page) -> None:
    sid = RECORDED["fast"]
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}/replay")
    page.wait_for_selector("#scrub")
    canvas = viewer_canvas(page)
    first = wait_drawn(canvas)
    last = int(page.get_attribute("#scrub", "max") or "0")
    assert last > 10
    page.eval_on_selector("#scrub", f"""(el) => {{ el.value = {last * 2 // 3};
        el.dispatchEvent(new Event('input')); }}""")
    wait_changed(canvas, first)
    shot(page, "09-replay")
    assert serious_violations(page) == []


def ended(page: Page, sid: int, timeout: float = 120.0) -> dict[str, object]:
    """The session's row once its end is written (status, outcome and metrics together;
    the status alone reads "finished" a moment before)."""
    deadline = time.monotonic() + timeout
    while True:
        row: dict[str, object] = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
        if row["ended_at"] is not None:
            return row
        assert time.monotonic() < deadline, f"session {sid} did not end"
        time.sleep(0.5)


def test_compare_two_sessions_of_a_patient_overlaid_and_side_by_side(page: Page) -> None:
    """A second recorded session of the same patient (its gait amplitude ramps up over 1 s,
    not 9 s, through the
    API as a script would make it), compared from the first one's replay screen."""
    sid = RECORDED["fast"]
    first = ended(page, sid)
    made = api(page, "POST", "/sessions", {
        "patient_id": first["patient_id"], "routine": "gait", "legs": "right", "pace": "fast",
        "duration_s": 15, "options": {"ramp_time": 1.0}})
    assert made["status"] == 201, made
    other = json.loads(made["body"])["id"]
    assert ended(page, other)["status"] == "finished"
    # Through the session's page, as a therapist comes to its replay: the previous test left
    # the page on this very replay URL, where a goto changes no hash and re-renders nothing
    # (the compare list would be the one from before the second session existed).
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}")
    page.wait_for_selector("#export-csv")
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}/replay")
    page.wait_for_selector(f"#compare option[value='{other}']", state="attached")
    assert page.evaluate("() => window.exoCharts[0].data[3].every((v) => v === null)")
    # Set from the page's side (as the scrubber is): with the 3D replay's WebGL in software
    # the page's frames come slowly and Playwright's select waits for them.
    page.eval_on_selector("#compare", f"""(el) => {{ el.value = '{other}';
        el.dispatchEvent(new Event('change')); }}""")
    page.wait_for_selector("#compare-table")
    headers = page.eval_on_selector_all("#compare-table thead th",
                                        "els => els.map(e => e.textContent)")
    # each session by its number among the patient's sessions, never its database id
    numbers = {e["session_id"]: e["number"] for e in json.loads(
        api(page, "GET", f"/patients/{first['patient_id']}/progress")["body"])["sessions"]}
    assert headers == ["Figure", f"Session {numbers[sid]}", f"Session {numbers[other]}"]
    # both sessions' tracking error side by side, each its own session's report's figure
    # (the routine itself, before any stop: the one the report shows)
    second = ended(page, other)
    knees = [next(j for j in json.loads(api(page, "GET", f"/sessions/{x}/report")["body"])["joints"]
                  if j["joint"] == "knee") for x in (sid, other)]
    assert all(k["tracking_rms_deg"] is not None for k in knees), knees
    row = page.evaluate("""(label) => [...document.querySelectorAll('#compare-table tbody tr')]
        .filter((tr) => tr.querySelector('th').textContent === label)
        .map((tr) => [...tr.querySelectorAll('td')].map((td) => td.textContent))[0]""",
                        "knee tracking RMS [°]")
    assert row == [f"{k['tracking_rms_deg']:.2f}" for k in knees], (row, knees)
    # the overlay: the other session's measured angle on this one's time axis, where both ran
    overlay = page.evaluate("""() => { const d = window.exoCharts[0].data;
        const pts = d[0].map((t, i) => [t, d[1][i], d[3][i]]).filter((p) => p[2] !== null);
        return {n: pts.length, tmax: Math.max(...pts.map((p) => p[0])),
                differ: pts.filter((p) => Math.abs(p[1] - p[2]) > 1).length}; }""")
    assert overlay["n"] > 100
    assert overlay["tmax"] <= second["outcome"]["periods"] / 1000.0 + 0.05  # only where it ran
    assert overlay["differ"] > overlay["n"] // 10  # a faster ramp: visibly another curve
    shot(page, "09b-replay-compare")
    assert serious_violations(page) == []


def test_the_progress_chart_shows_the_rom_reached_per_session(page: Page) -> None:
    """The patient page after the two recorded sessions: per joint a chart of the ROM
    reached per session (bars, degrees) — the API's figures, drawn — and its table."""
    sid = RECORDED["fast"]
    pid = int(ended(page, sid)["patient_id"])  # type: ignore[call-overload]
    progress = json.loads(api(page, "GET", f"/patients/{pid}/progress")["body"])
    page.goto(page.url.split("#")[0] + "#/patients")
    page.wait_for_selector("h1:has-text('Patients')")
    page.click("a:has-text('P-001')")
    page.wait_for_selector("#rom-progress-knee canvas")
    page.wait_for_function("() => window.exoProgressCharts && window.exoProgressCharts.knee")
    for joint in ("hip", "knee"):
        data = page.evaluate(f"() => window.exoProgressCharts.{joint}.data")
        # series: session, effective min/max, measured min/max, right leg reached min/max
        for i, session in enumerate(progress["sessions"]):
            got = session["joints"][joint]["rom_reached_rad"]
            assert got is not None
            assert data[5][i] == pytest.approx(math.degrees(got[0]), abs=1e-9)
            assert data[6][i] == pytest.approx(math.degrees(got[1]), abs=1e-9)
            assert data[6][i] - data[5][i] > 5.0  # the gait moved the joint
            eff = session["joints"][joint]["rom_effective_rad"]
            assert [data[1][i], data[2][i]] == pytest.approx([math.degrees(v) for v in eff])
    # the bars are drawn: the right leg's colour (#b3541e) on the knee chart's canvas
    png = page.locator("#rom-progress-knee canvas").screenshot()
    img = pixels(png)
    bar = np.all(np.abs(img - np.array([0xB3, 0x54, 0x1E])) < 24, axis=2)
    assert bar.mean() > 0.002, "no ROM bar drawn"
    page.click("#rom-progress summary")
    rows = page.eval_on_selector_all("#rom-progress-table tbody tr", "els => els.length")
    assert rows == 2 * len(progress["sessions"])  # hip and knee, one leg
    page.eval_on_selector("#rom-progress", "(el) => el.scrollIntoView()")
    shot(page, "09c-progress-rom")
    assert serious_violations(page) == []


def test_export_csv_header_and_row_count(served: Served, page: Page) -> None:
    sid = RECORDED["fast"]
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}")
    page.wait_for_selector("#export-csv")
    href = page.get_attribute("#export-csv", "href")
    assert href is not None
    response = page.request.get(served.base + href)
    assert response.status == 200
    rows = list(csv.reader(io.StringIO(response.text())))
    header = rows[0]
    assert header[0].startswith("t")
    assert any("deg" in h or "°" in h for h in header)
    samples = json.loads(api(page, "GET", f"/sessions/{sid}/samples?channels=t")["body"])
    n = sum(len(leg["t"]) for leg in samples["legs"].values())
    assert len(rows) - 1 == n
    assert n > 1000


def test_print_the_report(page: Page) -> None:
    sid = RECORDED["fast"]
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}")
    page.wait_for_selector("h1:has-text('Session report')")
    shot(page, "10-summary")
    assert serious_violations(page) == []
    page.emulate_media(media="print")
    assert not page.is_visible("#print")
    assert not page.is_visible(".exports")
    assert page.is_visible("h1:has-text('Session report')")
    shot(page, "11-report-print")
    pdf = page.pdf(path=str(SCREENSHOTS / "report.pdf"), format="A4")
    assert pdf[:4] == b"%PDF"
    page.emulate_media(media="screen")


def test_tablet_landscape_layout(page: Page) -> None:
    """A 10" tablet in landscape (1280×800 at 1.5 dpr is 853×533 CSS px): no page-wide
    horizontal scroll on the patient page."""
    page.set_viewport_size({"width": 1024, "height": 640})
    page.goto(page.url.split("#")[0] + "#/patients")
    page.wait_for_selector("h1:has-text('Patients')")
    page.click("a:has-text('P-001')")
    page.wait_for_selector(".rom-track")
    page.wait_for_selector("#rom-progress-knee canvas")
    shot(page, "12-tablet-patient")
    assert page.evaluate("() => document.documentElement.scrollWidth <= window.innerWidth")
    page.click("a:has-text('New session')")
    page.wait_for_selector("#upload-form")
    shot(page, "13-tablet-new-session")
    assert page.evaluate("() => document.documentElement.scrollWidth <= window.innerWidth")
    page.set_viewport_size({"width": 1280, "height": 800})
