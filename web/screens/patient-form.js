// A new patient, or a new version of one's profile (#/patients/new, #/patients/<id>/edit).
import { ApiError, get, post, put } from "../api.js";
import { checkRequiredChoices, clearFieldErrors, h, showFieldErrors } from "../dom.js";
import { schemas } from "../schemas.js";
import { collect } from "../components/collect.js";
import { errorBox, show, showError, title } from "../components/page.js";
import { schemaFields } from "../components/schema-fields.js";

// A new patient's own measures, from which the patient's model (segment lengths, masses,
// inertias) and the legs offered are built: they start empty and must be entered; the
// schema's defaults (a 1.75 m, 75 kg man, right side) would stand in for a patient nobody
// measured. The therapy settings (gait amplitude, ACL repetitions) keep their defaults.
// The code (the clinic's pseudonym for the patient) is required too.
export const PATIENT_MEASURES = ["code", "sex", "height_m", "mass_kg", "affected_side"];

export async function render(root, { id }) {
  const schema = (await schemas()).patient;
  const existing = id ? await get(`/patients/${id}`) : null;
  const box = errorBox();
  const form = h("form", { class: "card", novalidate: true, id: "patient-form" });
  form.append(title(existing ? `Edit patient ${existing.code}` : "New patient"));
  form.append(...schemaFields(schema, existing ? existing.profile : {}, existing ? [] : PATIENT_MEASURES));
  form.append(box, h("div", { class: "actions" },
    h("button", { type: "submit", class: "primary" }, existing ? "Save a new version" : "Create patient"),
    h("a", { class: "button", href: existing ? `#/patients/${id}` : "#/patients" }, "Cancel")));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    box.hidden = true;
    // A number field whose text is not a number in range is refused at the field and
    // nothing is sent: the server would store its default in the place of what was typed.
    const { values: body, ok } = collect(form);
    const chosen = checkRequiredChoices(form);
    if (!ok || !chosen) {
      // The first refused field in the form's order has the focus (a select or a number).
      const first = form.querySelector("[aria-invalid='true']");
      if (first) first.focus();
      return;
    }
    try {
      const saved = existing ? await put(`/patients/${id}`, body) : await post("/patients", body);
      location.hash = `#/patients/${saved.id}`;
    } catch (err) {
      if (err instanceof ApiError) {
        const unplaced = showFieldErrors(form, err.fieldErrors());
        if (unplaced.length) showError(box, err);
      } else showError(box, err);
    }
  });
  show(root, form);
  return () => {};
}
