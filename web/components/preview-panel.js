// The new-session preview's result: the exact configuration simulated on the patient's
// model, per joint against the actuator's and the patient's limits.
import { h } from "../dom.js";
import { fmt } from "../format.js";
import { romWords } from "./rom-bars.js";

/** The panel, before any preview ran. */
export function previewPanel() {
  return h("section", { class: "card", id: "preview", "aria-live": "polite" }, h("h2", {}, "Preview"),
    h("p", {}, "Run a preview: the exact configuration simulated on the patient's model."));
}

/** The panel while a preview runs: an earlier result (a green "Passed" of another
 * configuration) no longer stands. */
export function showPreviewRunning(out) {
  out.replaceChildren(h("h2", {}, "Preview"), h("p", { id: "preview-running" }, "Previewing… (simulating the session on the patient's model)"));
}

/** The panel once an input changed after a preview: its verdict was for another
 * configuration, so none is shown (a green "Passed" would stand for what is not sent). */
export function showPreviewStale(out) {
  out.replaceChildren(h("h2", {}, "Preview"),
    h("p", { id: "preview-stale", class: "hint" }, "The configuration changed since the last preview: run a preview of this one (a hardware start needs it)."));
}

/** The panel when the server refused the preview (its message; the fields show theirs). */
export function showPreviewRefused(out, err) {
  out.replaceChildren(h("h2", {}, "Preview"),
    h("p", { class: "error", id: "preview-result" }, "Refused: the configuration was not previewed."),
    h("p", {}, err && err.message ? err.message : String(err)));
}

const range = (pair) => (pair || []).map(fmt).join(" … ");

/** Show a preview's result (POST /sessions/preview) in the panel. */
// The control rate the preview rehearsed: the bridge's, which a hardware bus and its
// encoders may hold below the simulator's 1 kHz.
export function rehearsedAt(periodS) {
  const hz = 1 / periodS;
  return `Rehearsed at ${fmt(periodS * 1000)} ms a period (${Math.round(hz)} Hz), the rate this device runs at.`;
}

export function renderPreview(out, res) {
  const rows = Object.entries(res.joints || {}).map(([joint, j]) => h("tr", {},
    h("th", { scope: "row" }, joint),
    h("td", { class: j.torque_use > 1 ? "error" : "" }, fmt(j.peak_torque_nm)),
    h("td", {}, `${fmt(j.patient_cap_nm)} (actuator ${fmt(j.actuator_limit_nm)})`),
    h("td", {}, `${range(j.reached_deg)} of ${range(j.usable_rom_deg || j.effective_rom_deg)}`),
    h("td", { class: "rom-words" }, j.effective_rom_deg ? romWords(j.effective_rom_deg, j.rom_margin_deg) : "—"),
    h("td", {}, `${fmt(j.tracking_rms_deg)} (max ${fmt(j.tracking_max_deg)})`)));
  out.replaceChildren(...[h("h2", {}, "Preview"),
    h("p", { class: res.passed ? "ok" : "error", id: "preview-result" }, res.passed ? "Passed: within the actuator and patient limits." : "Did not pass."),
    res.bilateral_note ? h("p", { class: "hint" }, res.bilateral_note) : null,
    res.period_s ? h("p", { class: "hint", id: "preview-rate" }, rehearsedAt(res.period_s)) : null,
    h("table", { class: "list" }, h("thead", {}, h("tr", {}, ...["Joint", "Peak torque [N·m]", "Cap [N·m]", "Reached of usable ROM [°]", "Range of motion", "Tracking RMS [°]"].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...rows)),
    res.violations && res.violations.length ? h("ul", { class: "violations" }, ...res.violations.map((v) => h("li", {}, v.message || JSON.stringify(v)))) : null].filter(Boolean));
}
