// The live page's own words (format.js, adjust-text.js): every recorded event kind in words (never
// JSON), the time left from the routine as adjusted (frozen while paused, none once ended),
// and the alarm list kept in time order (the head's newest alarm is the newest by time).
import assert from "node:assert/strict";
import { test } from "node:test";
import { insertEntry, liveTimeLeft, progressShown } from "../adjust-text.js";
import { alarmEntry } from "../format.js";

const body = (e, reloaded) => alarmEntry(e, reloaded).body;
const noJson = (text) => assert.ok(!/[{}[\]"]/.test(text), `raw JSON in ${JSON.stringify(text)}`);

test("every event kind the history can hold reads in words", () => {
  const cases = [
    [{ kind: "adjusted", t: 58.19, detail: { from_cycle: 11, routine_s: 610, settings: { cycle_duration: [6, 5] }, unit: "cycle" } },
      "From cycle 11 on: period 6.0 s → 5.0 s", false],
    [{ kind: "adjusted", t: 3, detail: { from_cycle: 2, unit: "repetition", settings: { rom_scale: [[1, 1], [1, 0.5]] }, routine_s: 50 } },
      "From repetition 2 on: ankle excursion 100 % → 50 %", false],
    [{ kind: "take_over", t: 4, detail: {} }, "control taken over by another page", false],
    [{ kind: "marker", t: 5, detail: { label: "patient coughed" } }, "marker: patient coughed", false],
    [{ kind: "marker", t: 5, detail: {} }, "marker", false],
    [{ kind: "command", t: 6, detail: { command: "pause" } }, "pause sent", false],
    [{ kind: "command", t: 6, detail: { command: "estop", via: "socket" } }, "E-STOP pressed", true],
    [{ kind: "command", t: null, detail: {} }, "a command sent", false],
    [{ kind: "command_refused", t: 7, detail: { command: "adjust", reason: "the session is stopping" } },
      "adjust refused: the session is stopping", true],
    [{ kind: "state", t: 0, detail: { state: "lead_in" } }, "state: lead-in", false],
    [{ kind: "state", t: 9, detail: { state: "lead_out" } }, "state: lead-out", false],
    [{ kind: "fault", t: 3.2, detail: { fault: "sensor_stuck", joint: "knee" } }, "Stopped: knee encoder frozen (sensor_stuck)", true],
    [{ kind: "unattended", t: 80, detail: { state: "idle", unattended_s: 120.4, limit_s: 120 } },
      "ended: nobody attended it for 120.4 s (idle)", false],
    [{ kind: "ended", t: 90, detail: { status: "finished", outcome: { state: "finished", fault: "none" } } }, "session ended (finished)", false],
    [{ kind: "ready", t: null, detail: {} }, "ready", false],
    [{ kind: "ready", t: null, detail: { note: "both legs run the same routine" } }, "ready: both legs run the same routine", false],
    [{ kind: "failed", t: null, detail: { message: "no device" } }, "the session could not start: no device", true],
    [{ kind: "interrupted", t: null, detail: { reason: "migrate-db", last_sample_at: 1700000000 } },
      "interrupted: the console's server stopped while the session ran (migrate-db)", true],
    // A kind this page does not know yet: its name and its plain values, in words.
    [{ kind: "some_new_thing", t: 1, detail: { joint: "knee", limit_s: 2, nested: { a: 1 } } },
      "some new thing: joint knee, limit s 2", false],
    [{ kind: "other", t: 1, detail: null }, "other", false],
  ];
  for (const [e, words, error] of cases) {
    const entry = alarmEntry(e);
    assert.deepEqual([entry.body, entry.error, entry.t], [words, error, e.t ?? null], e.kind);
    noJson(entry.body);
  }
  assert.equal(body({ kind: "fault", t: 1.18, detail: { fault: "heartbeat" } }, true),
    "The session stopped because this page was closed or reloaded (no heartbeat)");
});

const doc = (at, done, routine, extra = {}) => ({ unit: "cycle", index: Math.floor(done / 6) + 1, count: 120, done_s: done, routine_s: routine, left_s: routine - done, at, ...extra });

test("the progress shown: newest by loop time, the routine as adjusted, frozen while paused", () => {
  // The adjustment (6 s → 5 s from cycle 11) makes the routine 610 s.
  let shown = progressShown(null, doc(60, 58, 720));
  shown = progressShown(shown, doc(61, 59, 610), { routineS: 610 });
  assert.equal(shown.left_s, 551);
  // Samples queued before the adjustment, delivered after it: older news, ignored.
  assert.equal(progressShown(shown, doc(59.5, 57.5, 720), { routineS: 610 }), shown);
  // Same loop time, computed before the change: the routine is still the adjusted one.
  assert.equal(progressShown(shown, doc(61, 59, 720), { routineS: 610 }).left_s, 551);
  // Paused: frozen at what was shown (a later document cannot make it rise or fall).
  const paused = progressShown(shown, doc(63, 56, 610), { routineS: 610, frozen: true });
  assert.equal(paused.left_s, 551);
  assert.equal(progressShown(paused, doc(65, 61, 610), { routineS: 610, frozen: true }).left_s, 551);
  // Running again: never rises within one start, even from a smaller document.
  assert.equal(progressShown(paused, doc(66, 57, 610), { routineS: 610 }).left_s, 551);
  assert.equal(progressShown(paused, doc(67, 62, 610), { routineS: 610 }).left_s, 548);
  // A start again (since: its loop time) counts from the beginning.
  const again = progressShown(paused, doc(90, 0, 600), { since: 90 });
  assert.deepEqual([again.done_s, again.left_s], [0, 600]);
  assert.equal(progressShown(null, null), null);
});

test("time left in words: counts down, says why it stands, and none once ended", () => {
  const p = doc(1, 63, 610);
  assert.equal(liveTimeLeft(p, "running"), "9 min 7 s");
  assert.equal(liveTimeLeft(p, "paused"), "9 min 7 s (paused)");
  assert.equal(liveTimeLeft(p, "estopped"), "9 min 7 s (stopped)");
  assert.equal(liveTimeLeft(p, "lead_in"), "9 min 7 s");
  assert.equal(liveTimeLeft({ ...p, done_s: 600 }, "running"), "10 s");
  assert.equal(liveTimeLeft(p, "estopped", true), "none: the session has ended");
  assert.equal(liveTimeLeft(p, "finished", true), "none: the session has ended");
  assert.equal(liveTimeLeft(null, "running", true), "none: the session has ended");
  assert.equal(liveTimeLeft({ ...p, done_s: 610 }, "finished"), "0 s (routine done)");
  assert.equal(liveTimeLeft(null, "running"), "—");
});

test("the alarm list in time order: the newest by time is last, a repeat is not added", () => {
  const list = [];
  const add = (t, text, error = false) => insertEntry(list, { t, body: text, error });
  assert.equal(add(2, "state: running"), 0);
  // The history heard after a live line: its older events go before it.
  assert.equal(add(0, "state: lead-in"), 0);
  assert.equal(add(2, "state: running"), -1);
  assert.equal(add(null, "control: lost"), 2);
  assert.equal(add(3.5, "pause sent"), 3);
  assert.deepEqual(list.map((x) => x.body), ["state: lead-in", "state: running", "control: lost", "pause sent"]);
});
