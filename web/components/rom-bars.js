// Measured ROM against the device's, the effective ROM (their intersection) and the usable
// ROM inside it (less the braking margin), as bars; and the words both the patient page and
// the new-session preview say them in.
import { h } from "../dom.js";
import { romGeometry } from "../format.js";

const whole = (v) => String(Math.round(v));

/** The effective and usable ROM in the words the patient page and the preview share:
 * "effective ROM 0…110°, usable 5…105° (5° braking margin kept free at each end)". */
export function romWords([lo, hi], marginDeg) {
  if (!marginDeg) return `effective ROM ${whole(lo)}…${whole(hi)}° (no braking margin)`;
  return `effective ROM ${whole(lo)}…${whole(hi)}°, usable ${whole(lo + marginDeg)}…${whole(hi - marginDeg)}° (${whole(marginDeg)}° braking margin kept free at each end)`;
}

/** The braking margin [°] a session keeps by default (GET /routines: the routines'
 * ``rom_margin`` parameter), or null when none declares it. */
export function defaultMarginDeg(routines) {
  for (const r of (routines && routines.routines) || []) {
    const p = (r.parameters || []).find((x) => x.name === "rom_margin");
    if (p) return p.default;
  }
  return null;
}

function romRow(device, joint, measured, marginDeg) {
  const [dlo, dhi] = joint.rom_deg;
  const { lo, hi, pct } = romGeometry(joint.rom_deg, measured);
  const at = (v) => `${pct(v)}%`;
  // Placed through the CSSOM (the policy refuses style attributes).
  const bar = (cls, a, b, label) => h("span", { class: `rom ${cls}`, title: label, style: { left: at(a), width: `calc(${at(b)} - ${at(a)})` } });
  const m = marginDeg || 0;
  const words = romWords([lo, hi], m);
  return h("div", { class: "rom-row" },
    h("span", { class: "rom-label" }, `${device.name.replace("_", "–")} ${joint.name}`),
    h("div", { class: "rom-track", role: "img", "aria-label": `${joint.name}: device ${dlo}° to ${dhi}°, ${measured ? `measured ${measured.min_deg}° to ${measured.max_deg}°, ` : ""}${words}` },
      bar("device", dlo, dhi, "device ROM"),
      measured ? bar("measured", measured.min_deg, measured.max_deg, "measured ROM") : null,
      bar("effective", lo, hi, "effective ROM"),
      m && hi - lo > 2 * m ? bar("usable", lo + m, hi - m, "usable ROM (less the braking margin)") : null),
    h("span", { class: "rom-values" }, words));
}

/** The patient's ROM section: a row per device joint (each device's joint once);
 * ``marginDeg`` the braking margin sessions keep by default. */
export function romSection(profile, devices, marginDeg = null) {
  const rows = [];
  const seen = new Set();
  for (const device of devices) {
    for (const joint of device.joints) {
      const key = `${device.name}.${joint.name}`;
      if (seen.has(key)) continue;
      seen.add(key);
      rows.push(romRow(device, joint, (profile.rom || {})[joint.name], marginDeg));
    }
  }
  return h("section", { class: "card", "aria-labelledby": "rom-h" }, h("h2", { id: "rom-h" }, "Range of motion"),
    h("p", { class: "legend" }, h("span", { class: "swatch device" }), "device ",
      h("span", { class: "swatch measured" }), "measured ", h("span", { class: "swatch effective" }), "effective (device ∩ measured) ",
      marginDeg ? h("span", { class: "swatch usable" }) : null, marginDeg ? "usable (less the braking margin)" : null),
    ...rows);
}
