"""Number fields of the console's forms, end to end in headless Chromium against
`exoconsole serve` with a real SQLite file: text that is not a number in range ("seventy two"
for mass, "two" for ACL grade, "three" repetitions, a gain or a pain score that does not
parse, a ``type=number`` input the browser reports as ``badInput``) is refused at its field
with a message naming the field and its range, nothing is sent and nothing is stored; the
text the user typed stays in the field (never replaced by a default); a valid number then
saves. And the console's pages run under the strict Content-Security-Policy the server is to
send (no inline script or style), with no violation reported.

The tests run in file order and share one server, browser and page.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from urllib.parse import urlparse

from playwright.sync_api import Browser, Page, Request, Route

from tests.support.console import ADMIN, Served, api, shot

CODE = "P-FORMS"


@contextmanager
def writes(page: Page) -> Iterator[list[tuple[str, str]]]:
    """Every request the page makes that could change something on the server (any method
    but GET to the API), as (method, path), while the block runs."""
    seen: list[tuple[str, str]] = []

    def on_request(req: Request) -> None:
        path = urlparse(req.url).path
        if req.method != "GET" and path.startswith("/api/v1/"):
            seen.append((req.method, path))

    page.on("request", on_request)
    try:
        yield seen
    finally:
        page.remove_listener("request", on_request)


def retype(page: Page, selector: str, text: str) -> None:
    """Empty the field and type ``text`` key by key, as a user does (``fill`` refuses
    letters in a ``type=number`` input, the keyboard does not)."""
    page.click(selector)
    page.keyboard.press("Control+A")
    page.keyboard.press("Delete")
    page.locator(selector).press_sequentially(text)


def error_of(page: Page, field_id: str) -> str:
    return page.text_content(f"#{field_id}-error") or ""


def patients(page: Page) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = json.loads(
        api(page, "GET", f"/patients?q={CODE}")["body"])["items"]
    return items


def settle(page: Page) -> None:
    """Give a (wrongly) sent request time to leave: two animation frames and 300 ms."""
    page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    page.wait_for_timeout(300)


def test_sign_in(served: Served, page: Page) -> None:
    token = served.setup_token
    assert token, "a fresh console has a one-time setup link"
    page.goto(f"{served.base}/setup?token={token}")
    page.wait_for_selector("#setup-title")
    page.fill("#f-clinic", "Clinic A")
    page.fill("#f-username", ADMIN[0])
    page.fill("#f-password", ADMIN[1])
    page.click("button[type=submit]")
    page.wait_for_selector("h1:has-text('Patients')")


#: (text, spec, expected reading): the console's number reader (web/numbers.js) itself.
MASS = {"label": "Mass", "unit": "kg", "min": 20, "max": 250}
GRADE = {"label": "ACL grade", "kind": "integer", "min": 1, "max": 3}
CAP = {"label": "Knee cap", "unit": "N·m", "min": 0, "max": 500, "minExclusive": True}
IN_MASS = "enter a number from 20 to 250 kg"
IN_GRADE = "enter a whole number from 1 to 3"
READINGS: list[tuple[str, dict[str, Any], dict[str, Any]]] = [
    ("72", MASS, {"value": 72}), (" 72.5 ", MASS, {"value": 72.5}), ("7.2e1", MASS, {"value": 72}),
    ("", MASS, {"empty": True}), ("   ", MASS, {"empty": True}),
    ("", {**MASS, "required": True}, {"error": "Mass: required; " + IN_MASS}),
    ("seventy two", MASS, {"error": "Mass: “seventy two” is not a number; " + IN_MASS}),
    ("19.9", MASS, {"error": "Mass: 19.9 kg is not allowed; " + IN_MASS}),
    ("72,5", MASS, {"error": "Mass: “72,5” has a comma; write the decimal point as “.” and "
                             + IN_MASS}),
    ("0x48", MASS, {"error": "Mass: “0x48” is not a number; " + IN_MASS}),
    ("Infinity", MASS, {"error": "Mass: “Infinity” is not a number; " + IN_MASS}),
    ("1e999", MASS, {"error": "Mass: “1e999” is not a number; " + IN_MASS}),
    ("72 kg", MASS, {"error": "Mass: “72 kg” is not a number; " + IN_MASS}),
    ("2", GRADE, {"value": 2}),
    ("two", GRADE, {"error": "ACL grade: “two” is not a number; " + IN_GRADE}),
    ("2.5", GRADE, {"error": "ACL grade: 2.5 is not a whole number; " + IN_GRADE}),
    ("0", CAP, {"error": "Knee cap: 0 N·m is not allowed; "
                         "enter a number above 0 and up to 500 N·m"}),
    ("−5", {"label": "Offset"}, {"value": -5}),
]


def test_the_number_reader_reads_numbers_and_refuses_the_rest(served: Served, page: Page) -> None:
    page.goto(f"{served.base}/")
    got = page.evaluate("""async (cases) => {
        const { parseNumber, parseNumberList } = await import('/numbers.js');
        return { one: cases.map(([text, spec]) => parseNumber(text, spec)),
                 list: ['1, 2.5', '1, two', '1,,2', '']
                     .map((t) => parseNumberList(t, {label: 'K'}))};
    }""", [[text, spec] for text, spec, _ in READINGS])
    assert got["one"] == [expected for _, _, expected in READINGS]
    assert got["list"] == [
        {"value": [1, 2.5]},
        {"error": "K: “two” is not a number; enter a number (numbers separated by commas)"},
        {"error": "K: an item is empty (numbers separated by commas)"},
        {"empty": True}]


def test_words_in_the_patient_forms_number_fields_are_refused_and_nothing_is_sent(
        page: Page) -> None:
    page.click("a:has-text('New patient')")
    page.wait_for_selector("#patient-form")
    page.fill("#f-code", CODE)
    # the patient's own measures start empty and are required: the others entered, so that
    # the words in the number fields are all that is refused
    page.select_option("#f-sex", "female")
    page.fill("#f-height_m", "1.68")
    page.select_option("#f-affected_side", "right")
    retype(page, "#f-mass_kg", "seventy two")
    retype(page, "#f-acl_grade", "two")
    # what the user typed stays in the field: nothing drops or replaces it
    assert page.input_value("#f-mass_kg") == "seventy two"
    assert page.input_value("#f-acl_grade") == "two"
    with writes(page) as sent:
        page.click("#patient-form button[type=submit]")
        settle(page)
    assert sent == []
    mass_error = error_of(page, "f-mass_kg")
    assert all(word in mass_error for word in ("Mass", "20", "250", "kg")), mass_error
    acl_error = error_of(page, "f-acl_grade")
    assert "ACL grade" in acl_error and "1" in acl_error and "3" in acl_error
    assert page.get_attribute("#f-mass_kg", "aria-invalid") == "true"
    assert page.get_attribute("#f-acl_grade", "aria-invalid") == "true"
    # the first refused field has the focus, the form is still shown, the text kept
    assert page.evaluate("() => document.activeElement.id") == "f-mass_kg"
    assert page.input_value("#f-mass_kg") == "seventy two"
    shot(page, "forms-01-words-refused")
    assert patients(page) == []


def test_a_fraction_for_a_whole_number_and_a_value_out_of_range_are_refused(
        page: Page) -> None:
    # ACL grade is a whole number: 2.5 is refused, not cut to 2
    retype(page, "#f-mass_kg", "72")
    retype(page, "#f-acl_grade", "2.5")
    retype(page, "#f-torque_caps-knee", "900")  # a nested field: (0, 500] N·m
    with writes(page) as sent:
        page.click("#patient-form button[type=submit]")
        settle(page)
    assert sent == []
    assert "whole number" in error_of(page, "f-acl_grade")
    cap_error = error_of(page, "f-torque_caps-knee")
    assert "500" in cap_error and "N·m" in cap_error
    assert error_of(page, "f-mass_kg") == ""
    assert patients(page) == []


def test_a_type_number_input_reporting_bad_input_is_refused_too(page: Page) -> None:
    """Whatever the input's type: Chromium keeps letters out of an ``<input type=number>``
    but keeps "1e" or "-", whose value then reads "" with ``validity.badInput``; that is not
    an emptied field and must not send the server's default."""
    for text in ("1e", "-"):
        page.eval_on_selector("#f-mass_kg", "(el) => { el.type = 'number'; }")
        retype(page, "#f-mass_kg", text)
        assert page.evaluate("() => document.querySelector('#f-mass_kg').validity.badInput")
        assert page.input_value("#f-mass_kg") == ""
        with writes(page) as sent:
            page.click("#patient-form button[type=submit]")
            settle(page)
        assert sent == [], text
        assert "Mass" in error_of(page, "f-mass_kg"), text
        assert patients(page) == []
    page.eval_on_selector("#f-mass_kg", "(el) => { el.type = 'text'; }")


def test_after_valid_numbers_the_patient_is_saved_with_them(page: Page) -> None:
    retype(page, "#f-mass_kg", "72")
    retype(page, "#f-acl_grade", "2")
    retype(page, "#f-torque_caps-knee", "")  # emptied on purpose: the actuator's cap
    page.select_option("#f-affected_side", "right")
    with writes(page) as sent:
        page.click("#patient-form button[type=submit]")
        page.wait_for_selector(f"h1:has-text('Patient {CODE}')")
    assert sent == [("POST", "/api/v1/patients")]
    [row] = patients(page)
    assert row["profile"]["mass_kg"] == 72.0
    assert row["profile"]["acl_grade"] == 2
    assert row["profile"]["torque_caps"]["knee"] is None


def test_editing_words_into_a_saved_patient_changes_nothing(page: Page) -> None:
    [before] = patients(page)
    page.click("a:has-text('Edit profile')")
    page.wait_for_selector("#patient-form")
    assert page.input_value("#f-mass_kg") == "72"
    retype(page, "#f-mass_kg", "seventy")
    retype(page, "#f-birth_year", "nineteen eighty")
    with writes(page) as sent:
        page.click("#patient-form button[type=submit]")
        settle(page)
    assert sent == []
    assert "Mass" in error_of(page, "f-mass_kg")
    assert "Birth year" in error_of(page, "f-birth_year")
    [after] = patients(page)
    assert after["version"] == before["version"]
    assert after["profile"] == before["profile"]
    # a field that always holds a value, emptied, is refused: not replaced by its default
    retype(page, "#f-mass_kg", "")
    retype(page, "#f-birth_year", "1980")
    with writes(page) as sent:
        page.click("#patient-form button[type=submit]")
        settle(page)
    assert sent == []
    assert error_of(page, "f-mass_kg") == "Mass: required; enter a number from 20 to 250 kg"
    assert patients(page)[0]["version"] == before["version"]
    # the grade emptied on purpose is sent as no grade; the mass typed again is saved
    retype(page, "#f-mass_kg", "73.5")
    retype(page, "#f-birth_year", "1980")
    retype(page, "#f-acl_grade", "")
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector(f"h1:has-text('Patient {CODE}')")
    [saved] = patients(page)
    assert saved["version"] == before["version"] + 1
    assert saved["profile"]["mass_kg"] == 73.5
    assert saved["profile"]["birth_year"] == 1980
    assert saved["profile"]["acl_grade"] is None


def _sessions(page: Page, pid: int) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = json.loads(
        api(page, "GET", f"/sessions?patient_id={pid}")["body"])["items"]
    return items


def test_words_in_the_session_form_are_refused_and_nothing_is_sent(page: Page) -> None:
    [row] = patients(page)
    page.click("a:has-text('New session')")
    page.wait_for_selector("#session-form")
    page.select_option("#f-routine", "gait")
    retype(page, "#f-repetitions", "three")
    assert page.input_value("#f-repetitions") == "three"
    for button in ("#preview-button", "#start-button"):
        with writes(page) as sent:
            page.click(button)
            settle(page)
        assert sent == [], button
        error = error_of(page, "f-repetitions")
        assert "Repetitions" in error and "1" in error and "1000" in error, error
    assert _sessions(page, row["id"]) == []
    # a fraction of a repetition is refused, not cut
    retype(page, "#f-repetitions", "2.5")
    with writes(page) as sent:
        page.click("#start-button")
        settle(page)
    assert sent == []
    assert "whole number" in error_of(page, "f-repetitions")
    assert _sessions(page, row["id"]) == []


def test_words_in_the_gains_editor_are_refused(page: Page) -> None:
    controller = page.input_value("#f-controller")
    catalogue = json.loads(api(page, "GET", "/controllers")["body"])["controllers"]
    gains = next(c for c in catalogue if c["name"] == controller)["gains"]
    gain = next(g for g in gains if isinstance(g["default"], (int, float))
                and not isinstance(g["default"], bool))
    many = next((g for g in gains if isinstance(g["default"], list)), None)
    retype(page, "#f-repetitions", "2")
    page.click("#session-form summary")
    retype(page, f"#f-gain-{gain['name']}", "lots")
    if many is not None:
        retype(page, f"#f-gain-{many['name']}", "1, two")
    with writes(page) as sent:
        page.click("#preview-button")
        settle(page)
    assert sent == []
    assert gain["name"] in error_of(page, f"f-gain-{gain['name']}")
    if many is not None:
        assert "two" in error_of(page, f"f-gain-{many['name']}")
    assert error_of(page, "f-repetitions") == ""
    shot(page, "forms-02-session-refused")
    # valid numbers again: the preview is sent, with what was typed
    retype(page, f"#f-gain-{gain['name']}", str(gain["default"]))
    if many is not None:
        retype(page, f"#f-gain-{many['name']}", ", ".join(str(v) for v in many["default"]))
    with writes(page) as sent:
        page.click("#preview-button")
        page.wait_for_selector("#preview-result", timeout=120_000)
    assert sent == [("POST", "/api/v1/sessions/preview")]


def _finished_session(page: Page, pid: int) -> int:
    """A short simulated session at the fast pace, made through the API as a script would."""
    made = api(page, "POST", "/sessions", {"patient_id": pid, "routine": "gait", "legs": "right",
                                           "pace": "fast", "duration_s": 5})
    assert made["status"] == 201, made
    sid = int(json.loads(made["body"])["id"])
    deadline = time.monotonic() + 120.0
    while json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["ended_at"] is None:
        assert time.monotonic() < deadline, f"session {sid} did not end"
        time.sleep(0.5)
    return sid


def test_words_for_a_pain_score_are_refused_and_nothing_is_sent(page: Page) -> None:
    [row] = patients(page)
    sid = _finished_session(page, row["id"])
    page.goto(page.url.split("#")[0] + f"#/sessions/{sid}")
    page.wait_for_selector("#f-pain")
    retype(page, "#f-pain", "two")
    assert page.input_value("#f-pain") == "two"
    with writes(page) as sent:
        page.click("button:has-text('Save notes')")
        settle(page)
    assert sent == []
    error = error_of(page, "f-pain")
    assert "Pain" in error and "0" in error and "10" in error, error
    assert json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["pain_score"] is None
    retype(page, "#f-pain", "2")
    with writes(page) as sent:
        page.click("button:has-text('Save notes')")
        page.wait_for_selector("text=Saved.")
    assert sent == [("PATCH", f"/api/v1/sessions/{sid}")]
    assert json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["pain_score"] == 2


#: The policy the server is to send on the console's pages. The 3D view's frame is sent on
#: from /viewer/… to the viewer's own origin, a port of the loopback address chosen when it
#: starts: the policy names that origin, here any port of it.
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
       "connect-src 'self' ws: wss:; frame-src 'self' http://127.0.0.1:*; frame-ancestors 'none'; "
       "object-src 'none'; base-uri 'none'; form-action 'self'")


def test_the_console_runs_under_the_strict_content_security_policy(
        served: Served, browser: Browser, page: Page) -> None:
    """Each screen under the policy, with every violation the browser reports collected
    (its securitypolicyviolation events and its console's refusals): none."""
    [row] = patients(page)
    sid = _sessions(page, row["id"])[0]["id"]
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        strict = context.new_page()
        strict.set_default_timeout(30_000)

        def with_policy(route: Route) -> None:
            response = route.fetch()
            route.fulfill(response=response,
                          headers={**response.headers, "content-security-policy": CSP})

        strict.route(lambda url: urlparse(url).path in ("/", "/index.html", "/setup"),
                     with_policy)
        refused: list[str] = []
        strict.on("console", lambda msg: refused.append(msg.text)
                  if "Content Security Policy" in msg.text else None)
        strict.add_init_script("""window.__csp = [];
            document.addEventListener('securitypolicyviolation', (e) => window.__csp.push(
                `${e.violatedDirective} ${e.blockedURI} ${e.sourceFile}:${e.lineNumber}`));""")
        strict.goto(f"{served.base}/#/login")
        strict.wait_for_selector("#login-title")
        strict.fill("#f-username", ADMIN[0])
        strict.fill("#f-password", ADMIN[1])
        strict.click("button[type=submit]")
        strict.wait_for_selector("h1:has-text('Patients')")
        screens = [
            (f"#/patients/{row['id']}", (".rom-track .rom", "#rom-progress .swatch")),
            (f"#/patients/{row['id']}/edit", ("#patient-form",)),
            (f"#/patients/{row['id']}/new-session", ("#session-form",)),
            (f"#/sessions/{sid}", ("#print", "#f-pain")),
            (f"#/sessions/{sid}/replay", ("#scrub", "#replay-charts .uplot")),
            (f"#/patients/{row['id']}", (".rom-track .rom", "#rom-progress .swatch")),
        ]
        for hash_, selectors in screens:
            strict.goto(f"{served.base}/{hash_}")
            for selector in selectors:
                strict.wait_for_selector(selector, state="attached")
        # the ROM bars and legend swatches are still placed and coloured (by CSSOM)
        assert strict.eval_on_selector(".rom-track .rom.effective", "(el) => el.style.width") != ""
        assert strict.eval_on_selector("#rom-progress .swatch", "(el) => el.style.background") != ""
        # and a number field refuses words under the policy as well
        strict.goto(f"{served.base}/#/patients/{row['id']}/edit")
        strict.wait_for_selector("#patient-form")
        retype(strict, "#f-mass_kg", "seventy two")
        strict.click("#patient-form button[type=submit]")
        strict.wait_for_selector("#f-mass_kg-error:not(:empty)")
        violations = strict.evaluate("() => window.__csp")
        assert violations == [] and refused == [], (violations, refused)
    finally:
        context.close()
