// A form's fields generated from a JSON schema the server publishes (GET /schema): one
// field per property, a fieldset per object, an inline fieldset per object in it.
import { describedUnit, fieldFromSchema, h, resolveRef } from "../dom.js";
import { getPath } from "../paths.js";

const isObject = (p) => p.type === "object" && p.properties;

/** A name in words, capitalised ("torque_caps" reads "Torque caps"). */
const inWords = (name) => { const w = name.replaceAll("_", " "); return w[0].toUpperCase() + w.slice(1); };

/** A group's legend: the schema's title, unless it is a model's class name ("RomSet",
 * one word in camel case), which is no label: then the field's name in words. */
const groupTitle = (p, name) => (p.title && !/^[A-Z][a-z]+[A-Z]\w*$/.test(p.title) ? p.title : inWords(name));

/** The fields of ``schema``'s properties, filled from ``values`` (the stored document).
 * ``blank``: the names of the fields that start empty and must be filled (see
 * fieldFromSchema). */
export function schemaFields(schema, values = {}, blank = []) {
  const out = [];
  for (const [name, prop] of Object.entries(schema.properties)) {
    const resolved = resolveRef(schema, prop);
    if (!isObject(resolved)) {
      out.push(fieldFromSchema(schema, name, name, prop, values[name], undefined, blank.includes(name)));
      continue;
    }
    // The group's own title (the server's schema names it), with the unit its fields share.
    const unit = describedUnit(resolved);
    // A group of plain fields (the torque caps) side by side, as the ROM's pairs are.
    const flat = Object.values(resolved.properties).every((sp) => !isObject(resolveRef(schema, sp)));
    const fs = h("fieldset", { class: flat ? "inline" : undefined }, h("legend", {}, `${groupTitle(resolved, name)}${unit ? ` [${unit}]` : ""}`));
    for (const [sub, sprop] of Object.entries(resolved.properties)) {
      const subResolved = resolveRef(schema, sprop);
      if (isObject(subResolved)) {
        const inner = h("fieldset", { class: "inline" }, h("legend", {}, inWords(sub)));
        for (const [leaf, lprop] of Object.entries(subResolved.properties)) {
          inner.append(fieldFromSchema(schema, `${name}.${sub}.${leaf}`, leaf, lprop, getPath(values, `${name}.${sub}.${leaf}`)));
        }
        fs.append(inner);
      } else {
        // A group's fields may share the unit its description gives ("torque caps [N·m]").
        fs.append(fieldFromSchema(schema, `${name}.${sub}`, sub, sprop, getPath(values, `${name}.${sub}`), describedUnit(resolved)));
      }
    }
    out.push(fs);
  }
  return out;
}
