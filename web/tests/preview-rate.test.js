// The preview says the control rate it rehearsed (components/preview-panel.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import { rehearsedAt } from "../components/preview-panel.js";

test("rehearsedAt: the period in ms and the rate in Hz", () => {
  assert.equal(rehearsedAt(0.006), "Rehearsed at 6.00 ms a period (167 Hz), the rate this device runs at.");
  assert.equal(rehearsedAt(0.001), "Rehearsed at 1.00 ms a period (1000 Hz), the rate this device runs at.");
});
