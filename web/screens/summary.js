// A session's report (printable), the therapist's notes and scores, and its exports.
import { ApiError, exportUrl, get, patch } from "../api.js";
import { clearFieldErrors, h, numberInput, showFieldErrors } from "../dom.js";
import { eventLine, planned, when } from "../format.js";
import { loopHealthFact, loopHealthFlag } from "../loop-health.js";
import { collect } from "../components/collect.js";
import { metricsTable } from "../components/figures.js";
import { facts, labelled, show, title } from "../components/page.js";

const EXPORTS = [["csv", "CSV (units in headers, angles in degrees)"], ["mcap", "MCAP (Foxglove)"], ["mot", "OpenSim .mot"], ["bundle", "De-identified research bundle"]];

export async function render(root, { id }) {
  const [s, events] = await Promise.all([get(`/sessions/${id}`), get(`/sessions/${id}/events`)]);
  const patient = await get(`/patients/${s.patient_id}`);
  const timing = loopHealthFlag(s.loop_health);
  show(root,
    h("div", { class: "toolbar no-print" },
      h("button", { type: "button", id: "print", onclick: () => window.print() }, "Print report"),
      h("a", { class: "button", href: `#/sessions/${id}/replay` }, "Replay"),
      h("a", { class: "button", href: `#/patients/${s.patient_id}` }, "Patient")),
    h("article", { class: "report" },
      title(`Session report ${id}`),
      // Above the results it qualifies, and printed with them.
      timing ? h("p", { class: "warn loop-health", id: "loop-health-flag", role: "note" }, timing.text) : null,
      h("dl", { class: "facts" }, ...facts([
        ["Patient", patient.code], ["Routine", s.routine], ["Legs", s.legs_run], ["Controller", planned(s).controller || "—"],
        ["Device", s.device], ["Pace", s.pace], ["Status", s.status], ["Stop category", s.stop_category || "—"],
        ["Fault", s.fault_message || s.fault || "none"], ["Skipped periods", s.skipped_periods ?? "—"],
        ["Loop timing", loopHealthFact(s.loop_health)],
        ["Started", s.started_at ? when(s.started_at) : "—"],
        ["Software", s.software_version]])),
      metricsTable(s.metrics),
      h("section", {}, h("h2", {}, "Events"), h("ol", { class: "events" }, ...events.map((e) => h("li", {}, eventLine(e))))),
      h("section", { class: "exports no-print" }, h("h2", {}, "Export"),
        h("ul", {}, ...EXPORTS.map(([k, label]) => h("li", {}, h("a", { href: exportUrl(id, k), id: `export-${k}`, download: "" }, label)))))),
    notesForm(id, s));
  return () => {};
}

function notesForm(id, s) {
  const notes = h("textarea", { name: "notes", id: "f-notes", rows: 4 }, s.notes || "");
  const score = (name, fieldId, label) => numberInput({ name, id: fieldId, "data-path": name, value: s[name] ?? "" },
    { kind: "integer", label, min: 0, max: 10 });
  const pain = score("pain_score", "f-pain", "Pain");
  const comfort = score("comfort_score", "f-comfort", "Comfort");
  const saved = h("span", { role: "status" });
  const form = h("form", { class: "card no-print-controls", novalidate: true }, h("h2", {}, "Notes"),
    labelled("Therapist notes", notes), labelled("Pain (0–10)", pain), labelled("Comfort (0–10)", comfort),
    h("button", { type: "submit" }, "Save notes"), saved);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    saved.textContent = "";
    const { values, ok } = collect(form);
    if (!ok) return;
    // An emptied score is left out of the change: the stored one stays.
    const body = { notes: notes.value, ...values };
    try {
      await patch(`/sessions/${id}`, body);
      saved.textContent = "Saved.";
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      saved.textContent = err.message;
    }
  });
  return form;
}
