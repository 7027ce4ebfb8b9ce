// Dotted field paths into nested documents (paths.js), as the forms send them.
import assert from "node:assert/strict";
import { test } from "node:test";
import { getPath, setPath } from "../paths.js";

test("setPath makes the objects on the way, keeping siblings", () => {
  const doc = {};
  setPath(doc, "rom.knee.min_deg", -5);
  setPath(doc, "rom.knee.max_deg", 120);
  setPath(doc, "mass_kg", 70);
  assert.deepEqual(doc, { rom: { knee: { min_deg: -5, max_deg: 120 } }, mass_kg: 70 });
});

test("getPath reads a nested value, undefined where a part is missing", () => {
  const doc = { rom: { knee: { min_deg: -5 } }, none: null };
  assert.equal(getPath(doc, "rom.knee.min_deg"), -5);
  assert.equal(getPath(doc, "rom.ankle.min_deg"), undefined);
  assert.equal(getPath(doc, "none.x"), undefined);
  assert.equal(getPath({}, "a"), undefined);
});
