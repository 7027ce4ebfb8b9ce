// The console's figures and times on screen (format.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  chartLegs, compareRows, decayedWorst, eventLine, fmt, jointNames, latenessText, liveMessageLine, metricsRows,
  plannedDuration, romGeometry, sessionHref, sessionLength, timeLeftText, uploadChoices, uploadErrorPlace, uploadLimitsText,
} from "../format.js";

test("fmt: a dash for none, 2 decimals below 100, none from 100", () => {
  assert.equal(fmt(null), "—");
  assert.equal(fmt(undefined), "—");
  assert.equal(fmt(3.14159), "3.14");
  assert.equal(fmt(-99.999), "-100.00");
  assert.equal(fmt(123.6), "124");
  assert.equal(fmt(-150), "-150");
  assert.equal(fmt("knee"), "knee");
  assert.equal(fmt(0), "0.00");
});

test("timeLeftText counts down a known length, else shows the session time", () => {
  assert.equal(timeLeftText(30, 12.4), "18 s");
  assert.equal(timeLeftText(30, 31), "0 s");
  assert.equal(timeLeftText(null, 12.44), "t = 12.4 s");
  assert.equal(timeLeftText(0, 2), "t = 2.0 s");
});

test("lateness: the worst decays 1 % a message and warns above 1 ms", () => {
  assert.equal(decayedWorst(0.002, 0.0001), 0.002 * 0.99);
  assert.equal(decayedWorst(0.001, 0.005), 0.005);
  assert.deepEqual(latenessText(0.0005), { text: "worst lateness 0.50 ms", className: "ok" });
  assert.deepEqual(latenessText(0.00125), { text: "worst lateness 1.25 ms", className: "warn" });
  assert.equal(latenessText(0.001).className, "ok");
});

test("plannedDuration adds the lead-in and lead-out; none without a duration", () => {
  assert.equal(plannedDuration({ config: { duration: 20, lead_in: 2, lead_out: 3 } }), 25);
  assert.equal(plannedDuration({ config: { session: { duration: 10 } } }), 10);
  assert.equal(plannedDuration({ config: { repetitions: 3 } }), null);
  assert.equal(plannedDuration({}), null);
});

test("jointNames and chartLegs follow the routine and the legs run", () => {
  assert.deepEqual(jointNames({ routine: "gait" }), ["hip", "knee"]);
  assert.deepEqual(jointNames({ routine: "sit_to_stand" }), ["knee", "ankle"]);
  assert.deepEqual(jointNames({ routine: "custom", config: { session: { routine: "gait" } } }), ["hip", "knee"]);
  assert.deepEqual(chartLegs({ legs_run: "both" }), ["left", "right"]);
  assert.deepEqual(chartLegs({ legs_run: "left" }), ["left"]);
  assert.deepEqual(chartLegs({}), ["right"]);
});

test("sessionHref opens a session that can still run on its live page", () => {
  assert.equal(sessionHref({ id: 4, status: "running" }), "#/sessions/4/live");
  assert.equal(sessionHref({ id: 4, status: "idle" }), "#/sessions/4/live");
  assert.equal(sessionHref({ id: 4, status: "completed" }), "#/sessions/4");
  assert.equal(sessionHref({ id: 4, status: "faulted" }), "#/sessions/4");
});

test("liveMessageLine: faults and alarms are errors, events are not, samples none", () => {
  // A state message (the snapshot, sent on connect too) makes no line: its time is not the fault's.
  assert.equal(liveMessageLine({ type: "state", state: "faulted", fault: "tracking", t: 71.97 }), null);
  assert.equal(liveMessageLine({ type: "state", state: "running", fault: "none" }), null);
  assert.deepEqual(liveMessageLine({ type: "alarm", t: 1.18, fault: "heartbeat" }),
    { error: true, text: "1.18 s · Stopped: the page controlling it stopped sending its heartbeat (heartbeat)" });
  assert.deepEqual(liveMessageLine({ type: "alarm", t: 2, message: "late" }), { error: true, text: "2.00 s · late" });
  assert.deepEqual(liveMessageLine({ type: "alarm" }), { error: true, text: "— s · alarm" });
  assert.deepEqual(liveMessageLine({ type: "refused", command: "start", reason: "the leg is moving", t: 9.5 }),
    { error: true, text: "9.50 s · start refused: the leg is moving" });
  assert.deepEqual(liveMessageLine({ type: "event", kind: "pause_all", detail: { by: "x", nested: { a: 1 } } }), { error: false, text: "pause all: by x" });
  assert.equal(liveMessageLine({ type: "samples" }), null);
});

test("eventLine and sessionLength", () => {
  assert.equal(eventLine({ t: 1.234, kind: "start", detail: {} }), "1.23 s · start");
  assert.equal(eventLine({ t: null, kind: "created", detail: { a_b: 1, c: [1] } }), "created: a b 1");
  assert.equal(sessionLength({ started_at: 100, ended_at: 190 }), "1.5 min");
  assert.equal(sessionLength({ started_at: 100 }), "—");
});

test("metricsRows flattens nested figures with their path", () => {
  assert.deepEqual(metricsRows({ joints: { knee: { rmse_deg: 1.5 } }, peaks: [1, 200], note: null }), [
    ["joints · knee · rmse_deg", "1.50"], ["peaks", "1.00, 200"], ["note", "—"]]);
});

test("compareRows puts two sessions' figures side by side, joints sorted", () => {
  const a = { routine: "gait", legs_run: "right", status: "completed", started_at: 1000, ended_at: 1120, pain_score: 2,
    metrics: { joints: { knee: { rmse_deg: 1, max_abs_deg: 2, torque_peak: 30 } } } };
  const b = { routine: "gait", legs_run: "left", status: "stopped", metrics: { joints: { hip: { rmse_deg: 3 } } } };
  const rows = compareRows([a, b]);
  assert.deepEqual(rows.map((r) => r[0]), ["Routine", "Status", "Length", "hip tracking RMS [°]", "hip max error [°]",
    "hip peak torque [N·m]", "knee tracking RMS [°]", "knee max error [°]", "knee peak torque [N·m]", "Pain (0–10)", "Comfort (0–10)"]);
  assert.deepEqual(rows[0], ["Routine", "gait · right", "gait · left"]);
  assert.deepEqual(rows[2], ["Length", "2.0 min", "—"]);
  assert.deepEqual(rows[3], ["hip tracking RMS [°]", "—", "3.00"]);
  assert.deepEqual(rows[6], ["knee tracking RMS [°]", "1.00", "—"]);
  assert.deepEqual(rows.at(-2), ["Pain (0–10)", "2.00", "—"]);
});

test("romGeometry: the effective ROM is the intersection, on a scale 10° wider", () => {
  const g = romGeometry([-10, 120], { min_deg: 0, max_deg: 130 });
  assert.equal(g.lo, 0);
  assert.equal(g.hi, 120);
  assert.equal(g.pct(-20), 0);
  assert.equal(g.pct(140), 100);
  assert.equal(g.pct(60), 50);
  const none = romGeometry([0, 100], undefined);
  assert.deepEqual([none.lo, none.hi, none.pct(-10), none.pct(110)], [0, 100, 0, 100]);
});

test("uploadLimitsText writes the server's limits with 3 significant digits", () => {
  assert.equal(uploadLimitsText([
    { name: "repetitions", min: 1, max: 10 },
    { name: "duration_s", min: 1, max: 600, unit: "s" },
    { name: "rate_hz", min: 0, max: 1000.4, unit: "Hz" },
    { name: "max_step_deg", min: 0.12345, max: null, unit: "°" },
    { name: "free", min: null, max: null }]),
  "duration s 1–600 s, rate hz at most 1000 Hz, max step deg at least 0.123 °");
  assert.equal(uploadLimitsText(undefined), "");
});

test("uploadErrorPlace puts a refusal at its parameter or at the file's line", () => {
  assert.deepEqual(uploadErrorPlace({ loc: ["query", "name"], msg: "too long" }),
    { field: "name", line: undefined, column: undefined, message: "too long" });
  assert.deepEqual(uploadErrorPlace({ loc: ["body", "line", 7, "knee [deg]"], msg: "outside the ROM" }),
    { field: "file", line: 7, column: "knee [deg]", message: "line 7, column “knee [deg]”: outside the ROM" });
  assert.equal(uploadErrorPlace({ loc: ["body", "line", 7], msg: "line 7 is short" }).message, "line 7 is short");
  assert.equal(uploadErrorPlace({ loc: ["path", "patient_id"], msg: "x" }), null);
  assert.equal(uploadErrorPlace({ msg: "x" }), null);
});

test("uploadChoices reads the server's enums, keeping the known ones otherwise", () => {
  const known = { device: ["knee_ankle"], format: ["csv"], side: ["r", "l"] };
  const doc = { paths: { "/api/v1/patients/{patient_id}/routines": { post: { parameters: [
    { name: "side", schema: { anyOf: [{ enum: ["r", "l", "both"] }, { type: "null" }] } },
    { name: "format", schema: { enum: ["csv", "mot"] } },
    { name: "other", schema: { enum: ["x"] } }] } } } };
  assert.deepEqual(uploadChoices(doc, known), { device: ["knee_ankle"], format: ["csv", "mot"], side: ["r", "l", "both"] });
  assert.deepEqual(uploadChoices(null, known), known);
  assert.deepEqual(uploadChoices({ paths: {} }, known), known);
});

test("bridgeOption and bridgePortsText: a device's state and its ports", async () => {
  const { bridgeOption, bridgePortsText } = await import("../format.js");
  const ready = { name: "sim", kind: "simulator", state: "ready", ports: [] };
  assert.equal(bridgeOption(ready), "sim (simulator)");
  assert.equal(bridgePortsText(ready), "");
  const knee = { name: "knee_ankle", kind: "hardware", state: "not connected", ports: [
    { role: "knee drive", kind: "CAN (socketcan)", port: "can0", present: false },
    { role: "ankle", kind: "MX-106 serial", port: "/dev/ttyUSB0", present: true }] };
  assert.equal(bridgeOption(knee), "knee_ankle (hardware) — not connected");
  assert.equal(bridgePortsText(knee), "Not connected. knee drive: can0 (CAN (socketcan)) missing; ankle: /dev/ttyUSB0 (MX-106 serial) present.");
  assert.equal(bridgePortsText({ ...knee, state: "in use" }).split(".")[0], "In use by a running session");
});
