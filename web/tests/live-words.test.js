// The live page's words for a stop, the routine's progress and the alarm history
// (format.js): what a therapist reads after an E-STOP, a fault or a reload.
import assert from "node:assert/strict";
import { test } from "node:test";
import { alarmLine, legAfterStop, progressText, relayedText, stopSentence } from "../format.js";

test("a stop in words: what, which joint, when into the session", () => {
  assert.equal(stopSentence("estop_command", null, 12.44), "E-STOP pressed at 12.4 s");
  assert.equal(stopSentence("sensor_stuck", "knee", 3.21), "Stopped: knee encoder frozen (sensor_stuck) at 3.2 s");
  assert.equal(stopSentence("sensor_stuck", null, 3.21), "Stopped: a joint's encoder frozen (sensor_stuck) at 3.2 s");
  assert.equal(stopSentence("heartbeat", null, 1.18, true),
    "The session stopped because this page was closed or reloaded (no heartbeat) at 1.2 s");
  assert.equal(stopSentence("heartbeat", null, 1.18, false),
    "Stopped: the page controlling it stopped sending its heartbeat (heartbeat) at 1.2 s");
  assert.equal(stopSentence("some_new_fault", null, 2), "Stopped: some new fault (some_new_fault) at 2.0 s");
  assert.equal(stopSentence("none", null, 2), "");
});

test("the leg after a stop: held while a hold or release phase drives it, else torque off", () => {
  assert.equal(legAfterStop({ right: 1 }, { right: true }), "holding the leg");
  assert.equal(legAfterStop({ right: 2 }, { right: true }), "releasing the leg");
  assert.equal(legAfterStop({ left: 3, right: 1 }, { left: false, right: true }), "holding the leg");
  assert.equal(legAfterStop({ right: 3 }, { right: false }), "torque off");
  assert.equal(legAfterStop({ right: 4 }, { right: false }), "torque off");
});

const acl = (done, left) => ({ unit: "repetition", index: 2, count: 3, done_s: done, routine_s: 54, left_s: left });

test("progress as a therapist counts it; time left stands still, and says why, when paused or stopped", () => {
  assert.deepEqual(progressText(acl(20, 34), "running"), { count: "repetition 2 of 3", left: "34 s" });
  assert.deepEqual(progressText(acl(20, 34), "paused"), { count: "repetition 2 of 3", left: "34 s (paused)" });
  assert.deepEqual(progressText(acl(20, 33.2), "estopped"), { count: "repetition 2 of 3", left: "34 s (stopped)" });
  assert.deepEqual(progressText(acl(20, 34), "estopped", true, "estopped"), { count: "stopped at repetition 2 of 3", left: "34 s (ended)" });
  assert.deepEqual(progressText({ ...acl(54, 0), index: 3 }, "lead_out", true, "finished"), { count: "3 of 3 repetitions done", left: "0 s" });
  assert.deepEqual(progressText({ unit: "cycle", index: 14, count: 20, done_s: 80, routine_s: 120, left_s: 40 }, "running"),
    { count: "cycle 14 of 20", left: "40 s" });
  assert.equal(progressText({ ...acl(20, 592), routine_s: 600 }, "estopped").left, "9 min 52 s (stopped)");
  assert.equal(progressText({ ...acl(20, 60), routine_s: 600 }, "running").left, "1 min 0 s");
  assert.equal(progressText(acl(0, 54), "lead_in").count, "lead-in, then repetition 2 of 3");
  assert.deepEqual(progressText({ ...acl(54, 0), index: 3 }, "finished"), { count: "all 3 repetitions done", left: "0 s" });
  assert.deepEqual(progressText(null, "running"), { count: "—", left: "—" });
});

test("the alarm history: each event stamped with its own session time", () => {
  assert.deepEqual(alarmLine({ kind: "fault", t: 1.18, detail: { fault: "heartbeat" } }, true),
    { text: "1.18 s · The session stopped because this page was closed or reloaded (no heartbeat)", error: true });
  assert.deepEqual(alarmLine({ kind: "fault", t: 3.2, detail: { fault: "sensor_stuck", joint: "knee" } }),
    { text: "3.20 s · Stopped: knee encoder frozen (sensor_stuck)", error: true });
  assert.deepEqual(alarmLine({ kind: "command", t: 12.4, detail: { command: "estop" } }), { text: "12.40 s · E-STOP pressed", error: true });
  assert.deepEqual(alarmLine({ kind: "command", t: 14, detail: { command: "acknowledge" } }), { text: "14.00 s · acknowledge sent", error: false });
  assert.deepEqual(alarmLine({ kind: "command_refused", t: 15, detail: { command: "start", reason: "the leg is moving" } }),
    { text: "15.00 s · start refused: the leg is moving", error: true });
  assert.deepEqual(alarmLine({ kind: "state", t: 2, detail: { state: "lead_in" } }), { text: "2.00 s · state: lead-in", error: false });
  assert.deepEqual(alarmLine({ kind: "ready", t: null, detail: {} }), { text: "ready", error: false });
});

test("a session another station runs, watched from here, says where it runs and that its controls are there", () => {
  assert.equal(relayedText({ station: "ward-a", station_url: "http://ward-a:8000" }),
    "Watching from here — this session runs on station ward-a (http://ward-a:8000). Its controls, its E-STOP and its 3D view are on that station.");
  assert.equal(relayedText({ station: "ward-a", station_url: null }),
    "Watching from here — this session runs on station ward-a. Its controls, its E-STOP and its 3D view are on that station.");
});
