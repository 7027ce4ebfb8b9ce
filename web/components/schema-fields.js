// A form's fields generated from a JSON schema the server publishes (GET /schema): one
// field per property, a fieldset per object, an inline fieldset per object in it.
import { describedUnit, fieldFromSchema, h, resolveRef } from "../dom.js";
import { getPath } from "../paths.js";

const isObject = (p) => p.type === "object" && p.properties;

/** The fields of ``schema``'s properties, filled from ``values`` (the stored document). */
export function schemaFields(schema, values = {}) {
  const out = [];
  for (const [name, prop] of Object.entries(schema.properties)) {
    const resolved = resolveRef(schema, prop);
    if (!isObject(resolved)) {
      out.push(fieldFromSchema(schema, name, name, prop, values[name]));
      continue;
    }
    const fs = h("fieldset", {}, h("legend", {}, resolved.title || name));
    for (const [sub, sprop] of Object.entries(resolved.properties)) {
      const subResolved = resolveRef(schema, sprop);
      if (isObject(subResolved)) {
        const inner = h("fieldset", { class: "inline" }, h("legend", {}, sub));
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
