// The number fields' reader (numbers.js): what is typed is the number sent or refused.
import assert from "node:assert/strict";
import { test } from "node:test";
import { badInputError, parseNumber, parseNumberList, rangeWords } from "../numbers.js";

const mass = { label: "Mass", unit: "kg", min: 20, max: 250 };

test("rangeWords says the range, its bounds and unit", () => {
  assert.equal(rangeWords(mass), "a number from 20 to 250 kg");
  assert.equal(rangeWords({ kind: "integer", min: 0, max: 10 }), "a whole number from 0 to 10");
  assert.equal(rangeWords({ min: 0, minExclusive: true, max: 5, unit: "s" }), "a number above 0 and up to 5 s");
  assert.equal(rangeWords({ min: 0, max: 5, maxExclusive: true, unit: "°" }), "a number from 0 and below 5°");
  assert.equal(rangeWords({ min: 1 }), "a number of at least 1");
  assert.equal(rangeWords({ max: 1, maxExclusive: true }), "a number below 1");
  assert.equal(rangeWords({ unit: "N·m" }), "a number in N·m");
  assert.equal(rangeWords({}), "a number");
});

test("parseNumber reads decimals, exponents and the typographic minus", () => {
  assert.deepEqual(parseNumber("72.5", mass), { value: 72.5 });
  assert.deepEqual(parseNumber(" 1e2 ", mass), { value: 100 });
  assert.deepEqual(parseNumber(".5", { label: "x" }), { value: 0.5 });
  assert.deepEqual(parseNumber("−3", { label: "x" }), { value: -3 });
  assert.deepEqual(parseNumber("+4.", { label: "x" }), { value: 4 });
});

test("parseNumber refuses what is not a number, naming the field and range", () => {
  assert.equal(parseNumber("two", mass).error, "Mass: “two” is not a number; enter a number from 20 to 250 kg");
  assert.equal(parseNumber("72,5", mass).error, "Mass: “72,5” has a comma; write the decimal point as “.” and enter a number from 20 to 250 kg");
  for (const text of ["0x10", "Infinity", "1e", "1 000", "NaN", "--1"]) assert.ok(parseNumber(text, mass).error, text);
  const long = "x".repeat(60);
  assert.match(parseNumber(long, mass).error, /“x{39}…”/);
});

test("parseNumber refuses a number out of range, inclusive or exclusive", () => {
  assert.equal(parseNumber("300", mass).error, "Mass: 300 kg is not allowed; enter a number from 20 to 250 kg");
  assert.deepEqual(parseNumber("20", mass), { value: 20 });
  assert.deepEqual(parseNumber("250", mass), { value: 250 });
  const above = { label: "Gain", min: 0, minExclusive: true };
  assert.ok(parseNumber("0", above).error);
  assert.deepEqual(parseNumber("0.001", above), { value: 0.001 });
  assert.ok(parseNumber("5", { label: "x", max: 5, maxExclusive: true }).error);
});

test("parseNumber: an integer field refuses fractions, an empty field is empty or required", () => {
  const reps = { label: "Repetitions", kind: "integer", min: 1, max: 100 };
  assert.equal(parseNumber("2.5", reps).error, "Repetitions: 2.5 is not a whole number; enter a whole number from 1 to 100");
  assert.deepEqual(parseNumber("3", reps), { value: 3 });
  assert.deepEqual(parseNumber("  ", reps), { empty: true });
  assert.deepEqual(parseNumber(null, reps), { empty: true });
  assert.equal(parseNumber("", { ...reps, required: true }).error, "Repetitions: required; enter a whole number from 1 to 100");
});

test("parseNumberList reads one number per item and names the bad one", () => {
  const kp = { label: "kp", min: 0, max: 500 };
  assert.deepEqual(parseNumberList("1, 2.5,3", kp), { value: [1, 2.5, 3] });
  assert.deepEqual(parseNumberList("", kp), { empty: true });
  assert.equal(parseNumberList("1,,2", kp).error, "kp: an item is empty (numbers separated by commas)");
  assert.equal(parseNumberList("1, x", kp).error, "kp: “x” is not a number; enter a number from 0 to 500 (numbers separated by commas)");
  assert.equal(parseNumberList("1, 900", kp).error, "kp: 900 is not allowed; enter a number from 0 to 500 (numbers separated by commas)");
  assert.equal(parseNumberList(" ", { ...kp, required: true }).error, "kp: required; enter a number from 0 to 500 per item, comma-separated");
});

test("badInputError names the field and its range", () => {
  assert.equal(badInputError(mass), "Mass: what was typed is not a number; enter a number from 20 to 250 kg");
});
