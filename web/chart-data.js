// The charts' data, apart from their drawing (charts.js, uPlot): the live charts' rolling
// buffers, the replay's overlay, the progress series, the leg colours and what a profile
// version changed. Pure (no DOM, no uPlot), so that they
// can be tested on their own (web/tests/chart-data.test.js).
import { sessionName, whenDay } from "./format.js";

/** A chart's size for its container's width (at least 280 px wide). */
export function chartSize(clientWidth, fallback = 560, height = 150) {
  return { width: Math.max(280, Math.floor((clientWidth || fallback) - 8)), height };
}

/** One leg's live buffer: time, per joint measured and desired angle, tracking error and
 * torque, and each sample's loop clock (wall). */
export function legBuffer(joints) {
  return { t: [], q: joints.map(() => []), qr: joints.map(() => []), err: joints.map(() => []), tau: joints.map(() => []), wall: [] };
}

/** Append a samples message (rows of per-joint values) to a leg's buffer. The tracking
 * error is desired minus measured, none where either is missing. */
export function appendSamples(b, msg, nJoints) {
  for (let k = 0; k < msg.t.length; k++) {
    b.t.push(msg.t[k]);
    b.wall.push(msg.wall ? msg.wall[k] : null);
    for (let i = 0; i < nJoints; i++) {
      const q = msg.q_deg[k][i];
      const qr = msg.q_ref_deg[k][i];
      b.q[i].push(q); b.qr[i].push(qr); b.err[i].push(q === null || qr === null ? null : qr - q);
      b.tau[i].push(msg.tau[k][i]);
    }
  }
}

/** [lo, hi] widened about its middle to span ``span`` at least; no data (null or
 * non-finite ends) gives [−span/2, span/2]. */
export function spanAtLeast(lo, hi, span) {
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [-span / 2, span / 2];
  if (hi - lo >= span) return [lo, hi];
  const mid = (lo + hi) / 2;
  return [mid - span / 2, mid + span / 2];
}

/** Drop a buffer's samples older than ``windowS`` before its newest, and any beyond
 * ``maxPoints``; the number dropped. */
export function trimBuffer(b, windowS, maxPoints) {
  const t1 = b.t.at(-1);
  let cut = 0;
  while (cut < b.t.length && (b.t[cut] < t1 - windowS || b.t.length - cut > maxPoints)) cut++;
  if (cut) {
    b.t.splice(0, cut); b.wall.splice(0, cut);
    for (const arr of [b.q, b.qr, b.err, b.tau]) arr.forEach((a) => a.splice(0, cut));
  }
  return cut;
}

/** The legs' buffers cut to the samples every leg has (they arrive leg by leg, with the
 * same periods: the decimation picks by period index); null while a leg has none. */
export function alignLegs(bufs) {
  if (bufs.some((b) => !b.t.length)) return null;
  const tEnd = Math.min(...bufs.map((b) => b.t.at(-1)));
  const ends = bufs.map((b) => { let e = b.t.length - 1; while (e > 0 && b.t[e] > tEnd) e--; return e + 1; });
  const n = Math.min(...ends);
  return bufs.map((b, k) => {
    const a = ends[k] - n;
    const cut = (arr) => arr.slice(a, ends[k]);
    return { t: cut(b.t), wall: b.wall[ends[k] - 1], q: b.q.map(cut), qr: b.qr.map(cut), err: b.err.map(cut), tau: b.tau.map(cut) };
  });
}

/** Joint ``i``'s column of a recorded leg's channel: rows of per-joint values, or one
 * array per joint. */
export function columns(legData, key, i) {
  const rows = legData[key];
  if (!rows) return [];
  return Array.isArray(rows[0]) ? rows.map((r) => r[i]) : (rows[i] || []);
}

/** Another session's values resampled onto this one's times (the nearest earlier sample;
 * none after the other session's end). */
export function overlayNearest(t, otherT, otherValues) {
  let k = 0;
  return t.map((tt) => { while (k < otherT.length - 1 && otherT[k + 1] <= tt) k++; return tt <= otherT.at(-1) ? otherValues[k] : null; });
}

/** The progress chart's series, one point per session: mean tracking RMS over the joints,
 * length in minutes, pain and comfort (null where a session has none). */
export function progressSeries(items) {
  const mean = (s, key) => {
    const v = Object.values(s.joints || {}).map((j) => j[key]).filter((y) => y !== null && y !== undefined);
    return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
  };
  // Each joint (of each leg) its own tracking RMS: a mean over joints would hide one that
  // got worse behind another that got better (an ankle's 0.45° against a knee's 0.05°).
  const names = [];
  for (const s of items) for (const name of Object.keys(s.joints || {})) if (!names.includes(name)) names.push(name);
  const rmsJoints = names.map((name) => {
    const any = items.map((s) => (s.joints || {})[name]).find(Boolean);
    return { name, joint: any.joint ?? name, leg: any.leg ?? null,
      values: items.map((s) => ((s.joints || {})[name] ? (s.joints[name].tracking_rmse_deg ?? null) : null)) };
  });
  return {
    x: items.map(sessionNumber),
    rms: items.map((s) => mean(s, "tracking_rmse_deg")),
    rmsJoints,
    minutes: items.map((s) => (s.duration_s ? s.duration_s / 60 : null)),
    pain: items.map((s) => s.pain_score ?? null),
    comfort: items.map((s) => s.comfort_score ?? null),
  };
}

/** Radians to degrees, none kept as none. */
export const deg = (rad) => (rad === null || rad === undefined ? null : (rad * 180) / Math.PI);

/** The joints the sessions report, and the legs (sorted) of which one reports a ROM reached. */
export function romJointsAndLegs(items) {
  const joints = [];
  const legs = [];
  for (const s of items) {
    for (const j of Object.values(s.joints || {})) {
      if (!joints.includes(j.joint)) joints.push(j.joint);
      if (j.rom_reached_rad && !legs.includes(j.leg)) legs.push(j.leg);
    }
  }
  legs.sort();
  return { joints, legs };
}

// -- one colour per leg -------------------------------------------------------------------

/** Every chart's colour of a leg (live, replay, progress; 3:1 on white, WCAG 2.1 non-text
 * contrast): defined here once, so the left leg is the same blue on every chart. */
export const LEG_COLOURS = Object.freeze({ left: "#1f4fa3", right: "#b3541e" });

/** A leg's colour (a session of one unnamed leg: the right's). */
export const legColour = (leg) => LEG_COLOURS[leg] || LEG_COLOURS.right;

/** The same legs' lighter colours, for what the leg should do (the desired angle, drawn
 * dashed): the leg's hue, still 3:1 on white; the measured angle is the leg's own colour,
 * solid. */
export const LEG_DESIRED_COLOURS = Object.freeze({ left: "#5a82c8", right: "#c96a30" });

/** A leg's desired-angle colour (lighter than legColour, the same hue). */
export const desiredColour = (leg) => LEG_DESIRED_COLOURS[leg] || LEG_DESIRED_COLOURS.right;

/** The legend's swatch of a chart series (uPlot's legend markers): a solid line's is
 * filled, a dashed line's is a dashed outline; both in the series' own colour. */
export const legendMarker = (series) => ({ dash: series.dash ? "dashed" : "solid", fill: series.dash ? "transparent" : series.stroke });

// -- the patient's progress ---------------------------------------------------------------

/** A session's place on the progress charts' x axis: its number among the patient's
 * sessions (1 for the first; the API's ``number``, else its place in the list). */
export const sessionNumber = (s, i) => s.number ?? i + 1;

/** A session's date on the progress charts ("2026-12-24", the browser's time zone: the
 * console's one date format, format.js when). */
export const sessionDate = (epochS) => whenDay(epochS);

/** A session's label on the progress charts and their tables: "Session 3, 2026-12-24". */
export const sessionLabel = (s, i) => `${sessionName(sessionNumber(s, i))}, ${sessionDate(s.created_at)}`;

/** Whether a session ran to its end (the API's ``completed``; else its status
 * "finished"): only those make the trend line; a stopped, e-stopped or faulted one is
 * marked apart. */
export const completed = (s) => (s.completed ?? s.status === "finished");

/** The x axis's tick labels: the session's number and its day under it ("3\n12-24") at a
 * session's whole number, none between (``labels``: number → "Session n, date"; the axis
 * is titled "session (number, date)"). */
export function sessionTicks(values, labels) {
  return values.map((v) => {
    const label = Number.isInteger(v) ? labels.get(v) : undefined;
    const m = label ? label.match(/^Session (\d+), \d{4}-(\d{2}-\d{2})$/) : null;
    return m ? `${m[1]}\n${m[2]}` : "";
  });
}

/** The tick steps of a session-number axis: whole sessions only. */
export const SESSION_STEPS = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000];

/** A progress series split by outcome: ``trend`` has the completed sessions' values (null
 * at the others), ``stopped`` the others' (null at the completed ones). */
export function byOutcome(items, values) {
  return {
    trend: values.map((v, i) => (completed(items[i]) ? v : null)),
    stopped: values.map((v, i) => (completed(items[i]) ? null : v)),
  };
}

/** The progress charts' data, one point per session at its number: tracking RMS per joint
 * and leg [°] (``rmsJoints``: [{name, joint, leg, values}]; ``rms`` their mean, for the
 * table), length [min], pain and comfort (0–10), each split by outcome (byOutcome);
 * ``labels`` maps a number to its "Session n, date". */
export function progressPoints(items) {
  const s = progressSeries(items);
  return {
    x: s.x,
    labels: new Map(items.map((it, i) => [sessionNumber(it, i), sessionLabel(it, i)])),
    rms: byOutcome(items, s.rms),
    rmsJoints: s.rmsJoints.map((j) => ({ ...j, values: byOutcome(items, j.values) })),
    minutes: byOutcome(items, s.minutes),
    pain: byOutcome(items, s.pain),
    comfort: byOutcome(items, s.comfort),
  };
}

// -- profile versions ----------------------------------------------------------------------

/** Every leaf of a stored profile by its dotted path ("rom.knee.max_deg"). */
function leaves(doc, prefix = "", out = new Map()) {
  for (const [k, v] of Object.entries(doc || {})) {
    const path = prefix ? `${prefix}.${k}` : k;
    if (v !== null && typeof v === "object" && !Array.isArray(v)) leaves(v, path, out);
    else out.set(path, v);
  }
  return out;
}

const WORDS = { acl: "ACL", rom: "ROM", min: "min", max: "max" };
const capital = (w) => w[0].toUpperCase() + w.slice(1);

/** A profile field's name in words: "rom.knee.max_deg" reads "Knee ROM max",
 * "torque_caps.knee" "Knee torque cap", "shank_m" "Shank". */
export function profileFieldName(path) {
  const parts = path.split(".");
  if (parts[0] === "rom" && parts.length === 3) return `${capital(parts[1])} ROM ${parts[2].replace(/_deg$/, "")}`;
  if (parts[0] === "torque_caps" && parts.length === 2) return `${capital(parts[1])} torque cap`;
  const words = parts.at(-1).replace(/_(m|kg|s|deg)$/, "").split("_").map((w) => WORDS[w] || w);
  return capital(words.join(" "));
}

const trim = (v, digits) => String(Number(v.toFixed(digits)));

/** A profile value as the therapist reads it: angles in degrees, lengths in cm (the stored
 * profile's are metres), torque caps in N·m, "—" for none. */
export function profileValue(path, v) {
  if (v === null || v === undefined || v === "") return "—";
  if (typeof v !== "number") return String(v);
  if (path.endsWith("_deg")) return `${trim(v, 1)}°`;
  if (path.endsWith("_m")) return `${trim(v * 100, 1)} cm`;
  if (path.endsWith("_kg")) return `${trim(v, 1)} kg`;
  if (path.endsWith("_s")) return `${trim(v, 2)} s`;
  if (path.startsWith("torque_caps.")) return `${trim(v, 2)} N·m`;
  return trim(v, 3);
}

/** What changed from one stored profile to the next: [{path, field, from, to}], the
 * fields in the newer profile's order (then any the newer one dropped). */
export function profileChanges(older, newer) {
  const a = leaves(older);
  const b = leaves(newer);
  const paths = [...b.keys(), ...[...a.keys()].filter((k) => !b.has(k))];
  const same = (x, y) => (x ?? null) === (y ?? null);
  return paths.filter((p) => !same(a.get(p), b.get(p))).map((p) => ({
    path: p, field: profileFieldName(p), from: profileValue(p, a.get(p)), to: profileValue(p, b.get(p)),
  }));
}

/** The profile versions, newest first, each with what it changed from the one before
 * (``changes``; the first version: none, it is the profile as created). */
export function versionHistory(versions) {
  const ordered = [...versions].sort((x, y) => x.version - y.version);
  return ordered.map((v, i) => ({ ...v, changes: i ? profileChanges(ordered[i - 1].profile, v.profile) : null })).reverse();
}
