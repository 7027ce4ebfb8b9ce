// Import a custom routine for the patient: the file (CSV or OpenSim .mot) is sent as it is,
// judged by the server for this patient; a refusal is shown at its field (the file's line
// and column for what is in the file) and nothing is stored.
import { ApiError, upload } from "../api.js";
import { clearFieldErrors, h, setFieldError } from "../dom.js";
import { fmt, uploadChoices, uploadErrorPlace, uploadLimitsText } from "../format.js";
import { errorBox, labelled, showError } from "./page.js";

const KNOWN = { device: ["knee_ankle", "gait_hip_knee"], format: ["csv", "mot"], side: ["r", "l"] };

/** The upload's query parameters as the server publishes them (its OpenAPI document: the
 * device, format and side enums), so a side the server learns (e.g. both legs of a .mot)
 * appears here without a console change; the values known today if the document cannot
 * be read. */
export async function uploadParameters() {
  try {
    const doc = await fetch("/openapi.json", { credentials: "same-origin" }).then((r) => (r.ok ? r.json() : null));
    return uploadChoices(doc, KNOWN);
  } catch (err) {
    return { ...KNOWN };
  }
}

const SIDE_WORDS = { r: "right leg (…_r columns)", l: "left leg (…_l columns)", both: "both legs (…_r and …_l columns)" };

/** The form; ``onStored(row)`` once the server kept a routine. ``custom``: GET /routines'
 * custom entry (the limits the server checks), ``choices``: uploadParameters(). */
export function uploadForm(patientId, custom, choices, onStored) {
  const file = h("input", { type: "file", name: "file", id: "f-upload-file", accept: ".csv,.mot,.txt,text/csv,text/plain" });
  const name = h("input", { type: "text", name: "name", id: "f-upload-name", maxlength: 120, required: true, autocomplete: "off" });
  const device = h("select", { name: "device", id: "f-upload-device" },
    ...choices.device.map((d) => h("option", { value: d }, d.replace("_", "–"))));
  const format = h("select", { name: "format", id: "f-upload-format" },
    ...choices.format.map((f) => h("option", { value: f }, f === "mot" ? "OpenSim .mot" : f.toUpperCase())));
  const side = h("select", { name: "side", id: "f-upload-side" }, h("option", { value: "" }, "the affected side (default)"),
    ...choices.side.map((v) => h("option", { value: v }, SIDE_WORDS[v] || v)));
  const limits = uploadLimitsText(custom && custom.parameters);
  const status = h("p", { role: "status", id: "upload-status" });
  const box = errorBox();
  const submit = h("button", { type: "submit", id: "upload-button" }, "Upload and check");
  const form = h("form", { class: "card", id: "upload-form", "aria-labelledby": "upload-h", novalidate: true },
    h("h2", { id: "upload-h" }, "Import a custom routine"),
    h("p", { class: "hint" }, "CSV: a time column (t or time [s]) and one column per joint of the device, named with its unit (knee [deg], ankle [deg] on the knee–ankle device; hip [deg], knee [deg] on the hip–knee one); clinical angles. ",
      "OpenSim .mot: gait2392 names and signs, inDegrees in the header. ",
      "The server checks it for this patient and keeps it only if it passes",
      limits ? ` (${limits}; uniform steps)` : "", ": it must fit the usable ROM (the effective ROM less the braking margin at each end) as recorded, never scaled."),
    h("div", { class: "grid fit-content" },
      labelled("Routine file (CSV or OpenSim .mot)", file),
      labelled("Name", name),
      labelled("Device", device, "whose two joints the file gives"),
      labelled("Format", format, "set from the file's name"),
      labelled("Side (.mot)", side, "whose columns a .mot is read from")),
    box, h("div", { class: "actions" }, submit), status);
  file.addEventListener("change", () => {
    const f = file.files[0];
    if (!f) return;
    if (/\.mot$/i.test(f.name) && choices.format.includes("mot")) format.value = "mot";
    else if (/\.(csv|txt)$/i.test(f.name)) format.value = "csv";
    if (!name.value) name.value = f.name.replace(/\.[^.]+$/, "");
  });
  const syncSide = () => { side.disabled = format.value !== "mot"; };
  format.addEventListener("change", syncSide);
  file.addEventListener("change", syncSide);
  syncSide();

  // The server's refusals at their fields; any it does not place, in the form's box.
  function showRefusal(err) {
    let first = null;
    for (const item of err.detail) {
      const place = uploadErrorPlace(item);
      const input = !place ? null
        : place.field === "file" ? file : form.querySelector(`[name="${CSS.escape(place.field)}"]`);
      if (!input) { showError(box, err); continue; }
      setFieldError(input, place.message);
      const errEl = document.getElementById(`${input.id}-error`);
      if (errEl && place.line !== undefined) {
        errEl.dataset.line = place.line;
        if (place.column !== undefined) errEl.dataset.column = place.column;
      }
      first = first || input;
    }
    if (first) first.focus();
  }

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    for (const el of form.querySelectorAll(".field-error")) { delete el.dataset.line; delete el.dataset.column; }
    box.hidden = true; status.textContent = "";
    const f = file.files[0];
    if (!f) { setFieldError(file, "choose a CSV or .mot file"); file.focus(); return; }
    const query = new URLSearchParams({ name: name.value.trim(), device: device.value, format: format.value });
    if (!name.value.trim()) query.delete("name");
    if (format.value === "mot" && side.value) query.set("side", side.value);
    submit.disabled = true; submit.textContent = "Checking…";
    try {
      const row = await upload(`/patients/${patientId}/routines?${query}`, await f.text(),
        format.value === "csv" ? "text/csv" : "text/plain");
      status.textContent = `Imported “${row.name}” (${row.n_samples} rows, ${fmt(row.duration_s)} s): selected as the session's routine above.`;
      status.className = "ok";
      form.reset(); syncSide();
      onStored(row);
    } catch (err) {
      status.className = "";
      if (!(err instanceof ApiError) || !Array.isArray(err.detail)) { showError(box, err); return; }
      showRefusal(err);
    } finally {
      submit.disabled = false; submit.textContent = "Upload and check";
    }
  });
  return form;
}
