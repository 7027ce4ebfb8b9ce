// The parts every screen is made of: its title, facts lists, error boxes, labelled fields.
import { ApiError } from "../api.js";
import { h } from "../dom.js";

/** Put a screen's parts on the page (a missing optional part is skipped, not "null"). */
export function show(root, ...nodes) {
  root.append(...nodes.filter((n) => n !== null && n !== undefined && n !== false));
}

/** The screen's heading, also the window's title. */
export function title(text) {
  document.title = `${text} · exoconsole`;
  return h("h1", {}, text);
}

export function errorBox() {
  return h("p", { class: "error", role: "alert", hidden: true });
}

export function showError(box, err) {
  box.hidden = false;
  box.textContent = err instanceof ApiError ? err.message : String(err);
}

/** A definition list's children from [term, value] rows. */
export function facts(rows) {
  return rows.flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, String(v))]);
}

/** An input with its label, an optional hint and the place its error is shown. */
export function labelled(text, input, hint) {
  const id = input.id || `f-${input.name}`;
  input.id = id;
  const hintEl = hint ? h("span", { class: "hint", id: `${id}-hint` }, hint) : null;
  if (hintEl) input.setAttribute("aria-describedby", `${id}-hint ${id}-error`);
  else input.setAttribute("aria-describedby", `${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, text), input, hintEl,
    h("span", { class: "field-error", id: `${id}-error`, "aria-live": "polite" }));
}
