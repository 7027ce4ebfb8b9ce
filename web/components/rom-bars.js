// Measured ROM against the device's, and the effective ROM (their intersection), as bars.
import { h } from "../dom.js";
import { romGeometry } from "../format.js";

function romRow(device, joint, measured) {
  const [dlo, dhi] = joint.rom_deg;
  const { lo, hi, pct } = romGeometry(joint.rom_deg, measured);
  const at = (v) => `${pct(v)}%`;
  // Placed through the CSSOM (the policy refuses style attributes).
  const bar = (cls, a, b, label) => h("span", { class: `rom ${cls}`, title: label, style: { left: at(a), width: `calc(${at(b)} - ${at(a)})` } });
  return h("div", { class: "rom-row" },
    h("span", { class: "rom-label" }, `${device.name.replace("_", "–")} ${joint.name}`),
    h("div", { class: "rom-track", role: "img", "aria-label": `${joint.name}: device ${dlo}° to ${dhi}°, ${measured ? `measured ${measured.min_deg}° to ${measured.max_deg}°, ` : ""}effective ${lo}° to ${hi}°` },
      bar("device", dlo, dhi, "device ROM"),
      measured ? bar("measured", measured.min_deg, measured.max_deg, "measured ROM") : null,
      bar("effective", lo, hi, "effective ROM")),
    h("span", { class: "rom-values" }, `effective ${lo.toFixed(0)}°…${hi.toFixed(0)}°`));
}

/** The patient's ROM section: a row per device joint (each device's joint once). */
export function romSection(profile, devices) {
  const rows = [];
  const seen = new Set();
  for (const device of devices) {
    for (const joint of device.joints) {
      const key = `${device.name}.${joint.name}`;
      if (seen.has(key)) continue;
      seen.add(key);
      rows.push(romRow(device, joint, (profile.rom || {})[joint.name]));
    }
  }
  return h("section", { class: "card", "aria-labelledby": "rom-h" }, h("h2", { id: "rom-h" }, "Range of motion"),
    h("p", { class: "legend" }, h("span", { class: "swatch device" }), "device ",
      h("span", { class: "swatch measured" }), "measured ", h("span", { class: "swatch effective" }), "effective"),
    ...rows);
}
