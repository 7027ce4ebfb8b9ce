// The clinical report's dose and last-session words (components/report-text.js): whole
// repetitions or cycles, never a fraction; the routine as changed during the session; the
// last session compared leg by leg, or the reason it cannot be.
import assert from "node:assert/strict";
import { test } from "node:test";
import { doseCountText, doseRows, plannedText, previousText, routineRows } from "../components/report-text.js";

const dose = (extra) => ({
  unit: "repetition", planned_by: "duration", cycles_planned: 1, cycles_done: 1, partial_cycle: null,
  partial_cycle_done: null, adjusted_from_cycle: null, routine_time_planned: 20.0, routine_time_done: 20.0,
  cycle_duration: 17.952, active_time: 24.0, paused_time: 0.0, lead_in: 2.0, lead_out: 2.0, amplitude: null, ...extra,
});

test("a routine planned by its duration counts whole repetitions and names its partial one", () => {
  const d = dose({ partial_cycle: 2.05, partial_cycle_done: true });
  assert.equal(doseCountText(d), "1 of 1 repetition, plus a partial one of 2.0 s");
  assert.equal(doseCountText({ ...d, cycles_done: 0, partial_cycle_done: false, routine_time_done: 10.0 }),
    "0 of 1 repetition, plus a partial one of 2.0 s not reached");
  const gait = dose({ unit: "gait cycle", cycles_planned: 3, cycles_done: 3, partial_cycle: 2.0, partial_cycle_done: true });
  assert.equal(doseCountText(gait), "3 of 3 gait cycles, plus a partial one of 2.0 s");
  for (const text of [doseCountText(d), doseCountText(gait)]) assert.doesNotMatch(text, /\d\.\d+ planned|1\.1/);
});

test("a routine shorter than one repetition says so, with no count of nothing", () => {
  const d = dose({ cycles_planned: 0, cycles_done: 0, partial_cycle: 4.0, partial_cycle_done: true, routine_time_planned: 4.0 });
  assert.equal(doseCountText(d), "no complete repetition: the routine is one partial repetition of 4.0 s (a whole one is 18.0 s)");
});

test("a whole plan reads n of n", () => {
  assert.equal(doseCountText(dose({ planned_by: "repetitions", cycles_planned: 3, cycles_done: 3 })), "3 of 3 repetitions");
  assert.equal(doseCountText(dose({ cycles_done: null })), "not known (the plan could not be rebuilt)");
});

test("after a change the planned figure is the routine as changed, the same in both sections", () => {
  const d = dose({ unit: "gait cycle", cycles_planned: 120, cycles_done: 17, adjusted_from_cycle: 11,
    routine_time_planned: 610.0, routine_time_done: 99.9, cycle_duration: 5.0 });
  const routine = { controller: "hybrid", legs: "both", pace: "realtime", duration: 600.0, repetitions: null };
  assert.equal(plannedText(routine, d), "610.0 s of routine (as changed from gait cycle 11 on)");
  const planned = Object.fromEntries(routineRows(routine, d)).Planned;
  const rows = Object.fromEntries(doseRows(d));
  assert.equal(planned, "610.0 s of routine (as changed from gait cycle 11 on)");
  assert.equal(rows["Gait cycles done"], "17 of 120 gait cycles");
  assert.equal(rows["Routine time"], "99.9 s of 610.0 s");
  assert.ok(!`${planned} ${Object.values(rows).join(" ")}`.includes("600.0"));
  const byCount = { ...routine, duration: null, repetitions: 5 };
  assert.equal(plannedText(byCount, dose({ unit: "gait cycle", cycles_planned: 5, adjusted_from_cycle: 3 })),
    "5 gait cycles (as changed from gait cycle 3 on)");
  assert.equal(plannedText(byCount, dose({ unit: "gait cycle", cycles_planned: 5 })), "5 gait cycles");
});

test("the last session's words agree with the table: compared, partly, or not at all", () => {
  const day = " (2026-12-23)";
  assert.equal(previousText({ legs_run: "right", legs_compared: ["right"] }, ["right"], "Session 2", day),
    "Compared with Session 2 (2026-12-23), the patient's previous completed session of this routine.");
  assert.equal(previousText({ legs_run: "right", legs_compared: ["right"] }, ["left", "right"], "Session 2", day),
    "Compared with Session 2 (2026-12-23), the patient's previous completed session of this routine (right leg). "
    + "It ran the right leg only: the left leg has no previous figures.");
  assert.equal(previousText({ legs_run: "both", legs_compared: ["left", "right"] }, ["left", "right"], "Session 2", day),
    "Compared with Session 2 (2026-12-23), the patient's previous completed session of this routine (left and right legs).");
  const none = previousText({ legs_run: "right", legs_compared: [] }, ["right"], "Session 2", day);
  assert.equal(none, "Session 2 (2026-12-23), the patient's previous completed session of this routine, has no "
    + "range-of-motion figures for the right leg: nothing to compare.");
  assert.doesNotMatch(none, /Compared with/);
  assert.equal(previousText(null, ["right"], "", ""), "No previous completed session of this routine on these legs to compare with.");
});
