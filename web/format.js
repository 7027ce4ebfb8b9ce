// How the console writes figures and times on screen. Pure functions (no DOM), so that
// they can be tested on their own (web/tests/format.test.js).

/** A figure for a table: "—" when absent, 2 decimals below 100, none from 100 up. */
export function fmt(v) {
  if (v === undefined || v === null) return "—";
  if (typeof v === "number") return Math.abs(v) >= 100 ? v.toFixed(0) : v.toFixed(2);
  return String(v);
}

/** A stored time (s since the epoch) in the browser's locale. */
export const when = (epochS) => new Date(epochS * 1000).toLocaleString();

/** The live page's "Time left": the seconds still to run when the session's length is
 * known, else the session time reached. */
export function timeLeftText(total, t) {
  return total ? `${Math.max(0, total - t).toFixed(0)} s` : `t = ${t.toFixed(1)} s`;
}

/** The worst loop lateness shown, decaying slowly (1 % a message) so that one late period
 * stays visible for a while without pinning the figure for the whole session. */
export const decayedWorst = (previous, late) => Math.max(previous * 0.99, late);

/** The loop-timing line of the live page and its class (warn above 1 ms late). */
export function latenessText(worstS) {
  return { text: `worst lateness ${(worstS * 1e3).toFixed(2)} ms`, className: worstS > 1e-3 ? "warn" : "ok" };
}

/** A session's planned configuration (a custom routine's session nests it). */
export const planned = (session) => (session.config ? (session.config.session || session.config) : {});

/** Session time runs from the loop's start: the routine plus its lead-in and lead-out;
 * null when the plan gives no duration (repetitions: the loop says when it ends). */
export function plannedDuration(session) {
  const p = planned(session);
  return p.duration ? (p.lead_in || 0) + p.duration + (p.lead_out || 0) : null;
}

/** The joints a session's charts show, by its routine's device. */
export function jointNames(session) {
  return (planned(session).routine || session.routine) === "gait" ? ["hip", "knee"] : ["knee", "ankle"];
}

/** The legs a session's live charts show. */
export const chartLegs = (session) => (session.legs_run === "both" ? ["left", "right"] : [session.legs_run || "right"]);

const OPEN_STATUSES = ["idle", "running", "paused", "starting", "stopping"];

/** Where a session's "Open" link goes: its live page while it can still run. */
export const sessionHref = (s) => (OPEN_STATUSES.includes(s.status) ? `#/sessions/${s.id}/live` : `#/sessions/${s.id}`);

/** One line of the live page's alarm list for a socket message, or null for none. */
export function liveMessageLine(msg) {
  if (msg.type === "state") return msg.fault && msg.fault !== "none" ? { error: true, text: `t = ${fmt(msg.t)} s: fault ${msg.fault}` } : null;
  if (msg.type === "alarm") return { error: true, text: `t = ${fmt(msg.t)} s: ${msg.fault || msg.message || "alarm"}` };
  if (msg.type === "event") return { error: false, text: `${msg.kind || "event"} ${JSON.stringify(msg.detail || {})}` };
  return null;
}

/** A recorded event on the session report. */
export function eventLine(e) {
  const at = e.t !== null && e.t !== undefined ? `${e.t.toFixed(2)} s · ` : "";
  return `${at}${e.kind} ${Object.keys(e.detail || {}).length ? JSON.stringify(e.detail) : ""}`;
}

/** A session's length in minutes, "—" until it has ended. */
export const sessionLength = (x) => (x.started_at && x.ended_at ? `${((x.ended_at - x.started_at) / 60).toFixed(1)} min` : "—");

/** A metrics document flattened to [label, text] rows ("joints · knee · rmse_deg"). */
export function metricsRows(metrics) {
  const rows = [];
  const walk = (prefix, obj) => {
    for (const [k, v] of Object.entries(obj)) {
      const label = prefix ? `${prefix} · ${k}` : k;
      if (v && typeof v === "object" && !Array.isArray(v)) walk(label, v);
      else rows.push([label, Array.isArray(v) ? v.map(fmt).join(", ") : fmt(v)]);
    }
  };
  walk("", metrics);
  return rows;
}

/** Two (or more) sessions' figures side by side: per joint (and leg) tracking error and
 * peak torque, then the sessions' length and the patient's scores; [label, ...cells]. */
export function compareRows(sessions) {
  const perJoint = sessions.map((x) => ((x.metrics || {}).joints) || {});
  const keys = [...new Set(perJoint.flatMap((m) => Object.keys(m)))].sort();
  return [
    ["Routine", ...sessions.map((x) => `${x.routine} · ${x.legs_run}`)],
    ["Status", ...sessions.map((x) => x.status)],
    ["Length", ...sessions.map(sessionLength)],
    ...keys.flatMap((k) => [
      [`${k} tracking RMS [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].rmse_deg))],
      [`${k} max error [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].max_abs_deg))],
      [`${k} peak torque [N·m]`, ...perJoint.map((m) => fmt(m[k] && m[k].torque_peak))]]),
    ["Pain (0–10)", ...sessions.map((x) => fmt(x.pain_score))],
    ["Comfort (0–10)", ...sessions.map((x) => fmt(x.comfort_score))],
  ];
}

/** A device joint's ROM against the patient's measured one: the effective ROM (their
 * intersection) and each bar's place on a scale 10° wider than both, in percent. */
export function romGeometry(deviceRom, measured) {
  const [dlo, dhi] = deviceRom;
  const lo = measured ? Math.max(dlo, measured.min_deg) : dlo;
  const hi = measured ? Math.min(dhi, measured.max_deg) : dhi;
  const scaleLo = Math.min(dlo, measured ? measured.min_deg : dlo) - 10;
  const scaleHi = Math.max(dhi, measured ? measured.max_deg : dhi) + 10;
  const pct = (v) => (100 * (v - scaleLo)) / (scaleHi - scaleLo);
  return { lo, hi, pct };
}

/** The custom-routine limits the server declares (GET /routines: custom), in words. */
export function uploadLimitsText(parameters) {
  const num = (v) => String(Number(v.toPrecision(3)));
  const unit = (p) => (p.unit ? ` ${p.unit}` : "");
  return (parameters || []).filter((p) => p.name !== "repetitions" && (p.min !== null || p.max !== null))
    .map((p) => {
      const range = p.min !== null && p.max !== null && p.min !== 0 ? `${num(p.min)}–${num(p.max)}${unit(p)}`
        : p.max !== null ? `at most ${num(p.max)}${unit(p)}` : `at least ${num(p.min)}${unit(p)}`;
      return `${p.name.replaceAll("_", " ")} ${range}`;
    }).join(", ");
}

/** Where an upload refusal belongs and what it says: the query parameter's name, or the
 * file ("body"), with the file's line and column when the server gives them; null when
 * it names neither. */
export function uploadErrorPlace(item) {
  const loc = item.loc || [];
  if (loc[0] !== "query" && loc[0] !== "body") return null;
  const field = loc[0] === "query" ? String(loc[1]) : "file";
  const [, line, column] = loc[1] === "line" ? [null, loc[2], loc[3]] : [];
  const where = line !== undefined ? `line ${line}${column !== undefined ? `, column “${column}”` : ""}` : "";
  const message = where && !item.msg.includes(`line ${line}`) ? `${where}: ${item.msg}` : item.msg;
  return { field, line, column, message };
}

/** The upload's query parameters as the server publishes them in its OpenAPI document
 * (the device, format and side enums); the known ones for any it does not give. */
export function uploadChoices(doc, known) {
  const path = doc && doc.paths && doc.paths["/api/v1/patients/{patient_id}/routines"];
  const op = path && path.post;
  const out = { ...known };
  for (const p of (op && op.parameters) || []) {
    if (!(p.name in known)) continue;
    const schema = p.schema || {};
    const choices = schema.enum || ((schema.anyOf || []).find((x) => x.enum) || {}).enum;
    if (choices && choices.length) out[p.name] = choices;
  }
  return out;
}
