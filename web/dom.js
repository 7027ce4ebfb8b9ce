// Small DOM builders and the form fields generated from the server's published JSON schema.

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, "");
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
// SI suffixes of field names (the API's convention: the unit is in the name), for labels.
const SUFFIX_UNITS = [["_deg", "°"], ["_nm", "N·m"], ["_kg", "kg"], ["_hz", "Hz"], ["_cm", "cm"], ["_m", "m"], ["_s", "s"]];

/** A field's label: the schema's own title when it wrote one, else the field name in words
 * without its unit suffix (pydantic's automatic "Height M" reads badly); the unit from the
 * description's "[unit]", else from the suffix. */
export function fieldLabel(name, p) {
  const words = name.split("_").filter(Boolean);
  const automatic = words.map((w) => w[0].toUpperCase() + w.slice(1)).join(" ");
  const described = (p.description || "").match(UNIT);
  let unit = described ? described[1] : null;
  let text = p.title && p.title !== automatic ? p.title : null;
  if (!text) {
    let base = name;
    const suffix = SUFFIX_UNITS.find(([suf]) => base.endsWith(suf) && base.length > suf.length);
    if (suffix) { base = base.slice(0, -suffix[0].length); unit = unit || suffix[1]; }
    text = base.replaceAll("_", " ").replace(/\brom\b/gi, "ROM");
    text = text[0].toUpperCase() + text.slice(1);
  }
  return { text: unit ? `${text} [${unit}]` : text, unit };
}

/** One labelled input for a schema property: type, range, unit and help from the schema. */
export function fieldFromSchema(root, path, name, prop, value) {
  const p = resolveRef(root, prop);
  const id = `f-${path.replaceAll(".", "-")}`;
  const { text: label, unit } = fieldLabel(name, p);
  let input;
  if (p.enum) {
    input = h("select", { id, name: path, "data-path": path },
      p.nullable ? h("option", { value: "" }, "—") : null,
      ...p.enum.map((v) => h("option", { value: v, selected: v === (value ?? p.default) }, v)));
  } else if (p.type === "boolean") {
    input = h("input", { id, name: path, type: "checkbox", "data-path": path, checked: value ?? p.default });
  } else if (p.type === "number" || p.type === "integer") {
    const lo = p.minimum ?? p.exclusiveMinimum;
    const hi = p.maximum ?? p.exclusiveMaximum;
    input = h("input", { id, name: path, type: "number", "data-path": path, "data-kind": p.type,
      step: p.type === "integer" ? 1 : "any", min: lo, max: hi, value: value ?? p.default ?? "" });
    input.addEventListener("input", () => {
      // Ranges checked as you type; the server still has the last word.
      const v = Number(input.value);
      const msg = input.value === "" ? "" :
        (lo !== undefined && (p.exclusiveMinimum !== undefined ? v <= lo : v < lo)) ||
        (hi !== undefined && (p.exclusiveMaximum !== undefined ? v >= hi : v > hi))
          ? `allowed ${lo ?? "−∞"} … ${hi ?? "∞"}${unit ? ` ${unit}` : ""}` : "";
      setFieldError(input, msg);
    });
  } else {
    input = h("input", { id, name: path, type: "text", "data-path": path, value: value ?? p.default ?? "",
      maxlength: p.maxLength, pattern: p.pattern });
  }
  const hint = [p.description, rangeText(p, unit)].filter(Boolean).join(" · ");
  input.setAttribute("aria-describedby", `${id}-hint ${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, label), input,
    h("span", { class: "hint", id: `${id}-hint` }, hint),
    h("span", { class: "field-error", id: `${id}-error`, "aria-live": "polite" }));
}

function rangeText(p, unit) {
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

export function clearFieldErrors(form) {
  for (const el of form.querySelectorAll("[aria-invalid]")) setFieldError(el, "");
}
