// The charts' data apart from their drawing (chart-data.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  alignLegs, appendSamples, chartSize, columns, deg, legBuffer, overlayNearest, progressSeries, romJointsAndLegs, spanAtLeast, trimBuffer,
} from "../chart-data.js";

const msg = (t, q, qr, tau, wall) => ({ t, q_deg: q, q_ref_deg: qr, tau, wall });

test("chartSize: the container's width less a margin, at least 280 px", () => {
  assert.deepEqual(chartSize(608), { width: 600, height: 150 });
  assert.deepEqual(chartSize(100), { width: 280, height: 150 });
  assert.deepEqual(chartSize(0), { width: 552, height: 150 });
  assert.deepEqual(chartSize(undefined, 380, 220), { width: 372, height: 220 });
});

test("appendSamples: per joint columns, the error desired minus measured", () => {
  const b = legBuffer(["knee", "ankle"]);
  appendSamples(b, msg([0, 0.01], [[1, 2], [3, null]], [[1.5, 2], [2, 4]], [[5, 6], [7, 8]], [100, 100.01]), 2);
  assert.deepEqual(b.t, [0, 0.01]);
  assert.deepEqual(b.q, [[1, 3], [2, null]]);
  assert.deepEqual(b.err, [[0.5, -1], [0, null]]);
  assert.deepEqual(b.tau, [[5, 7], [6, 8]]);
  assert.deepEqual(b.wall, [100, 100.01]);
  appendSamples(b, msg([0.02], [[0, 0]], [[0, 0]], [[0, 0]]), 2);
  assert.equal(b.wall.at(-1), null);
});

test("trimBuffer keeps the window and at most maxPoints, every channel alike", () => {
  const b = legBuffer(["knee"]);
  const t = Array.from({ length: 21 }, (_, i) => i);
  appendSamples(b, msg(t, t.map((v) => [v]), t.map((v) => [v]), t.map((v) => [v])), 1);
  assert.equal(trimBuffer(b, 10, 3000), 10);
  assert.deepEqual(b.t, t.slice(10));
  assert.deepEqual(b.q[0], t.slice(10));
  assert.equal(b.wall.length, 11);
  assert.equal(trimBuffer(b, 10, 4), 7);
  assert.deepEqual(b.t, [17, 18, 19, 20]);
  assert.deepEqual(b.tau[0], [17, 18, 19, 20]);
  assert.equal(trimBuffer(b, 10, 4), 0);
});

test("alignLegs cuts both legs to the samples each has", () => {
  const left = legBuffer(["knee"]);
  const right = legBuffer(["knee"]);
  assert.equal(alignLegs([left, right]), null);
  appendSamples(left, msg([0, 1, 2, 3], [[0], [1], [2], [3]], [[0], [1], [2], [3]], [[0], [1], [2], [3]], [10, 11, 12, 13]), 1);
  assert.equal(alignLegs([left, right]), null);
  appendSamples(right, msg([1, 2], [[5], [6]], [[5], [6]], [[5], [6]], [11, 12]), 1);
  const [l, r] = alignLegs([left, right]);
  assert.deepEqual(l.t, [1, 2]);
  assert.deepEqual(r.t, [1, 2]);
  assert.deepEqual(l.q, [[1, 2]]);
  assert.equal(l.wall, 12);
});

test("columns reads one joint's column of a leg's rows, none for a missing channel", () => {
  assert.deepEqual(columns({ q_deg: [[1, 2], [3, 4], [5, 6]] }, "q_deg", 1), [2, 4, 6]);
  assert.deepEqual(columns({ q_deg: [[1, 2], [3, 4], [5, 6]] }, "q_deg", 0), [1, 3, 5]);
  assert.deepEqual(columns({ q_deg: [] }, "q_deg", 0), []);
  assert.deepEqual(columns({}, "q_deg", 0), []);
});

test("overlayNearest: the nearest earlier sample, none after the other's end", () => {
  assert.deepEqual(overlayNearest([0, 0.5, 1, 1.5, 2, 3], [0, 1, 2], [10, 11, 12]), [10, 10, 11, 11, 12, null]);
});

test("progressSeries: mean RMS over joints, minutes, scores", () => {
  const s = progressSeries([
    { joints: { a: { tracking_rmse_deg: 1 }, b: { tracking_rmse_deg: 3 } }, duration_s: 90, pain_score: 2 },
    { joints: { a: { tracking_rmse_deg: null } }, comfort_score: 7 }]);
  assert.deepEqual(s, { x: [1, 2], rms: [2, null], minutes: [1.5, null], pain: [2, null], comfort: [null, 7],
    rmsJoints: [{ name: "a", joint: "a", leg: null, values: [1, null] }, { name: "b", joint: "b", leg: null, values: [3, null] }] });
});

test("deg and romJointsAndLegs", () => {
  assert.equal(deg(Math.PI), 180);
  assert.equal(deg(null), null);
  assert.deepEqual(romJointsAndLegs([
    { joints: { 1: { joint: "knee", leg: "right", rom_reached_rad: [0, 1] }, 2: { joint: "ankle", leg: "right" } } },
    { joints: { 3: { joint: "knee", leg: "left", rom_reached_rad: [0, 1] } } }]), { joints: ["knee", "ankle"], legs: ["left", "right"] });
});

test("spanAtLeast: a still leg's narrow range widened about its middle, a wide one kept", () => {
  const [lo, hi] = spanAtLeast(-6.8, -6.6, 10);
  assert.ok(Math.abs(hi - lo - 10) < 1e-9 && Math.abs((lo + hi) / 2 + 6.7) < 1e-9);
  assert.deepEqual(spanAtLeast(0, 40, 10), [0, 40]);
  assert.deepEqual(spanAtLeast(null, null, 2), [-1, 1]);
  assert.deepEqual(spanAtLeast(Infinity, -Infinity, 1), [-0.5, 0.5]);
});
