// Small DOM builders and the form fields generated from the server's published JSON schema.
import { badInputError, parseNumber, parseNumberList } from "./numbers.js";

// The console runs under a Content-Security-Policy without 'unsafe-inline': an inline
// event handler attribute or a style attribute would be refused by the browser (the bar or
// button silently broken), so h() takes handlers as functions and styles as an object of
// CSSOM properties only, and refuses the string forms outright.
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on")) {
      if (typeof v !== "function") throw new TypeError(`h(${tag}): ${k} must be a function (no inline handlers)`);
      el.addEventListener(k.slice(2), v);
    } else if (k === "style") {
      if (typeof v !== "object") throw new TypeError(`h(${tag}): style must be an object of properties (no style attribute)`);
      Object.assign(el.style, v);
    } else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** A property's schema with its $ref (and an anyOf [X, null]) resolved. */
export function resolveRef(root, prop) {
  let p = prop;
  if (p.anyOf) {
    const nonNull = p.anyOf.filter((x) => x.type !== "null");
    if (nonNull.length === 1) p = { ...p, ...nonNull[0], nullable: true };
  }
  if (p.$ref) {
    const name = p.$ref.split("/").at(-1);
    p = { ...root.$defs[name], ...p, $ref: undefined };
  }
  return p;
}

const UNIT = /\[([^\]]+)\]/;

/** The unit a schema object's description gives its fields ("… [N·m] …"), if one. */
export function describedUnit(p) {
  const m = (p.description || "").match(UNIT);
  return m && !m[1].includes(",") ? m[1] : undefined;
}
// SI suffixes of field names (the API's convention: the unit is in the name), for labels.
const SUFFIX_UNITS = [["_deg", "°"], ["_nm", "N·m"], ["_kg", "kg"], ["_hz", "Hz"], ["_cm", "cm"], ["_m", "m"], ["_s", "s"]];

/** A field's label: the schema's own title when it wrote one, else the field name in words
 * without its unit suffix (pydantic's automatic "Height M" reads badly); the unit from the
 * description's "[unit]", else from the suffix. */
export function fieldLabel(name, p, parentUnit) {
  const words = name.split("_").filter(Boolean);
  const automatic = words.map((w) => w[0].toUpperCase() + w.slice(1)).join(" ");
  const described = (p.description || "").match(UNIT);
  let unit = described ? described[1] : null;
  let text = p.title && p.title !== automatic ? p.title : null;
  if (!text) {
    let base = name;
    const suffix = SUFFIX_UNITS.find(([suf]) => base.endsWith(suf) && base.length > suf.length);
    if (suffix) { base = base.slice(0, -suffix[0].length); unit = unit || suffix[1]; }
    text = inWords(base);
  }
  // A group's fields may share the unit its own description gives ("torque caps [N·m]").
  unit = unit || parentUnit || null;
  return { text: unit ? `${text} [${unit}]` : text, unit, name: text };
}

/** A field name in words, abbreviations in capitals: "acl_grade" → "ACL grade". */
export function inWords(name) {
  const text = name.replaceAll("_", " ").replace(/\brom\b/gi, "ROM").replace(/\bacl\b/gi, "ACL");
  return text[0].toUpperCase() + text.slice(1);
}

/** The name an error message gives a field: its label, after its parents' names for a
 * nested one ("Torque caps knee", "ROM knee min"), so that it says which of several. */
export function errorName(path, name) {
  const parents = path.split(".").slice(0, -1);
  if (!parents.length) return name;
  const lead = inWords(parents.join(" "));
  return `${lead} ${/^[A-Z]{2}/.test(name) ? name : name[0].toLowerCase() + name.slice(1)}`;
}

/** One labelled input for a schema property: type, range, unit and help from the schema.
 * ``blank``: the field starts empty (not at the schema's default) and must be filled — a
 * new patient's own measures, which no default may stand for. */
export function fieldFromSchema(root, path, name, prop, value, parentUnit, blank = false) {
  const p = resolveRef(root, { ...prop, ...(blank ? { default: undefined } : {}) });
  if (blank) p.default = undefined;
  const id = `f-${path.replaceAll(".", "-")}`;
  const { text: label, unit, name: labelName } = fieldLabel(name, p, parentUnit);
  let input;
  if (p.enum) {
    input = h("select", { id, name: path, "data-path": path, required: blank, "data-required": blank ? "true" : undefined,
      "data-label": labelName, "data-choices": blank ? p.enum.join(", ") : undefined },
      p.nullable || blank ? h("option", { value: "", selected: blank && value === undefined }, blank ? "— choose —" : "—") : null,
      ...p.enum.map((v) => h("option", { value: v, selected: v === (value ?? p.default) }, v)));
  } else if (p.type === "boolean") {
    input = h("input", { id, name: path, type: "checkbox", "data-path": path, checked: value ?? p.default });
  } else if (p.type === "number" || p.type === "integer") {
    // A field that always has a value (not nullable, with a default) cannot be emptied: left
    // out, the server would store its default in the place of the value it had.
    input = numberInput({ id, name: path, "data-path": path, value: value ?? p.default ?? "" },
      { ...specFromSchema(p, unit), label: errorName(path, labelName), required: blank || (!p.nullable && p.default !== undefined) });
    if (blank) input.required = true;
  } else {
    input = h("input", { id, name: path, type: "text", "data-path": path, value: value ?? p.default ?? "",
      maxlength: p.maxLength, pattern: p.pattern, required: blank });
  }
  const hint = [blank ? "required" : "", p.description, rangeText(p, unit) || (blank && p.enum ? `one of ${p.enum.join(", ")}` : "")]
    .filter(Boolean).join(" · ");
  input.setAttribute("aria-describedby", `${id}-hint ${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, label), input,
    h("span", { class: "hint", id: `${id}-hint` }, hint),
    h("span", { class: "field-error", id: `${id}-error`, "aria-live": "polite" }));
}

export function rangeText(p, unit) {
  const lo = p.minimum ?? p.exclusiveMinimum;
  const hi = p.maximum ?? p.exclusiveMaximum;
  if (lo === undefined && hi === undefined) return "";
  return `range ${lo ?? "−∞"} … ${hi ?? "∞"}${unit ? ` ${unit}` : ""}`;
}

export function setFieldError(input, message) {
  const err = document.getElementById(`${input.id}-error`);
  if (err) err.textContent = message;
  if (message) input.setAttribute("aria-invalid", "true");
  else input.removeAttribute("aria-invalid");
}

/** Put each server error next to its field; return the paths that have no field here. */
export function showFieldErrors(form, errors) {
  const unplaced = [];
  let first = null;
  for (const [path, msg] of Object.entries(errors)) {
    let input = form.querySelector(`[data-path="${CSS.escape(path)}"]`) || form.querySelector(`[name="${CSS.escape(path)}"]`);
    // A model-level error (e.g. max below min) names the object: show it at its first field.
    if (!input) input = form.querySelector(`[data-path^="${CSS.escape(path)}."]`);
    if (input) {
      setFieldError(input, msg);
      first = first || input;
    } else unplaced.push(path);
  }
  if (first) first.focus();
  return unplaced;
}

/** Check the form's required select boxes (a choice the model needs, with no default to
 * stand for it): each empty one refused at its field with its choices; true when all are
 * chosen. Left empty, the server would store its default in place of the patient's own. */
export function checkRequiredChoices(form) {
  let first = null;
  for (const el of form.querySelectorAll("select[data-required]")) {
    const missing = el.value === "";
    setFieldError(el, missing ? `${el.dataset.label}: required; choose ${el.dataset.choices.split(", ").join(" or ")}` : "");
    if (missing && !first) first = el;
  }
  if (first) first.focus();
  return first === null;
}

export function clearFieldErrors(form) {
  for (const el of form.querySelectorAll("[aria-invalid]")) setFieldError(el, "");
}

// -- number fields ----------------------------------------------------------------------
// Every number field of the console is a text input read by numbers.js: what the user typed
// stays on screen as typed (an <input type=number> drops letters, or reads "" for "1e"), and
// it is either the number sent or refused at the field. The declaration the reader needs is
// on the element itself (data-kind, data-label, data-min, …), so a form checks its fields
// without knowing where they came from.

/** A number field's spec from a JSON-schema property (pydantic's ge/gt/le/lt). */
export function specFromSchema(p, unit) {
  return {
    kind: p.type === "integer" ? "integer" : "number", unit: unit || undefined,
    min: p.minimum ?? p.exclusiveMinimum, max: p.maximum ?? p.exclusiveMaximum,
    minExclusive: p.minimum === undefined && p.exclusiveMinimum !== undefined,
    maxExclusive: p.maximum === undefined && p.exclusiveMaximum !== undefined,
  };
}

/** A text input for a number (kind "number" or "integer") or a comma-separated list of
 * numbers (kind "list"), checked as the user types. */
export function numberInput(attrs, spec) {
  const kind = spec.kind || "number";
  const signed = spec.min === undefined || spec.min === null || spec.min < 0;
  const input = h("input", {
    type: "text", autocomplete: "off", spellcheck: "false",
    inputmode: kind === "list" || signed ? "text" : (kind === "integer" ? "numeric" : "decimal"),
    ...attrs,
    "data-kind": kind, "data-label": spec.label, "data-unit": spec.unit,
    "data-min": spec.min, "data-max": spec.max,
    "data-min-exclusive": spec.minExclusive ? "true" : undefined,
    "data-max-exclusive": spec.maxExclusive ? "true" : undefined,
    "data-required": spec.required ? "true" : undefined,
  });
  // Checked as you type (the server still has the last word); an emptied field is not an
  // error here, it is one at submit only if the field is required.
  input.addEventListener("input", () => {
    const r = readNumberInput(input);
    setFieldError(input, r.error && !r.emptyRequired ? r.error : "");
  });
  return input;
}

export const isNumberField = (el) => ["number", "integer", "list"].includes(el.dataset.kind);

function specOf(el) {
  const d = el.dataset;
  const num = (v) => (v === undefined || v === "" ? undefined : Number(v));
  return {
    label: d.label || el.name || el.id, unit: d.unit || undefined,
    kind: d.kind === "integer" ? "integer" : "number",
    min: num(d.min), max: num(d.max),
    minExclusive: d.minExclusive === "true", maxExclusive: d.maxExclusive === "true",
    required: d.required === "true",
  };
}

/** A number field's reading: {value}, {empty: true} (the user left or made it empty) or
 * {error} (nothing may be sent for the form). */
export function readNumberInput(el) {
  const spec = specOf(el);
  // An <input type=number> holding text it cannot read reports "" and badInput: that is
  // something typed, not an empty field.
  if (el.validity && el.validity.badInput) return { error: badInputError(spec) };
  const r = el.dataset.kind === "list" ? parseNumberList(el.value, spec) : parseNumber(el.value, spec);
  if (r.error && el.value.trim() === "") r.emptyRequired = true;
  return r;
}

/** Check every enabled number field of the form (or of the given list); show each refusal
 * at its field, focus the first; true when all are valid. */
export function checkNumberFields(form, fields) {
  let first = null;
  for (const el of fields || form.querySelectorAll("[data-kind]")) {
    if (!isNumberField(el) || el.disabled) continue;
    const r = readNumberInput(el);
    setFieldError(el, r.error || "");
    if (r.error && !first) first = el;
  }
  if (first) first.focus();
  return first === null;
}
