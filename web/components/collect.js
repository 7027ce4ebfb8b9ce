// A form's values as the API's nested document, read from its [data-path] fields.
import { checkNumberFields, isNumberField, readNumberInput } from "../dom.js";
import { setPath } from "../paths.js";

/** The form's values and whether every number field reads as a number in range (each
 * refusal is then shown at its field, the first focused). A field the user left or made
 * empty is left out (the server's default, or none); a number field whose text does not
 * read is never left out silently: ok is then false. ``quiet``: check without showing
 * anything (to compare configurations). */
export function collect(form, quiet = false) {
  const out = {};
  const fields = [...form.querySelectorAll("[data-path]")].filter((el) => !el.disabled);
  const ok = quiet ? fields.filter(isNumberField).every((el) => !readNumberInput(el).error)
    : checkNumberFields(form, fields);
  for (const el of fields) {
    let value;
    if (el.type === "checkbox") value = el.checked;
    else if (isNumberField(el)) {
      const r = readNumberInput(el);
      if (r.error || r.empty) continue;
      value = r.value;
    } else if (el.value === "") continue;
    else value = el.value;
    setPath(out, el.dataset.path, value);
  }
  return { values: out, ok };
}
