// How the console writes figures and times on screen. Pure functions (no DOM), so that
// they can be tested on their own (web/tests/format.test.js).

/** A figure for a table: "—" when absent, 2 decimals below 100, none from 100 up. */
export function fmt(v) {
  if (v === undefined || v === null) return "—";
  if (typeof v === "number") return Math.abs(v) >= 100 ? v.toFixed(0) : v.toFixed(2);
  return String(v);
}

const pad2 = (n) => String(n).padStart(2, "0");

/** A stored time (s since the epoch) as the console writes every date: "2026-12-24 14:05"
 * in the browser's time zone (``seconds``: "2026-12-24 14:05:03"). ISO-like and 24-hour,
 * so that it reads the same in every locale (the browser's own "12/24/2026, 2:05 PM" is
 * ambiguous outside the US); "—" for none. The one place a date is formatted. */
export function when(epochS, seconds = false) {
  if (epochS === null || epochS === undefined || !Number.isFinite(Number(epochS))) return "—";
  const d = new Date(Number(epochS) * 1000);
  const day = `${d.getFullYear()}-${pad2(d.getMonth() + 1)}-${pad2(d.getDate())}`;
  return `${day} ${pad2(d.getHours())}:${pad2(d.getMinutes())}${seconds ? `:${pad2(d.getSeconds())}` : ""}`;
}

/** A stored time's day only: "2026-12-24" (the same function's first part). */
export const whenDay = (epochS) => when(epochS).slice(0, 10);

/** A session as a therapist names it: its number among the patient's sessions ("Session 3",
 * the patient page's and the progress charts' number); the database id is for URLs only. */
export const sessionName = (number) => (number ? `Session ${number}` : "Session");

/** The live page's "Time left": the seconds still to run when the session's length is
 * known, else the session time reached. */
export function timeLeftText(total, t) {
  return total ? `${Math.max(0, total - t).toFixed(0)} s` : `t = ${t.toFixed(1)} s`;
}

const WAITING = { paused: "paused", faulted: "stopped", estopped: "stopped", idle: "not running" };

/** The routine's progress as a therapist counts it, from the server's ``progress``
 * (routers/live.py): "repetition 2 of 3" (ACL, a custom routine) or "cycle 14 of 20"
 * (gait), and the routine's time left, which stands still while paused and after a stop
 * (then said, with why: "38 s (paused)"). ``ended``: the session's loop has exited, with
 * ``endStatus`` (its row's status): the count it reached is said (finalProgressText). */
export function progressText(progress, state, ended = false, endStatus = null) {
  if (!progress) return { count: "—", left: "—" };
  const count = `${progress.unit} ${progress.index} of ${progress.count}`;
  const secs = Math.ceil(progress.left_s - 1e-9);
  const left = secs < 60 ? `${secs} s` : `${Math.floor(secs / 60)} min ${secs % 60} s`;
  const why = ended ? "ended" : WAITING[state];
  if (ended) return { count: finalProgressText(progress, endStatus), left: endStatus === "finished" ? "0 s" : `${left} (ended)` };
  if (state === "lead_in" && !ended) return { count: `lead-in, then ${count}`, left };
  if (state === "lead_out" && !ended) return { count: progress.left_s > 0 ? `${count}, ramping to rest` : "routine done, ramping to rest", left };
  if (state === "finished") return { count: `all ${progress.count} ${progress.unit}s done`, left: "0 s" };
  return { count, left: why ? `${left} (${why})` : left };
}

/** The routine's count once the session has ended, from the furthest progress its last
 * start reached: "67 of 67 cycles done" (finished), "stopped at cycle 14 of 67" (any other
 * end). Never the count a reset progress would give ("cycle 1 of 67"). */
export function finalProgressText(progress, endStatus) {
  if (!progress) return "—";
  const { unit, count } = progress;
  if (endStatus === "finished") return `${count} of ${count} ${unit}${count === 1 ? "" : "s"} done`;
  return `stopped at ${unit} ${progress.index} of ${count}`;
}

/** The furthest of two progress documents of one start (the larger ``done_s``): the page
 * keeps it so that the end says how far the routine got. */
export const furthestProgress = (kept, doc) => (!kept || !doc || doc.done_s >= kept.done_s ? doc || kept : kept);

// What stopped a session, in a therapist's words, by the loop's fault name. A joint's fault
// names the joint ("knee encoder frozen").
const FAULT_WORDS = {
  estop_command: () => "E-STOP pressed",
  estop_input: () => "the device's E-STOP button pressed",
  sensor_stuck: (j) => `${j || "a joint's"} encoder frozen`,
  sensor_disagree: (j) => `${j || "a joint's"} two position sensors disagree`,
  sensor_nan: (j) => `${j || "a joint's"} sensor gave no reading`,
  sensor_range: (j) => `${j || "a joint's"} reading out of its plausible range`,
  tracking: (j) => `${j || "a joint"} could not follow the routine (tracking error too large for too long)`,
  overspeed: (j) => `${j || "a joint"} moved faster than its speed limit`,
  control_nan: () => "the controller's command was not a number",
  bridge: () => "the device stopped answering",
  overrun: () => "the control loop missed too many deadlines in a row",
  stall: () => "the control loop stalled",
  heartbeat: () => "the page controlling it stopped sending its heartbeat",
  recorder_overflow: () => "the recorder fell behind",
  host_lost: () => "the server lost the control loop",
  stop_failed: () => "the controlled stop did not brake in time; torque was cut",
  terminated: () => "the control loop was asked to end",
  watchdog_lost: () => "the loop's watchdog is gone",
  other_leg: () => "the other leg stopped",
};

const at = (t) => (t === null || t === undefined ? "" : ` at ${t.toFixed(1)} s`);

/** What stopped the session, one sentence: "E-STOP pressed at 12.4 s", "Stopped: knee
 * encoder frozen (sensor_stuck) at 3.2 s". ``reloaded``: the heartbeat stopped because
 * this tab's page was closed or reloaded (it says so). */
export function stopSentence(fault, joint, t, reloaded = false) {
  if (!fault || fault === "none") return "";
  if (fault === "estop_command") return `E-STOP pressed${at(t)}`;
  if (fault === "heartbeat" && reloaded) {
    return `The session stopped because this page was closed or reloaded (no heartbeat)${at(t)}`;
  }
  const words = (FAULT_WORDS[fault] || (() => fault.replaceAll("_", " ")))(joint);
  return `Stopped: ${words} (${fault})${at(t)}`;
}

/** What the loop does with the leg after a stop, from each leg's newest sample. */
export function legAfterStop(stopPhase, torqueOn) {
  const phases = Object.values(stopPhase || {});
  if (Object.values(torqueOn || {}).some(Boolean) || phases.some((p) => p === 1 || p === 2)) {
    return phases.includes(2) ? "releasing the leg" : "holding the leg";
  }
  return "torque off";
}

/** The stop's state in words, the one source the E-STOP button and the stop panel both
 * read (each leg's newest stop phase and torque): ``key`` ("held", "releasing", "off"),
 * the button's text and the panel's sentence say the same at each moment. */
export function stopStateWords(stopPhase, torqueOn) {
  const now = legAfterStop(stopPhase, torqueOn);
  const key = now === "torque off" ? "off" : now === "releasing the leg" ? "releasing" : "held";
  return { key, button: `Stopped — ${now}`, panel: now === "torque off" ? "The torque is off." : `The loop is ${now}.` };
}

/** The loop time a session's own time counts from, read from its recorded events: the
 * first state it entered out of idle (the Start), the origin the session report counts
 * its events from (clinical_report.session_origin); null before any start. */
export function sessionOrigin(events) {
  const start = (events || []).find((e) => e.kind === "state" && e.t !== null && e.t !== undefined
    && (e.detail || {}).state && e.detail.state !== "idle");
  return start ? start.t : null;
}

/** An event's stamp in session time, as the report counts it (``t`` loop time, ``origin``
 * the Start's loop time): "12.40 s · ", "before the start · ", "" without a time; the loop
 * time itself while the Start is not known yet. */
export function sessionStamp(t, origin) {
  if (t === null || t === undefined) return "";
  if (origin === null || origin === undefined) return `${t.toFixed(2)} s · `;
  return t < origin - 1e-9 ? "before the start · " : `${(t - origin).toFixed(2)} s · `;
}

/** The change the server took, in words: "From cycle 3 on: period 2.0 s → 3.0 s, amplitude
 * 60 % → 40 %". */
export function adjustedText(out) {
  const parts = [];
  const s = out.settings || {};
  if (s.cycle_duration) parts.push(`${out.unit === "cycle" ? "period" : "repetition"} ${s.cycle_duration[0].toFixed(1)} s → ${s.cycle_duration[1].toFixed(1)} s`);
  if (s.amplitude) parts.push(`amplitude ${Math.round(100 * s.amplitude[0])} % → ${Math.round(100 * s.amplitude[1])} %`);
  if (s.rom_scale) {
    ["knee", "ankle"].forEach((joint, i) => {
      const [a, b] = [s.rom_scale[0][i], s.rom_scale[1][i]];
      if (a !== b) parts.push(`${joint} excursion ${Math.round(100 * a)} % → ${Math.round(100 * b)} %`);
    });
  }
  return `From ${out.unit} ${out.from_cycle} on: ${parts.join(", ") || "no change"}`;
}

/** One line of the alarm history from a recorded event (GET …/events), stamped with its
 * own session time (counted from ``origin``, see sessionStamp): { text, error }. */
export function alarmLine(e, reloaded = false, origin = 0) {
  const { body, error } = alarmEntry(e, reloaded);
  return { text: `${sessionStamp(e.t, origin)}${body}`, error };
}

const words = (name) => String(name).replaceAll("_", " ");

/** A recorded event's details that are plain values, in words ("joint knee, limit s 2");
 * nested values are left out (never JSON on the page). */
function plainDetail(detail) {
  return Object.entries(detail || {})
    .filter(([, v]) => v !== null && v !== undefined && v !== "" && typeof v !== "object")
    .map(([k, v]) => `${words(k)} ${v}`).join(", ");
}

/** One recorded event (GET …/events, or the live socket's) as the alarm list's entry
 * before its stamp: { t, body, error }. Every kind reads in words, one this page does not
 * know too (its name and plain values). ``reloaded``: a heartbeat fault is this tab's reload. */
export function alarmEntry(e, reloaded = false) {
  const d = e.detail || {};
  const line = (body, error = false) => ({ t: e.t ?? null, body, error });
  switch (e.kind) {
    case "fault": return line(stopSentence(d.fault, d.joint, null, reloaded) || "stopped", true);
    case "adjusted": return line(adjustedText(d));
    case "take_over": return line("control taken over by another page");
    case "marker": return line(d.label ? `marker: ${d.label}` : "marker");
    case "command":
      if (d.command === "estop") return line("E-STOP pressed", true);
      return line(`${d.command ? words(d.command) : "a command"} sent`);
    case "command_refused":
      return line(`${d.command ? words(d.command) : "a command"} refused${d.reason ? `: ${d.reason}` : ""}`, true);
    case "state": return line(`state: ${String(d.state).replaceAll("_", "-")}`);
    case "ready": return line(d.note ? `ready: ${d.note}` : "ready");
    case "failed": return line(`the session could not start${d.message ? `: ${d.message}` : ""}`, true);
    case "interrupted":
      return line(`interrupted: the console's server stopped while the session ran${d.reason ? ` (${d.reason})` : ""}`, true);
    case "unattended": return line(`ended: nobody attended it for ${d.unattended_s} s (${d.state})`);
    case "ended": return line(`session ended (${d.status})`);
    default: {
      const rest = plainDetail(d);
      return line(`${words(e.kind || "event")}${rest ? `: ${rest}` : ""}`);
    }
  }
}

/** The live socket's message as an alarm entry ({ t, body, error }), or null for none. */
export function liveMessageEntry(msg) {
  if (msg.type === "alarm" && msg.fault) return alarmEntry({ kind: "fault", t: msg.t, detail: msg });
  if (msg.type === "alarm") return { t: msg.t ?? null, body: msg.message || "alarm", error: true };
  if (msg.type === "refused") return alarmEntry({ kind: "command_refused", t: msg.t, detail: msg });
  if (msg.type === "event") return alarmEntry({ kind: msg.kind, t: msg.t ?? null, detail: msg.detail });
  return null;
}

/** A controller's choice in the list: its name and its summary's first words, up to the
 * first parenthesis, semicolon or colon ("antsmc — adaptive nonsingular terminal sliding
 * mode"). */
export function controllerChoice(c) {
  const words = (c.summary || "").split(/\s*[(;:]/)[0].trim();
  return words ? `${c.name} — ${words}` : c.name;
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

/** One line of the live page's alarm list for a socket message, or null for none. A state
 * message is the session's snapshot (sent on connect too): it makes no line, since its time
 * is when it was sent, not when its fault latched (the alarm and the history have that). */
export function liveMessageLine(msg) {
  if (msg.type === "alarm" && msg.fault) return alarmLine({ kind: "fault", t: msg.t, detail: msg });
  if (msg.type === "alarm") return { error: true, text: `${fmt(msg.t)} s · ${msg.message || "alarm"}` };
  if (msg.type === "refused") return alarmLine({ kind: "command_refused", t: msg.t, detail: msg });
  if (msg.type === "event") return alarmLine({ kind: msg.kind, t: msg.t ?? null, detail: msg.detail });
  return null;
}

/** A recorded event on the session report. */
export function eventLine(e) {
  const at = e.t !== null && e.t !== undefined ? `${e.t.toFixed(2)} s · ` : "";
  const rest = plainDetail(e.detail);
  return `${at}${words(e.kind || "event")}${rest ? `: ${rest}` : ""}`;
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

/** Per joint (and leg: "left_hip" when both legs ran) a session's tracking RMS and worst
 * error [°] and peak torque [N·m]: the session report's figures (GET …/report: the routine
 * itself, before any stop — the one definition the console shows), else the stored
 * metrics' (a session without a report). */
export function trackingFigures(session, report) {
  if (report && Array.isArray(report.joints)) {
    const both = report.joints.some((j) => j.leg !== report.joints[0].leg);
    return Object.fromEntries(report.joints.map((j) => [both ? `${j.leg}_${j.joint}` : j.joint,
      { rms: j.tracking_rms_deg, max: j.tracking_worst_deg, peak: j.torque_applied_peak }]));
  }
  const joints = ((session.metrics || {}).joints) || {};
  return Object.fromEntries(Object.entries(joints).map(([k, m]) => [k, { rms: m.rmse_deg, max: m.max_abs_deg, peak: m.torque_peak }]));
}

/** Two (or more) sessions' figures side by side: per joint (and leg) tracking error and
 * peak torque (trackingFigures: from each session's report when given), then the
 * sessions' length and the patient's scores; [label, ...cells]. */
export function compareRows(sessions, reports = []) {
  const perJoint = sessions.map((x, n) => trackingFigures(x, reports[n]));
  const keys = [...new Set(perJoint.flatMap((m) => Object.keys(m)))].sort();
  return [
    ["Routine", ...sessions.map((x) => `${x.routine} · ${x.legs_run}`)],
    ["Status", ...sessions.map((x) => x.status)],
    ["Length", ...sessions.map(sessionLength)],
    ...keys.flatMap((k) => [
      [`${k} tracking RMS [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].rms))],
      [`${k} max error [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].max))],
      [`${k} peak torque [N·m]`, ...perJoint.map((m) => fmt(m[k] && m[k].peak))]]),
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

// What a page says when it watches a session another station runs (its live socket relayed
// from there): where it runs, and that its controls, E-STOP and 3D view are there.
export function relayedText({ station, station_url: url }) {
  const where = url ? `station ${station} (${url})` : `station ${station}`;
  return `Watching from here — this session runs on ${where}. Its controls, its E-STOP and its 3D view are on that station.`;
}

/** A device choice: its name, kind and state (GET /devices' bridge). */
export function bridgeOption(b) {
  return b.state && b.state !== "ready" ? `${b.name} (${b.kind}) — ${b.state}` : `${b.name} (${b.kind})`;
}

/** What a device opens, port by port, and whether each is there (GET /devices' bridge). */
export function bridgePortsText(b) {
  const ports = b.ports || [];
  if (!ports.length) return b.state === "in use" ? "In use by a running session." : "";
  const listed = ports.map((p) => `${p.role}: ${p.port} (${p.kind}) ${p.present ? "present" : "missing"}`).join("; ");
  const state = b.state === "ready" ? "Ready" : b.state === "in use" ? "In use by a running session" : "Not connected";
  return `${state}. ${listed}.`;
}
