// The new-session form's advanced controller gains, editable. Each starts at the
// catalogue's default and is sent only once edited (it then gets its data-path), so the
// server's own defaults (some set by rule from the patient) stand for every gain left alone.
import { h, numberInput } from "../dom.js";
import { labelled } from "./page.js";

/** The gains' disclosure (``element``) and ``show(name)``: the fields of that controller's
 * gains (``controllers``: GET /controllers' list). */
export function gainsEditor(controllers) {
  const box = h("div", { id: "gains" });
  const element = h("details", {}, h("summary", {}, "Advanced: controller gains"), box);
  function show(name) {
    const c = controllers.find((x) => x.name === name);
    const list = h("div", { class: "grid" });
    for (const g of (c && c.gains) || []) list.append(gainField(g));
    box.replaceChildren(list);
  }
  return { element, show };
}

function gainField(g) {
  const id = `f-gain-${g.name}`;
  const many = Array.isArray(g.default);
  const input = typeof g.default === "boolean"
    ? h("input", { id, type: "checkbox", checked: g.default })
    : numberInput({ id, value: many ? g.default.join(", ") : g.default },
      { kind: many ? "list" : "number", label: g.name, unit: g.unit || undefined, min: g.min ?? undefined, max: g.max ?? undefined });
  const mark = () => { input.dataset.path = `gains.${g.name}`; };
  input.addEventListener("input", mark);
  input.addEventListener("change", mark);
  const unit = g.unit ? ` [${g.unit}]` : "";
  return labelled(`${g.name}${unit}`, input,
    `${g.doc || ""}${g.min !== undefined ? ` · range ${g.min} … ${g.max}` : ""}${many ? " · one per joint, comma-separated" : ""}`);
}
