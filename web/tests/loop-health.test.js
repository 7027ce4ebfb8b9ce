// A session's loop timing in plain words (loop-health.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import { lateText, loopHealthFact, loopHealthFlag, loopHealthMarker } from "../loop-health.js";

const GOOD = {
  verdict: "good", poor: false, partial: false, periods_run: 12000, missed_deadlines: 0, skipped_periods: 0,
  skip_gaps: [], lateness_p50_us: 21, lateness_p99_us: 48, lateness_max_us: 90, lateness_p99_bound_us: 200,
};
const POOR = { ...GOOD, verdict: "poor", poor: true, missed_deadlines: 74, lateness_max_us: 9700 };

test("a poor loop is flagged in plain words with its count and its worst lateness", () => {
  assert.deepEqual(loopHealthFlag(POOR), {
    text: "Loop timing was poor: 74 missed deadlines, worst 9.7 ms late — results may be affected", partial: false,
  });
});

test("a good loop, or one not known yet, is not flagged", () => {
  assert.equal(loopHealthFlag(GOOD), null);
  assert.equal(loopHealthFlag(null), null);
  assert.equal(loopHealthFlag(undefined), null);
  assert.equal(loopHealthMarker(GOOD), null);
});

test("skips, a late p99 and a partial health are all said", () => {
  const flag = loopHealthFlag({ ...POOR, missed_deadlines: null, partial: true, skipped_periods: 1, lateness_p99_us: 350 });
  assert.equal(flag.partial, true);
  assert.match(flag.text, /^Loop timing was poor: 1 skipped period, 1 in 100 periods more than 350 µs late, worst 9\.7 ms late/);
  assert.match(flag.text, /interrupted\)$/);
});

test("the list marker carries the flag as its title", () => {
  assert.deepEqual(loopHealthMarker(POOR), { label: "poor timing", title: loopHealthFlag(POOR).text });
});

test("the report's fact gives the verdict and its figures", () => {
  assert.equal(loopHealthFact(GOOD), "good (0 missed deadlines, 0 skipped periods, p99 48 µs late, worst 90 µs)");
  assert.equal(loopHealthFact(null), "—");
  assert.match(loopHealthFact({ ...GOOD, missed_deadlines: null, partial: true }), /missed deadlines unknown.*, partial$/);
  assert.equal(lateText(1500), "1.5 ms");
  assert.equal(lateText(48.4), "48 µs");
});
