// A session's loop timing in plain words: the flag its report shows when the loop kept
// poor time, and the marker of the sessions list. Pure functions (no DOM), tested in
// web/tests/loop-health.test.js. The health is the server's (exocore.service.loop_health):
// counts, lateness in µs as its field names say, a verdict.

const plural = (n, one, many) => `${n} ${n === 1 ? one : many}`;

/** "9.7 ms" from µs: milliseconds from 1 ms up, else microseconds. */
export function lateText(us) {
  return us >= 1000 ? `${(us / 1000).toFixed(1)} ms` : `${Math.round(us)} µs`;
}

/** The report's flag for a poor loop ({ text, partial }), or null when the timing was good
 * or is not known yet: "Loop timing was poor: 74 missed deadlines, worst 9.7 ms late —
 * results may be affected". */
export function loopHealthFlag(health) {
  if (!health || health.verdict !== "poor") return null;
  const parts = [];
  if (health.missed_deadlines) parts.push(plural(health.missed_deadlines, "missed deadline", "missed deadlines"));
  if (health.skipped_periods) parts.push(plural(health.skipped_periods, "skipped period", "skipped periods"));
  if (health.lateness_p99_us !== null && health.lateness_p99_us > health.lateness_p99_bound_us) {
    parts.push(`1 in 100 periods more than ${lateText(health.lateness_p99_us)} late`);
  }
  if (health.lateness_max_us !== null && health.lateness_max_us !== undefined) parts.push(`worst ${lateText(health.lateness_max_us)} late`);
  const partial = health.partial ? " (from the samples recorded before the session was interrupted)" : "";
  return { text: `Loop timing was poor: ${parts.join(", ")} — results may be affected${partial}`, partial: Boolean(health.partial) };
}

/** The report's "Loop timing" fact: good or poor, with the figures that decide it. */
export function loopHealthFact(health) {
  if (!health) return "—";
  const late = health.lateness_p99_us === null ? "no samples" : `p99 ${lateText(health.lateness_p99_us)} late, worst ${lateText(health.lateness_max_us)}`;
  const missed = health.missed_deadlines === null ? "missed deadlines unknown" : plural(health.missed_deadlines, "missed deadline", "missed deadlines");
  return `${health.verdict} (${missed}, ${plural(health.skipped_periods, "skipped period", "skipped periods")}, ${late})${health.partial ? ", partial" : ""}`;
}

/** The sessions list's marker: a short label and its longer title, or null when good. */
export function loopHealthMarker(health) {
  const flag = loopHealthFlag(health);
  return flag ? { label: "poor timing", title: flag.text } : null;
}
