// The pure parts of dom.js: schema references, labels, units, ranges of the generated fields.
import assert from "node:assert/strict";
import { test } from "node:test";
import { describedUnit, errorName, fieldLabel, inWords, rangeText, resolveRef, specFromSchema } from "../dom.js";

const root = { $defs: { Side: { enum: ["left", "right", "both"], type: "string", title: "Side" } } };

test("resolveRef follows a $ref, keeping the property's own keys", () => {
  const p = resolveRef(root, { $ref: "#/$defs/Side", default: "right" });
  assert.deepEqual(p.enum, ["left", "right", "both"]);
  assert.equal(p.default, "right");
  assert.equal(p.$ref, undefined);
});

test("resolveRef reads anyOf [X, null] as a nullable X", () => {
  const p = resolveRef(root, { anyOf: [{ type: "number", minimum: 0 }, { type: "null" }], default: null });
  assert.equal(p.type, "number");
  assert.equal(p.minimum, 0);
  assert.equal(p.nullable, true);
  const ref = resolveRef(root, { anyOf: [{ $ref: "#/$defs/Side" }, { type: "null" }] });
  assert.deepEqual(ref.enum, ["left", "right", "both"]);
  assert.equal(ref.nullable, true);
  // A true union stays as it is.
  const union = { anyOf: [{ type: "number" }, { type: "string" }] };
  assert.equal(resolveRef(root, union), union);
});

test("describedUnit takes one unit in brackets, not a list", () => {
  assert.equal(describedUnit({ description: "Torque caps [N·m] per joint" }), "N·m");
  assert.equal(describedUnit({ description: "ROM [min, max]" }), undefined);
  assert.equal(describedUnit({}), undefined);
});

test("fieldLabel: the unit from the suffix, the description or the group", () => {
  assert.deepEqual(fieldLabel("height_m", { title: "Height M" }), { text: "Height [m]", unit: "m", name: "Height" });
  assert.deepEqual(fieldLabel("mass_kg", {}), { text: "Mass [kg]", unit: "kg", name: "Mass" });
  assert.deepEqual(fieldLabel("min_deg", {}), { text: "Min [°]", unit: "°", name: "Min" });
  assert.deepEqual(fieldLabel("acl_grade", {}), { text: "ACL grade", unit: null, name: "ACL grade" });
  assert.deepEqual(fieldLabel("knee", {}, "N·m"), { text: "Knee [N·m]", unit: "N·m", name: "Knee" });
  assert.deepEqual(fieldLabel("birth_year", { title: "Year of birth" }), { text: "Year of birth", unit: null, name: "Year of birth" });
  assert.deepEqual(fieldLabel("thigh_m", { description: "Thigh length [cm]" }), { text: "Thigh [cm]", unit: "cm", name: "Thigh" });
  // A name that is only a suffix keeps it (no empty label).
  assert.equal(fieldLabel("_m", {}).text.length > 0, true);
});

test("inWords and errorName name a nested field after its parents", () => {
  assert.equal(inWords("rom_knee"), "ROM knee");
  assert.equal(errorName("mass_kg", "Mass"), "Mass");
  assert.equal(errorName("torque_caps.knee", "Knee"), "Torque caps knee");
  assert.equal(errorName("rom.knee.min_deg", "Min"), "ROM knee min");
  assert.equal(errorName("rom.knee.acl", "ACL grade"), "ROM knee ACL grade");
});

test("specFromSchema and rangeText read pydantic's bounds", () => {
  assert.deepEqual(specFromSchema({ type: "integer", minimum: 1, maximum: 100 }), {
    kind: "integer", unit: undefined, min: 1, max: 100, minExclusive: false, maxExclusive: false });
  assert.deepEqual(specFromSchema({ type: "number", exclusiveMinimum: 0, maximum: 3 }, "m"), {
    kind: "number", unit: "m", min: 0, max: 3, minExclusive: true, maxExclusive: false });
  assert.equal(rangeText({ minimum: 20, maximum: 250 }, "kg"), "range 20 … 250 kg");
  assert.equal(rangeText({ exclusiveMinimum: 0 }), "range 0 … ∞");
  assert.equal(rangeText({ maximum: 5 }), "range −∞ … 5");
  assert.equal(rangeText({}), "");
});
