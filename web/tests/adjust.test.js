import { test } from "node:test";
import assert from "node:assert/strict";
import { adjustFields, adjustRequest, adjustedText, formField } from "../adjust-text.js";

const GAIT = { cycle_duration: 2.0, cycle_range: [1, 60], amplitude: 0.6 };
const ACL = { cycle_duration: 17.951958020513104, cycle_range: [8, 120], rom_scale: [1, 1] };

test("the fields are the routine's, in seconds and percent, with their ranges", () => {
  assert.deepEqual(adjustFields(GAIT).map((f) => [f.name, f.unit, f.min, f.max, f.value]),
    [["cycle_duration", "s", 1, 60, 2], ["amplitude", "%", 0, 100, 60]]);
  assert.deepEqual(adjustFields(ACL).map((f) => [f.name, f.value]),
    [["cycle_duration", 18], ["knee_excursion", 100], ["ankle_excursion", 100]]);
  assert.deepEqual(adjustFields(null), []);
});

test("only what changed is sent, in SI", () => {
  assert.deepEqual(adjustRequest(GAIT, { cycle_duration: "3", amplitude: "40" }),
    { body: { cycle_duration: 3, amplitude: 0.4 } });
  assert.deepEqual(adjustRequest(GAIT, { cycle_duration: "2", amplitude: "60" }), { body: {} });
  assert.deepEqual(adjustRequest(ACL, { cycle_duration: "18", knee_excursion: "100", ankle_excursion: "50" }),
    { body: { rom_scale: [1, 0.5] } });
});

test("a value that is not a number is named, and nothing is sent", () => {
  assert.deepEqual(adjustRequest(GAIT, { cycle_duration: "", amplitude: "x" }),
    { error: { cycle_duration: "a number", amplitude: "a number" } });
  assert.deepEqual(adjustRequest(GAIT, { cycle_duration: "0.5", amplitude: "150" }),
    { error: { cycle_duration: "between 1 and 60 s", amplitude: "between 0 and 100 %" } });
  assert.deepEqual(adjustRequest(ACL, { cycle_duration: "18", knee_excursion: "5", ankle_excursion: "50" }),
    { error: { knee_excursion: "between 10 and 100 %" } });
});

test("the change in words", () => {
  assert.equal(adjustedText({ from_cycle: 3, unit: "cycle",
    settings: { cycle_duration: [2, 3], amplitude: [0.6, 0.4] } }),
  "From cycle 3 on: period 2.0 s → 3.0 s, amplitude 60 % → 40 %");
  assert.equal(adjustedText({ from_cycle: 2, unit: "repetition",
    settings: { rom_scale: [[1, 1], [1, 0.5]] } }),
  "From repetition 2 on: ankle excursion 100 % → 50 %");
  assert.equal(formField("rom_scale"), "knee_excursion");
  assert.equal(formField("amplitude"), "amplitude");
});
