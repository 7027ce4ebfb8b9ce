// The parts of the clinical session report (screens/summary.js puts them together): who and
// what, the dose, range of motion, tracking and torque, events, the therapist's assessment
// as printed, the signature line, and the technical details folded away.
import { h } from "../dom.js";
import { sessionName, when, whenDay } from "../format.js";
import { loopHealthFact } from "../loop-health.js";
import { facts } from "./page.js";
import {
  capText, degChange, degRange, degrees, doseRows, jointName, percent, previousText, routineRows, scoreText, seconds,
  torqueText,
} from "./report-text.js";

const section = (id, heading, ...body) => h("section", { class: "report-section", id, "aria-labelledby": `${id}-h` },
  h("h2", { id: `${id}-h` }, heading), ...body);

const table = (id, caption, headers, rows) => h("table", { class: "list report-table", id },
  h("caption", { class: "sr-only" }, caption),
  h("thead", {}, h("tr", {}, ...headers.map((x) => h("th", { scope: "col" }, x)))),
  h("tbody", {}, ...rows.map(([head, ...cells]) => h("tr", {}, h("th", { scope: "row" }, head), ...cells.map((c) => h("td", {}, c))))));

function loopTimingWords(health) {
  if (!health) return "not known";
  return health.verdict === "poor" ? "poor — results may be affected" : "good";
}

/** Patient (its code), session (its number among the patient's), date, therapist, device,
 * routine, status. */
export function headerFacts(report, session, number) {
  const device = `${report.device.title}${report.device.simulated ? " (simulated leg)" : ` (${report.device.bridge})`}`;
  return h("dl", { class: "facts report-facts", id: "report-facts" }, ...facts([
    ["Patient", report.patient.code],
    ["Session", sessionName(number)],
    ["Date", report.date ? when(report.date) : "—"],
    ["Therapist", report.therapist || "—"],
    ["Device", device],
    ["Routine", report.routine.title],
    ["Outcome", report.status_text],
    ["Loop timing", loopTimingWords(session.loop_health)],
  ]));
}

export function routineSection(report) {
  return section("report-routine", "Routine and settings",
    h("dl", { class: "facts" }, ...facts(routineRows(report.routine, report.dose))));
}

export function doseSection(report) {
  return section("report-dose", "Dose", h("dl", { class: "facts", id: "report-dose-facts" }, ...facts(doseRows(report.dose))));
}

/** ROM reached per leg and joint against the target and the last session, in degrees
 * (``numbers``: the patient's session numbers by id, to name the last one). */
export function romSection(report, numbers = new Map()) {
  const prev = report.previous_session;
  const prevName = prev ? sessionName(numbers.get(prev.id)) : "";
  const prevDay = prev && prev.date ? ` (${whenDay(prev.date)})` : "";
  const lastHead = prev ? `Last session (${prevName})` : "Last session";
  const rows = report.joints.map((j) => [jointName(j), degRange(j.rom_reached_deg), degRange(j.rom_target_deg),
    percent(j.rom_of_target), degRange(j.rom_previous_deg), degChange(j.rom_span_change_deg)]);
  return section("report-rom", "Range of motion reached (degrees)",
    table("report-rom-table", "Range of motion reached per leg and joint, in degrees",
      ["Joint", "Reached", "Target", "Target covered", lastHead, "Change of range"], rows),
    h("p", { class: "hint", id: "report-rom-previous" }, previousText(prev, [...new Set(report.joints.map((j) => j.leg))], prevName, prevDay),
    " Reached during the routine itself: the lead-in and lead-out from and to rest, and any stop, are left out."));
}

/** Tracking error in degrees and the peak applied torque (after the cap) against the cap. */
export function effortSection(report) {
  const rows = report.joints.map((j) => [jointName(j), degrees(j.tracking_rms_deg, 2), degrees(j.tracking_worst_deg, 2),
    torqueText(j), capText(j)]);
  return section("report-effort", "Tracking and torque",
    table("report-effort-table", "Tracking error in degrees and peak applied torque per leg and joint",
      ["Joint", "Tracking RMS", "Worst error", "Peak applied torque (of cap)", "Torque"], rows));
}

/** Pauses, stops and faults in words, with their time into the session. */
export function eventsSection(report) {
  const body = report.events.length
    ? h("ol", { class: "events", id: "report-events" }, ...report.events.map((e) => h("li", {}, e.text)))
    : h("p", { id: "report-events" }, "No pauses, stops or faults.");
  return section("report-events-s", "Events", body);
}

/** The therapist's scores and notes as text: the printed copy of the notes form. */
export function assessmentSection(values) {
  const pain = h("dd", { id: "print-pain" }, scoreText(values.pain_score));
  const comfort = h("dd", { id: "print-comfort" }, scoreText(values.comfort_score));
  const notes = h("p", { class: "report-notes", id: "print-notes" }, values.notes || "No notes.");
  const el = section("report-assessment", "Therapist's assessment",
    h("dl", { class: "facts" }, h("dt", {}, "Pain (0–10)"), pain, h("dt", {}, "Comfort (0–10)"), comfort),
    h("h3", {}, "Notes"), notes);
  el.classList.add("print-only");
  el.update = (v) => {
    pain.textContent = scoreText(v.pain_score);
    comfort.textContent = scoreText(v.comfort_score);
    notes.textContent = v.notes || "No notes.";
  };
  return el;
}

export function signatureBlock(report) {
  const line = (label, filled) => h("div", { class: "signature-field" },
    h("span", { class: "signature-line" }, filled || "\u00a0"), h("span", { class: "signature-label" }, label));
  return h("section", { class: "signature", id: "report-signature", "aria-label": "Signature" },
    line("Therapist", report.therapist), line("Date"), line("Signature"));
}

/** The technical figures, folded away. */
export function detailsSection(report) {
  const d = report.details;
  const rows = [
    ["Metrics schema version", d.schema_version ?? "—"],
    ["Stop category (IEC 60204-1)", d.stop_category || "—"],
    ["Fault code", d.fault || "none"],
    ["Fault message", d.fault_message || "—"],
    ["Skipped periods", d.skipped_periods ?? "—"],
    ["Control-loop figures", loopHealthFact(d.loop_health)],
    ["Control rate", d.rate_hz ? `${d.rate_hz} Hz` : "—"],
    ["ROM computed from", report.rom_source],
    ["Software", d.software_version],
    ["Configuration hash", d.config_hash],
  ];
  const joints = report.joints.map((j) => {
    const key = report.joints.some((x) => x.leg !== j.leg) ? `${j.leg}_${j.joint}` : j.joint;
    const m = d.joints[key] || {};
    const f = (v, digits = 2) => (v === null || v === undefined ? "—" : Number(v).toFixed(digits));
    return [jointName(j), j.torque_commanded_peak === null ? "—" : `${f(j.torque_commanded_peak, 1)} N·m`,
      percent(m.saturation_fraction), `${f(m.chattering, 1)} N·m/s`, `${f(m.torque_rms)} N·m`, seconds(m.rom_margin_time)];
  });
  return h("details", { class: "report-details", id: "report-details" }, h("summary", {}, "Details"),
    h("dl", { class: "facts" }, ...facts(rows)),
    table("report-details-table", "Technical figures per joint",
      ["Joint", "Peak commanded torque (before the cap)", "Command at the actuator limit", "Chattering", "Torque RMS", "Near a ROM end"], joints));
}
