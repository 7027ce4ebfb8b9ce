// Dates, session names, the end's progress, the stop's words and event times (format.js):
// the words the live page, the report and the replay share.
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  alarmLine, compareRows, controllerChoice, finalProgressText, furthestProgress, liveMessageEntry, sessionName, sessionOrigin,
  sessionStamp, stopStateWords, trackingFigures, when, whenDay,
} from "../format.js";

// A local time (the browser's zone), so that the test holds in every time zone.
const local = (...parts) => new Date(...parts).getTime() / 1000;

test("dates are ISO-like and 24-hour, never the US order", () => {
  assert.equal(when(local(2026, 11, 24, 14, 5, 3)), "2026-12-24 14:05");
  assert.equal(when(local(2026, 11, 24, 14, 5, 3), true), "2026-12-24 14:05:03");
  assert.equal(when(local(2027, 0, 2, 3, 4, 5)), "2027-01-02 03:04");
  assert.equal(whenDay(local(2026, 11, 24, 23, 59)), "2026-12-24");
  assert.equal(when(null), "—");
  assert.equal(when(undefined), "—");
  assert.doesNotMatch(when(local(2026, 11, 24, 14, 5)), /\//);
});

test("a session is named by its number among the patient's sessions", () => {
  assert.equal(sessionName(3), "Session 3");
  assert.equal(sessionName(undefined), "Session");
});

test("at the end the count says how far the routine got, never a reset count", () => {
  const p = (index, done) => ({ unit: "cycle", index, count: 67, done_s: done, routine_s: 402, left_s: 402 - done });
  assert.equal(finalProgressText(p(67, 402), "finished"), "67 of 67 cycles done");
  assert.equal(finalProgressText(p(14, 80), "stopped"), "stopped at cycle 14 of 67");
  assert.equal(finalProgressText({ unit: "repetition", index: 1, count: 1 }, "finished"), "1 of 1 repetition done");
  assert.equal(finalProgressText(null, "finished"), "—");
  // the furthest of one start's documents is kept: a later reset one does not replace it
  assert.deepEqual(furthestProgress(p(14, 80), p(1, 0)), p(14, 80));
  assert.deepEqual(furthestProgress(p(14, 80), p(15, 86)), p(15, 86));
  assert.deepEqual(furthestProgress(null, p(1, 0)), p(1, 0));
});

test("the E-STOP button and the stop panel read the same words at each moment", () => {
  const cases = [
    [{ right: 1 }, { right: true }, "held", "Stopped — holding the leg", "The loop is holding the leg."],
    [{ right: 2 }, { right: true }, "releasing", "Stopped — releasing the leg", "The loop is releasing the leg."],
    [{ left: 2, right: 1 }, { left: true, right: true }, "releasing", "Stopped — releasing the leg", "The loop is releasing the leg."],
    [{ right: 3 }, { right: false }, "off", "Stopped — torque off", "The torque is off."],
    [{ right: 4 }, { right: false }, "off", "Stopped — torque off", "The torque is off."],
  ];
  for (const [phase, on, key, button, panel] of cases) {
    assert.deepEqual(stopStateWords(phase, on), { key, button, panel });
  }
});

test("event times count from the Start the server recorded, as the report's do", () => {
  const events = [
    { kind: "ready", t: null, detail: {} },
    { kind: "command", t: 0.05, detail: { command: "start" } },
    { kind: "state", t: 0.21, detail: { state: "lead_in" } },
    { kind: "fault", t: 12.61, detail: { fault: "estop_command" } },
  ];
  assert.equal(sessionOrigin(events), 0.21);
  assert.equal(sessionOrigin([{ kind: "state", t: 0.1, detail: { state: "idle" } }]), null);
  assert.equal(sessionStamp(12.61, 0.21), "12.40 s · ");
  assert.equal(sessionStamp(0.05, 0.21), "before the start · ");
  assert.equal(sessionStamp(null, 0.21), "");
  assert.equal(sessionStamp(3.5, null), "3.50 s · "); // the Start not known yet: the loop's time
  assert.deepEqual(alarmLine(events[3], false, 0.21), { text: "12.40 s · E-STOP pressed", error: true });
  // the live socket's alarm carries the server's time, never the browser's
  const entry = liveMessageEntry({ type: "alarm", fault: "estop_command", t: 12.61 });
  assert.equal(entry.t, 12.61);
  assert.equal(`${sessionStamp(entry.t, 0.21)}${entry.body}`, "12.40 s · E-STOP pressed");
  assert.equal(liveMessageEntry({ type: "samples" }), null);
});

test("tracking figures are the report's when it is given, one definition on every screen", () => {
  const session = { routine: "gait", legs_run: "both", status: "finished",
    metrics: { joints: { left_hip: { rmse_deg: 0.332, max_abs_deg: 1, torque_peak: 20 } } } };
  const report = { joints: [{ leg: "left", joint: "hip", tracking_rms_deg: 0.3149, tracking_worst_deg: 0.9, torque_applied_peak: 19 },
    { leg: "right", joint: "hip", tracking_rms_deg: 0.29, tracking_worst_deg: 0.8, torque_applied_peak: 18 }] };
  assert.deepEqual(trackingFigures(session, report).left_hip, { rms: 0.3149, max: 0.9, peak: 19 });
  assert.deepEqual(trackingFigures(session, null).left_hip, { rms: 0.332, max: 1, peak: 20 });
  // one leg: the joint's own name
  assert.deepEqual(Object.keys(trackingFigures({}, { joints: [{ leg: "right", joint: "knee", tracking_rms_deg: 1 }] })), ["knee"]);
  const rows = compareRows([session, session], [report, null]);
  assert.deepEqual(rows.find((r) => r[0] === "left_hip tracking RMS [°]"), ["left_hip tracking RMS [°]", "0.31", "0.33"]);
});

test("a controller's choice is its name and its summary's first words", () => {
  assert.equal(controllerChoice({ name: "antsmc", summary: "adaptive nonsingular terminal sliding mode (paper 001, eq. 10–20); outside" }),
    "antsmc — adaptive nonsingular terminal sliding mode");
  assert.equal(controllerChoice({ name: "hybrid", summary: "hybrid position–force: PID (11)" }), "hybrid — hybrid position–force");
  assert.equal(controllerChoice({ name: "x" }), "x");
});
