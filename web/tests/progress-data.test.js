// The patient page's progress data and profile-version changes (chart-data.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  byOutcome, completed, desiredColour, LEG_COLOURS, LEG_DESIRED_COLOURS, legColour, legendMarker, profileChanges, profileFieldName, profileValue, progressPoints,
  SESSION_STEPS, sessionDate, sessionLabel, sessionTicks, versionHistory,
} from "../chart-data.js";

// Noon UTC: the same calendar day in every time zone within ±11 h.
const DAY = Date.UTC(2026, 11, 22, 12) / 1000;
const session = (number, status, rms, extra = {}) => ({
  number, status, completed: status === "finished", created_at: DAY + (number - 1) * 86400,
  joints: { knee: { tracking_rmse_deg: rms }, ankle: { tracking_rmse_deg: rms + 2 } }, duration_s: 60 * number, ...extra,
});

test("sessions are labelled 'Session n, date' (ISO-like) and ticked at whole numbers only", () => {
  const s = session(3, "finished", 1);
  assert.equal(sessionDate(s.created_at), "2026-12-24");
  assert.equal(sessionLabel(s, 0), "Session 3, 2026-12-24");
  assert.equal(sessionLabel({ created_at: DAY }, 4), "Session 5, 2026-12-22"); // no number: its place
  const labels = new Map([[1, "Session 1, 2026-12-22"], [2, "Session 2, 2026-12-23"]]);
  assert.deepEqual(sessionTicks([1, 1.2, 1.4, 2, 3], labels), ["1\n12-22", "", "", "2\n12-23", ""]);
  assert.ok(SESSION_STEPS.every(Number.isInteger));
});

test("stopped, e-stopped and faulted sessions are apart from the trend", () => {
  const items = [session(1, "finished", 1), session(2, "estopped", 27), session(3, "faulted", 9), session(4, "finished", 2)];
  assert.deepEqual(items.map(completed), [true, false, false, true]);
  assert.equal(completed({ status: "stopped" }), false); // without the API's flag: by status
  assert.deepEqual(byOutcome(items, [1, 2, 3, 4]), { trend: [1, null, null, 4], stopped: [null, 2, 3, null] });
  const p = progressPoints(items);
  assert.deepEqual(p.x, [1, 2, 3, 4]);
  // mean over the joints: (rms + rms + 2) / 2
  assert.deepEqual(p.rms.trend, [2, null, null, 3]);
  assert.deepEqual(p.rms.stopped, [null, 28, 10, null]);
  // each joint its own series, split alike: the ankle's rise is not averaged away
  assert.deepEqual(p.rmsJoints.map((j) => j.name), ["knee", "ankle"]);
  assert.deepEqual(p.rmsJoints[0].values, { trend: [1, null, null, 2], stopped: [null, 27, 9, null] });
  assert.deepEqual(p.rmsJoints[1].values, { trend: [3, null, null, 4], stopped: [null, 29, 11, null] });
  assert.deepEqual(p.minutes.trend, [1, null, null, 4]);
  assert.equal(p.labels.get(2), "Session 2, 2026-12-23");
});

test("one colour per leg, the same for every chart", () => {
  assert.notEqual(LEG_COLOURS.left, LEG_COLOURS.right);
  assert.equal(legColour("left"), LEG_COLOURS.left);
  assert.equal(legColour("right"), LEG_COLOURS.right);
  assert.throws(() => { LEG_COLOURS.left = "#000"; }, TypeError); // defined once, frozen
});

// WCAG 2.1 relative luminance and contrast on white.
const contrastOnWhite = (hex) => {
  const c = [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16) / 255).map((x) => (x <= 0.03928 ? x / 12.92 : ((x + 0.055) / 1.055) ** 2.4));
  return 1.05 / (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2] + 0.05);
};

test("desired is the leg's hue, lighter, and told apart in the legend by its dashed swatch", () => {
  for (const leg of ["left", "right"]) {
    assert.notEqual(desiredColour(leg), legColour(leg));
    assert.ok(contrastOnWhite(desiredColour(leg)) >= 3, `${leg} desired below 3:1`);
    assert.ok(contrastOnWhite(desiredColour(leg)) < contrastOnWhite(legColour(leg)), `${leg} desired not lighter`);
  }
  // each leg's desired colour is nearer its own leg's than the other leg's (the same hue)
  const dist = (a, b) => [1, 3, 5].reduce((sum, i) => sum + Math.abs(parseInt(a.slice(i, i + 2), 16) - parseInt(b.slice(i, i + 2), 16)), 0);
  assert.ok(dist(LEG_DESIRED_COLOURS.left, LEG_COLOURS.left) < dist(LEG_DESIRED_COLOURS.left, LEG_COLOURS.right));
  assert.ok(dist(LEG_DESIRED_COLOURS.right, LEG_COLOURS.right) < dist(LEG_DESIRED_COLOURS.right, LEG_COLOURS.left));
  assert.deepEqual(legendMarker({ stroke: "#1f4fa3" }), { dash: "solid", fill: "#1f4fa3" });
  assert.deepEqual(legendMarker({ stroke: "#5a82c8", dash: [6, 4] }), { dash: "dashed", fill: "transparent" });
});

test("a profile version lists what changed, old → new, in degrees and cm", () => {
  const v1 = { height_m: 1.66, shank_m: 0.43, rom: { knee: { min_deg: 5, max_deg: 95 }, hip: null }, torque_caps: { knee: null }, acl_repetitions: 3 };
  const v2 = { height_m: 1.66, shank_m: 0.45, rom: { knee: { min_deg: 0, max_deg: 110 }, hip: null }, torque_caps: { knee: 15 }, acl_repetitions: 4 };
  assert.deepEqual(profileChanges(v1, v2).map((c) => `${c.field}: ${c.from} → ${c.to}`), [
    "Shank: 43 cm → 45 cm", "Knee ROM min: 5° → 0°", "Knee ROM max: 95° → 110°", "Knee torque cap: — → 15 N·m",
    "ACL repetitions: 3 → 4"]);
  // a joint's ROM set where there was none: each end from "—"
  assert.deepEqual(profileChanges({ rom: { hip: null } }, { rom: { hip: { min_deg: -10, max_deg: 60 } } }).map((c) => [c.field, c.from, c.to]),
    [["Hip ROM min", "—", "-10°"], ["Hip ROM max", "—", "60°"]]);
  assert.deepEqual(profileChanges(v1, v1), []);
  assert.equal(profileFieldName("thigh_m"), "Thigh");
  assert.equal(profileValue("mass_kg", 61.25), "61.3 kg");
  assert.equal(profileValue("gait_amplitude", 0.6), "0.6");
});

test("versionHistory: newest first, each with its changes; the first has none", () => {
  const h = versionHistory([{ version: 2, profile: { mass_kg: 62 } }, { version: 1, profile: { mass_kg: 61 } }]);
  assert.deepEqual(h.map((v) => v.version), [2, 1]);
  assert.deepEqual(h[0].changes, [{ path: "mass_kg", field: "Mass", from: "61 kg", to: "62 kg" }]);
  assert.equal(h[1].changes, null);
});
