// The administrator's screen's words and times (admin-text.js), and its routes (router.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  activeText, auditDetailText, auditObjectText, auditQuery, auditUserText, createUserErrorField, isAdmin, isoLikeTime,
  lockedReason, nextOffset, ownReadShift, pageRangeText, previousOffset, roleChoices, roleText, tokenStateText,
  withoutShown,
} from "../admin-text.js";
import { isSetupHash, matchRoute, needsLogin, setupDoneRoute } from "../router.js";

// 2026-12-24 14:05:03 UTC, and .9 s after it (a time is shown to the second, not rounded up).
const AT = Date.UTC(2026, 11, 24, 14, 5, 3) / 1000;

test("isoLikeTime: date and time to the second, in the local time of the given offset", () => {
  assert.equal(isoLikeTime(AT, 0), "2026-12-24 14:05:03");
  assert.equal(isoLikeTime(AT + 0.9, 0), "2026-12-24 14:05:03");
  // getTimezoneOffset's sign: UTC − local. Berlin in winter is −60, New York +300.
  assert.equal(isoLikeTime(AT, -60), "2026-12-24 15:05:03");
  assert.equal(isoLikeTime(AT, 300), "2026-12-24 09:05:03");
  // Across midnight and a year's end, and single digits padded.
  assert.equal(isoLikeTime(Date.UTC(2026, 11, 31, 23, 30, 0) / 1000, -60), "2027-01-01 00:30:00");
  assert.equal(isoLikeTime(Date.UTC(2027, 0, 2, 3, 4, 5) / 1000, 0), "2027-01-02 03:04:05");
  assert.equal(isoLikeTime(null, 0), "—");
  assert.equal(isoLikeTime(Number.NaN, 0), "—");
});

test("isoLikeTime without an offset uses this machine's own for that date", () => {
  const d = new Date(AT * 1000);
  assert.match(isoLikeTime(AT), /^\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2}$/);
  assert.equal(isoLikeTime(AT), isoLikeTime(AT, d.getTimezoneOffset()));
  assert.equal(Number(isoLikeTime(AT).slice(14, 16)), d.getMinutes());
});

test("only a clinic admin and the system administrator are administrators", () => {
  assert.equal(isAdmin({ role: "admin" }), true);
  assert.equal(isAdmin({ role: "system" }), true);
  assert.equal(isAdmin({ role: "therapist" }), false);
  assert.equal(isAdmin(null), false);
  assert.deepEqual(roleChoices({ role: "admin" }), ["therapist", "admin"]);
  assert.deepEqual(roleChoices({ role: "system" }), ["therapist", "admin", "system"]);
  assert.equal(roleText("admin"), "clinic admin");
  assert.equal(roleText("auditor"), "auditor");
});

test("audit rows name the user and the object by username when known", () => {
  const names = new Map([[1, "admin"], [5, "tess"]]);
  assert.equal(auditUserText(5, names), "tess");
  assert.equal(auditUserText(9, names), "user #9");
  assert.equal(auditUserText(null, names), "— (no account)");
  assert.equal(auditObjectText({ object_type: "user", object_id: 5 }, names), "user #5 (tess)");
  assert.equal(auditObjectText({ object_type: "user", object_id: 9 }, names), "user #9");
  // An api_token's id is not a user's: no name, even where the ids coincide.
  assert.equal(auditObjectText({ object_type: "api_token", object_id: 5 }, names), "api_token #5");
  assert.equal(auditObjectText({ object_type: "users", object_id: null }, names), "users");
  // A read of a user's tokens names the user (its id is theirs).
  assert.equal(auditObjectText({ object_type: "api_tokens", object_id: 5 }, names), "api_tokens of user #5 (tess)");
  assert.equal(auditObjectText({ object_type: "api_tokens", object_id: 9 }, names), "api_tokens of user #9");
});

test("an audit row's detail reads in one line; nothing is a dash", () => {
  assert.equal(auditDetailText({ username: "tess", role: "therapist", clinic_id: 1 }), "username: tess, role: therapist, clinic_id: 1");
  assert.equal(auditDetailText({ password: false, disabled: true, role: null }), "password: false, disabled: true");
  assert.equal(auditDetailText({ ids: [3, 4] }), "ids: [3,4]");
  assert.equal(auditDetailText({ user_id: 5 }, new Map([[5, "tess"]])), "user_id: 5 (tess)");
  assert.equal(auditDetailText({ user_id: 9, clinic_id: 5 }, new Map([[5, "tess"]])), "user_id: 9, clinic_id: 5");
  assert.equal(auditDetailText({}), "—");
  assert.equal(auditDetailText(null), "—");
});

test("paging: the range shown, and the pages before and after", () => {
  assert.equal(pageRangeText(0, 50, 234), "1–50 of 234");
  assert.equal(pageRangeText(200, 34, 234), "201–234 of 234");
  assert.equal(pageRangeText(0, 0, 0), "none");
  assert.equal(pageRangeText(300, 0, 234), "none of 234 here");
  assert.equal(previousOffset(0, 50), null);
  assert.equal(previousOffset(25, 50), 0);
  assert.equal(previousOffset(50, 50), 0);
  assert.equal(previousOffset(100, 50), 50);
  assert.equal(nextOffset(0, 50, 234), 50);
  assert.equal(nextOffset(200, 50, 234), null);
  assert.equal(nextOffset(0, 50, 50), null);
  assert.equal(nextOffset(0, 50, 51), 50);
});

test("paging a trail that grows at its top: the screen's own read moves every row one on", () => {
  assert.equal(ownReadShift(""), 1);
  assert.equal(ownReadShift("audit"), 1);
  assert.equal(ownReadShift("api_token"), 0);
  // Rows 0…24 shown; the read recorded one row on top: the next page starts at 26.
  assert.equal(nextOffset(0, 25, 100, 1), 26);
  assert.equal(nextOffset(26, 25, 100, 1), 52);
  // From the third page back to the second: its rows are now one further on.
  assert.equal(previousOffset(52, 25, 1), 28);
  // The page before the second is the first, the newest rows.
  assert.equal(previousOffset(26, 25, 1), 0);
  assert.equal(previousOffset(0, 25, 1), null);
});

test("a turned-to page drops the rows the page left showed, and says how many came first", () => {
  const rows = (...ids) => ids.map((id) => ({ id }));
  assert.deepEqual(withoutShown(rows(22, 21, 20), new Set([23, 22])), { items: rows(21, 20), before: 1 });
  assert.deepEqual(withoutShown(rows(30, 29, 28), new Set([28, 27])), { items: rows(30, 29), before: 0 });
  assert.deepEqual(withoutShown(rows(5, 4), new Set([9])), { items: rows(5, 4), before: 0 });
  assert.deepEqual(withoutShown(rows(5, 4), new Set([5, 4])), { items: [], before: 2 });
});

test("the audit query carries the page and the object type only when one is chosen", () => {
  assert.equal(auditQuery({ offset: 0, limit: 50, objectType: "" }), "/audit?offset=0&limit=50");
  assert.equal(auditQuery({ offset: 25, limit: 25, objectType: "api_token" }), "/audit?offset=25&limit=25&object_type=api_token");
});

test("a refused new user's error goes to the field it is about", () => {
  assert.equal(createUserErrorField(409, "username 'tess' is taken"), "username");
  assert.equal(createUserErrorField(403, "only the system administrator grants the system role"), "role");
  assert.equal(createUserErrorField(404, "no clinic 7"), "clinic_id");
  assert.equal(createUserErrorField(403, "administrators only"), null);
  assert.equal(createUserErrorField(500, "boom"), null);
});

test("states in words; the rows the server would refuse to change are locked with why", () => {
  assert.equal(activeText({ disabled: false }), "active");
  assert.equal(activeText({ disabled: true }), "deactivated");
  assert.equal(tokenStateText({ revoked_at: null }, 0), "active");
  assert.equal(tokenStateText({ revoked_at: AT }, 0), "revoked 2026-12-24 14:05:03");
  const clinicAdmin = { id: 2, role: "admin" };
  const system = { id: 1, role: "system" };
  assert.match(lockedReason({ id: 2, role: "admin" }, clinicAdmin), /yourself/);
  assert.match(lockedReason({ id: 1, role: "system" }, clinicAdmin), /system administrator/);
  assert.equal(lockedReason({ id: 1, role: "system" }, { id: 3, role: "system" }), null);
  assert.equal(lockedReason({ id: 5, role: "therapist" }, clinicAdmin), null);
  assert.equal(lockedReason({ id: 5, role: "therapist" }, system), null);
});

test("#/admin is the administrator's screen and needs a login", () => {
  assert.deepEqual(matchRoute("#/admin"), { screen: "admin", params: {} });
  assert.equal(needsLogin("#/admin"), true);
});

test("#/setup on a console already set up goes to the console, or to the login", () => {
  assert.equal(isSetupHash("#/setup?token=x"), true);
  assert.equal(isSetupHash("#/patients"), false);
  assert.equal(setupDoneRoute(false, true), "#/patients");
  assert.equal(setupDoneRoute(false, false), "#/login");
  assert.equal(setupDoneRoute(true, false), null);
  assert.equal(setupDoneRoute(true, true), null);
  // The server could not say (no answer): the setup screen shows, as before.
  assert.equal(setupDoneRoute(undefined, true), null);
});
