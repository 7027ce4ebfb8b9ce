"""The administrator's screen end to end in headless Chromium, against `exoconsole serve` with
a real SQLite file: the system administrator (the setup link's) creates a therapist on the
screen (a short password and a taken username refused at their fields, nothing stored), the
therapist signs in in a second browser context and sees no administration link and
"Administrators only" at #/admin; the administrator revokes the therapist's API token (the
script using it is refused at once), deactivates the therapist (their page's next request is
refused and it goes to the login), reactivates them and makes them a clinic admin (who then
has the link); the audit table shows each of those actions with ISO-like times, filters by
object type and pages; and #/setup on a console already set up goes to the console (signed
in) or to the login (not signed in).

The tests run in file order and share one server, browser and the administrator's page.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, BrowserContext, Page

from tests.support.console import (
    Served,
    api,
    serious_violations,
    set_up_and_sign_in,
    shot,
    sign_in,
)

THERAPIST = ("tess", "tess-password-1")
TIME = re.compile(r"^\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2}$")


@pytest.fixture(scope="module")
def second(browser: Browser) -> Iterator[BrowserContext]:
    """A second browser (its own cookies): the therapist's."""
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    yield context
    context.close()


@pytest.fixture(scope="module")
def therapist_page(second: BrowserContext) -> Page:
    pg = second.new_page()
    pg.set_default_timeout(30_000)
    return pg


def accept_dialogs(page: Page) -> None:
    """The screen confirms what ends a user's access (deactivate, role, revoke): say yes."""
    page.on("dialog", lambda d: d.accept())


def users(page: Page) -> list[dict[str, Any]]:
    r = api(page, "GET", "/users")
    assert r["status"] == 200, r
    found: list[dict[str, Any]] = json.loads(r["body"])
    return found


def row(page: Page, username: str) -> str:
    return f"#users tr[data-username='{username}']"


def audit_rows(page: Page) -> list[dict[str, str]]:
    rows: list[dict[str, str]] = page.eval_on_selector_all(
        "#audit tbody tr[data-audit-id]", """rows => rows.map(r => ({
            id: r.dataset.auditId, at: r.cells[0].textContent, user: r.cells[1].textContent,
            action: r.cells[2].textContent, object: r.cells[3].textContent,
            detail: r.cells[4].textContent}))""")
    return rows


def script_answer(served: Served, headers: dict[str, str]) -> int:
    """The status a script's request for the patients' list gets."""
    return httpx.get(f"{served.base}/api/v1/patients", headers=headers, timeout=30).status_code


def wait_range(page: Page, previous: str | None = None) -> str:
    """The audit pager's text once the table has (re)loaded."""
    if previous is None:
        page.wait_for_selector("#audit-range:not(:empty)")
    else:
        page.wait_for_function("(t) => document.getElementById('audit-range').textContent !== t",
                               arg=previous)
    return page.text_content("#audit-range") or ""


def watch_policy(page: Page) -> None:
    """Collect every Content-Security-Policy refusal the page's documents report (the server
    sends the policy: no inline script or style)."""
    page.add_init_script("""window.__csp = [];
        document.addEventListener('securitypolicyviolation', (e) => window.__csp.push(
            `${e.violatedDirective} ${e.blockedURI} ${e.sourceFile}:${e.lineNumber}`));""")


def test_the_administrator_has_the_screen(served: Served, page: Page) -> None:
    watch_policy(page)
    set_up_and_sign_in(served, page, "Clinic A")
    accept_dialogs(page)
    assert page.is_visible("#nav-admin")
    page.click("#nav-admin")
    page.wait_for_selector("h1:has-text('Administration')")
    page.wait_for_selector(row(page, "admin"))
    assert page.text_content(f"{row(page, 'admin')} td.role") == "system administrator"
    # The administrator's own row cannot be deactivated or demoted (the server refuses it).
    assert page.is_disabled(f"{row(page, 'admin')} button.toggle-active")
    assert serious_violations(page) == []


def test_a_new_user_refused_at_its_field_then_created(served: Served, page: Page) -> None:
    page.fill("#new-username", THERAPIST[0])
    page.fill("#new-password", "short")
    page.click("#new-user button[type=submit]")
    page.wait_for_selector("#new-password-error:not(:empty)")
    assert "10" in (page.text_content("#new-password-error") or "")
    assert page.get_attribute("#new-password", "aria-invalid") == "true"
    assert THERAPIST[0] not in {u["username"] for u in users(page)}

    page.fill("#new-password", THERAPIST[1])
    page.select_option("#new-role", "therapist")
    page.click("#new-user button[type=submit]")
    page.wait_for_selector(row(page, THERAPIST[0]))
    assert "Created tess" in (page.text_content("#new-user-done") or "")
    assert page.text_content(f"{row(page, 'tess')} td.role") == "therapist"
    assert page.text_content(f"{row(page, 'tess')} td.active") == "active"
    assert page.get_attribute("#new-password", "aria-invalid") is None
    made = [u for u in users(page) if u["username"] == THERAPIST[0]]
    assert len(made) == 1 and made[0]["role"] == "therapist" and not made[0]["disabled"]

    # The same username again: the server's 409, next to the username.
    page.fill("#new-username", THERAPIST[0])
    page.fill("#new-password", "another-password")
    page.click("#new-user button[type=submit]")
    page.wait_for_selector("#new-username-error:not(:empty)")
    assert "taken" in (page.text_content("#new-username-error") or "")
    assert [u["username"] for u in users(page)].count(THERAPIST[0]) == 1
    shot(page, "admin-01-users")


def test_a_therapist_sees_no_administration(served: Served, therapist_page: Page) -> None:
    tp = therapist_page
    sign_in(tp, served.base, *THERAPIST)
    assert tp.is_hidden("#nav-admin")
    tp.goto(f"{served.base}/#/admin")
    tp.wait_for_selector("#admin-refused")
    assert "Administrators only" in (tp.text_content("#admin-refused") or "")
    assert tp.locator("#users").count() == 0
    # The server says the same to a script of theirs.
    assert api(tp, "GET", "/users")["status"] == 403
    assert api(tp, "GET", "/audit")["status"] == 403


def test_a_revoked_token_is_refused(served: Served, page: Page, therapist_page: Page) -> None:
    made = api(therapist_page, "POST", "/auth/tokens", {"name": "nightly-export"})
    assert made["status"] == 201, made
    token = json.loads(made["body"])["token"]
    bearer = {"Authorization": f"Bearer {token}"}
    assert script_answer(served, bearer) == 200

    page.click(f"{row(page, 'tess')} button.show-tokens")
    page.wait_for_selector("#tokens tr[data-token-id]")
    assert page.text_content("#tokens h2") == "API tokens of tess"
    token_row = "#tokens tr[data-token-id]:has-text('nightly-export')"
    assert page.text_content(f"{token_row} td.token-state") == "active"
    page.click(f"{token_row} button.revoke")
    page.wait_for_selector(f"{token_row} td.token-state:has-text('revoked')")
    assert TIME.match((page.text_content(f"{token_row} td.token-state") or "")
                      .removeprefix("revoked "))
    assert page.locator(f"{token_row} button.revoke").count() == 0
    assert script_answer(served, bearer) == 401
    # The therapist's browser session is not the token: it still works.
    assert api(therapist_page, "GET", "/auth/me")["status"] == 200


def test_a_deactivated_therapist_is_refused_then_reactivated(served: Served, page: Page,
                                                              therapist_page: Page) -> None:
    tp = therapist_page
    tp.goto(f"{served.base}/#/patients/new")
    tp.wait_for_selector("#patient-form")
    page.click(f"{row(page, 'tess')} button.toggle-active")
    page.wait_for_selector(f"{row(page, 'tess')} td.active:has-text('deactivated')")
    assert "tess is deactivated" in (page.text_content("#users-done") or "")
    assert [u["disabled"] for u in users(page) if u["username"] == "tess"] == [True]

    # Their page's next request (the list, from the top bar's link) is refused: the login.
    tp.click("nav a[href='#/patients']")
    tp.wait_for_selector("#login-title")
    assert api(tp, "GET", "/patients")["status"] == 401
    # And they cannot sign in again while deactivated.
    tp.fill("#f-username", THERAPIST[0])
    tp.fill("#f-password", THERAPIST[1])
    tp.click("button[type=submit]")
    tp.wait_for_selector("#login-title ~ .error:not([hidden])")
    assert tp.is_visible("#login-title")

    page.click(f"{row(page, 'tess')} button.toggle-active")
    page.wait_for_selector(f"{row(page, 'tess')} td.active:has-text('active')")
    assert page.text_content(f"{row(page, 'tess')} button.toggle-active") == "Deactivate"
    sign_in(tp, served.base, *THERAPIST)


def test_a_changed_role_gives_the_link(served: Served, page: Page, therapist_page: Page) -> None:
    assert page.is_disabled(f"{row(page, 'tess')} button.save-role")
    page.select_option(f"{row(page, 'tess')} select.role-choice", "admin")
    page.click(f"{row(page, 'tess')} button.save-role")
    page.wait_for_selector(f"{row(page, 'tess')} td.role:has-text('clinic admin')")
    assert [u["role"] for u in users(page) if u["username"] == "tess"] == ["admin"]
    # A role change ends the user's sessions: signed in again, the clinic admin has the link.
    assert api(therapist_page, "GET", "/auth/me")["status"] == 401
    sign_in(therapist_page, served.base, *THERAPIST)
    assert therapist_page.is_visible("#nav-admin")
    therapist_page.click("#nav-admin")
    therapist_page.wait_for_selector("#users")
    assert therapist_page.locator("#admin-refused").count() == 0
    # A clinic admin gives no system role, picks no clinic, and leaves the system
    # administrator's account alone (the server refuses all three).
    roles = therapist_page.eval_on_selector_all("#new-role option", "os => os.map(o => o.value)")
    assert roles == ["therapist", "admin"]
    assert therapist_page.is_hidden("#new-clinic")
    assert therapist_page.is_disabled(f"{row(therapist_page, 'admin')} button.toggle-active")
    assert therapist_page.is_disabled(f"{row(therapist_page, 'tess')} button.toggle-active")
    shot(therapist_page, "admin-03-clinic-admin")


def test_the_audit_table_shows_the_actions(served: Served, page: Page) -> None:
    before = wait_range(page)
    page.click("#audit-refresh")
    wait_range(page, before)
    rows = audit_rows(page)
    assert rows and all(TIME.match(r["at"]) for r in rows), rows[:3]
    ids = [int(r["id"]) for r in rows]
    assert ids == sorted(ids, reverse=True)  # newest first
    assert ("admin", "read", "audit") in {(r["user"], r["action"], r["object"]) for r in rows}

    tess = next(u["id"] for u in users(page) if u["username"] == "tess")
    shown = wait_range(page)
    page.select_option("#audit-type", "user")
    shown = wait_range(page, shown)
    about_users = audit_rows(page)
    assert all(r["object"].startswith("user") for r in about_users)
    on_tess = [(r["user"], r["action"], r["detail"]) for r in about_users
               if r["object"] == f"user #{tess} (tess)"]
    assert any((who, action) == ("admin", "create") and "role: therapist" in d
               for who, action, d in on_tess), on_tess
    updates = [d for who, action, d in on_tess if (who, action) == ("admin", "update")]
    assert any("disabled: true" in d for d in updates), updates
    assert any("disabled: false" in d for d in updates), updates
    assert any("role: admin" in d for d in updates), updates
    assert ("tess", "login") in {(who, action) for who, action, _ in on_tess}

    page.select_option("#audit-type", "api_token")
    wait_range(page, shown)
    tokens = audit_rows(page)
    assert {r["action"] for r in tokens} == {"token_created", "token_revoked"}
    made = [t for t in json.loads(api(page, "GET", f"/users/{tess}/tokens")["body"])
            if t["name"] == "nightly-export"]
    assert len(made) == 1 and made[0]["revoked_at"] is not None
    on_token = {(r["user"], r["action"]) for r in tokens
                if r["object"] == f"api_token #{made[0]['id']}"}
    assert on_token == {("tess", "token_created"), ("admin", "token_revoked")}
    shot(page, "admin-02-audit")
    assert serious_violations(page) == []  # with the tokens, the messages and the filter shown


def test_the_audit_table_pages(served: Served, page: Page) -> None:
    shown = wait_range(page)
    page.select_option("#audit-type", "")
    shown = wait_range(page, shown)
    page.select_option("#audit-size", "25")
    first = wait_range(page, shown)
    match = re.fullmatch(r"1–25 of (\d+)", first)
    assert match, first
    total = int(match.group(1))
    assert total > 25, "every read is audited: the morning's work is more than a page"
    assert page.is_disabled("#audit-previous") and page.is_enabled("#audit-next")
    ids_first = [int(r["id"]) for r in audit_rows(page)]
    assert len(ids_first) == 25
    page.click("#audit-next")
    second = wait_range(page, first)
    ids_second = [int(r["id"]) for r in audit_rows(page)]
    assert ids_second and max(ids_second) < min(ids_first)
    # The two pages are the trail's newest rows as read first, with none left out and none
    # twice, though the first page's own read was recorded on top of the trail meanwhile
    # (so the second page starts at the 27th row).
    trail = [e["id"] for e in json.loads(api(page, "GET", "/audit?limit=1000")["body"])["items"]]
    start = trail.index(ids_first[0])
    assert trail[start:start + len(ids_first) + len(ids_second)] == ids_first + ids_second
    # When the second page was read, one read (the first page's) was on top of those rows;
    # now the second page's read is too.
    assert start == 2
    assert second.startswith(f"{(start - 1) + 25 + 1}–"), second
    page.click("#audit-previous")
    assert wait_range(page, second).startswith("1–25 of ")
    assert page.is_disabled("#audit-previous")
    newest = [int(r["id"]) for r in audit_rows(page)]
    assert newest[0] > ids_first[0] and set(ids_first[:20]) <= set(newest)
    # The whole screen ran under the server's policy without a refusal.
    assert page.evaluate("() => window.__csp") == []


def test_setup_on_a_set_up_console_goes_to_the_console(served: Served, page: Page,
                                                       browser: Browser) -> None:
    page.goto(f"{served.base}/#/setup")
    page.wait_for_selector("h1:has-text('Patients')")
    assert page.url.endswith("#/patients")
    assert page.locator("#setup-title").count() == 0
    fresh = browser.new_context()
    try:
        other = fresh.new_page()
        # The printed one-time link, used again: the server sends it to #/setup, which goes
        # to the login.
        other.goto(f"{served.base}/setup?token=used-already")
        other.wait_for_selector("#login-title")
        assert "#/login" in other.url
        assert other.locator("#setup-title").count() == 0
    finally:
        fresh.close()
