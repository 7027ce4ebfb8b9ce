// A session's clinical report (printable, A4: web/report.css), the therapist's notes and
// scores, and its exports. The figures are the server's (GET /sessions/{id}/report).
import { ApiError, exportUrl, get, patch } from "../api.js";
import { clearFieldErrors, h, numberInput, showFieldErrors } from "../dom.js";
import { sessionName } from "../format.js";
import { loopHealthFlag } from "../loop-health.js";
import { collect } from "../components/collect.js";
import { sessionNumbersOf } from "../components/session-number.js";
import { labelled, show, title } from "../components/page.js";
import {
  assessmentSection, detailsSection, doseSection, effortSection, eventsSection, headerFacts, romSection,
  routineSection, signatureBlock,
} from "../components/report-sections.js";

const EXPORTS = [["csv", "CSV (units in headers, angles in degrees)"], ["mcap", "MCAP (Foxglove)"], ["mot", "OpenSim .mot"], ["bundle", "De-identified research bundle"], ["fhir", "FHIR R4 Bundle"]];

export async function render(root, { id }) {
  const [s, report] = await Promise.all([get(`/sessions/${id}`), get(`/sessions/${id}/report`)]);
  const numbers = await sessionNumbersOf(s.patient_id);
  const timing = loopHealthFlag(s.loop_health);
  const assessment = assessmentSection(s);
  show(root,
    h("div", { class: "toolbar no-print" },
      h("button", { type: "button", id: "print", onclick: () => window.print() }, "Print report"),
      h("a", { class: "button", href: `#/sessions/${id}/replay` }, "Replay"),
      h("a", { class: "button", href: `#/patients/${s.patient_id}` }, "Patient")),
    h("article", { class: "report clinical-report", id: "report" },
      // The patient's code and the session's number head the printed page.
      title(`Session report · ${report.patient.code} · ${sessionName(numbers.get(s.id))}`),
      // Above the results it qualifies, and printed with them.
      timing ? h("p", { class: "warn loop-health", id: "loop-health-flag", role: "note" }, timing.text) : null,
      headerFacts(report, s, numbers.get(s.id)),
      h("div", { class: "report-columns" }, routineSection(report), doseSection(report)),
      romSection(report, numbers),
      effortSection(report),
      eventsSection(report),
      assessment,
      signatureBlock(report),
      detailsSection(report),
      h("section", { class: "exports no-print" }, h("h2", {}, "Export"),
        h("ul", {}, ...EXPORTS.map(([k, label]) => h("li", {}, h("a", { href: exportUrl(id, k), id: `export-${k}`, download: "" }, label)))))),
    notesForm(id, s, assessment.update));
  return () => {};
}

function notesForm(id, s, printed) {
  const notes = h("textarea", { name: "notes", id: "f-notes", rows: 4 }, s.notes || "");
  const score = (name, fieldId, label) => numberInput({ name, id: fieldId, "data-path": name, value: s[name] ?? "" },
    { kind: "integer", label, min: 0, max: 10 });
  const pain = score("pain_score", "f-pain", "Pain");
  const comfort = score("comfort_score", "f-comfort", "Comfort");
  const saved = h("span", { role: "status" });
  const form = h("form", { class: "card no-print-controls", id: "notes-form", novalidate: true }, h("h2", {}, "Notes"),
    labelled("Therapist notes", notes), labelled("Pain (0–10)", pain), labelled("Comfort (0–10)", comfort),
    h("button", { type: "submit" }, "Save notes"), saved);
  // The printed report shows what the form holds now, saved or not: a report printed
  // straight after typing carries what the therapist sees.
  const reflect = () => printed({ notes: notes.value, pain_score: pain.value.trim(), comfort_score: comfort.value.trim() });
  form.addEventListener("input", reflect);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    saved.textContent = "";
    const { values, ok } = collect(form);
    if (!ok) return;
    // An emptied score is left out of the change: the stored one stays.
    const body = { notes: notes.value, ...values };
    try {
      const after = await patch(`/sessions/${id}`, body);
      printed(after);
      saved.textContent = "Saved.";
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      saved.textContent = err.message;
    }
  });
  return form;
}
