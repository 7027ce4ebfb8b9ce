// The router's path matching (router.js) and the screens it names.
import assert from "node:assert/strict";
import { readFileSync, existsSync } from "node:fs";
import { test } from "node:test";
import { ROUTES, currentHash, matchRoute, needsLogin, setupRedirect, setupToken } from "../router.js";

test("each screen's hash gives its screen and parameters", () => {
  const cases = [
    ["#/setup?token=abc", "setup", {}],
    ["#/login", "login", {}],
    ["#/patients", "patients", {}],
    ["#/patients?q=x", "patients", {}],
    ["#/patients/new", "patient-form", { id: null }],
    ["#/patients/12/edit", "patient-form", { id: 12 }],
    ["#/patients/12/new-session", "new-session", { patientId: 12 }],
    ["#/patients/12", "patient", { id: 12 }],
    ["#/sessions/7/live", "live", { id: 7 }],
    ["#/sessions/7/replay", "replay", { id: 7 }],
    ["#/sessions/7", "summary", { id: 7 }],
  ];
  for (const [hash, screen, params] of cases) assert.deepEqual(matchRoute(hash), { screen, params }, hash);
});

test("a hash no route knows matches none; ids are numbers only", () => {
  assert.equal(matchRoute("#/nowhere"), null);
  assert.equal(matchRoute("#/sessions/abc"), null);
  assert.equal(matchRoute("#/sessions/7/live/x"), null);
  // Not an id: the list's own route (its pattern has no end anchor).
  assert.deepEqual(matchRoute("#/patients/abc"), { screen: "patients", params: {} });
});

test("no hash is the patients' list; setup and login need no user", () => {
  assert.equal(currentHash(""), "#/patients");
  assert.equal(currentHash("#/login"), "#/login");
  assert.equal(needsLogin("#/setup?token=x"), false);
  assert.equal(needsLogin("#/login"), false);
  assert.equal(needsLogin("#/patients"), true);
});

test("the server's /setup link goes to the page's own #/setup route with its token", () => {
  assert.equal(setupRedirect("/setup", "?token=t0k"), "/#/setup?token=t0k");
  assert.equal(setupRedirect("/", "?token=t0k"), null);
  assert.equal(setupToken("#/setup?token=t0k"), "t0k");
  assert.equal(setupToken("#/setup"), "");
});

test("every route's screen is a module with render(), and app.js routes to it", () => {
  const app = readFileSync(new URL("../app.js", import.meta.url), "utf8");
  for (const name of new Set(ROUTES.map((r) => r[1]))) {
    const file = new URL(`../screens/${name}.js`, import.meta.url);
    assert.ok(existsSync(file), `screens/${name}.js`);
    assert.match(readFileSync(file, "utf8"), /export async function render\(root/, name);
    assert.ok(app.includes(`"./screens/${name}.js"`), `app.js imports screens/${name}.js`);
  }
});
