// The therapist's change of the routine during a session, in the console's units: what the
// form's values (seconds, percent) ask of POST /sessions/{id}/adjust (SI), and the change in
// words. Pure functions (no page, no API): tested in web/tests/adjust.test.js.

/** The form's fields for a routine's settings now (``settings``: the live snapshot's, SI). */
export function adjustFields(settings) {
  if (!settings) return [];
  const [lo, hi] = settings.cycle_range;
  const fields = [];
  const isGait = settings.amplitude !== undefined;
  fields.push({ name: "cycle_duration", label: isGait ? "Gait period" : "Repetition duration",
    unit: "s", min: lo, max: hi, step: 0.1, value: round(settings.cycle_duration, 1) });
  if (isGait) {
    fields.push({ name: "amplitude", label: "Amplitude", unit: "%", min: 0, max: 100, step: 1,
      value: round(100 * settings.amplitude, 0) });
  } else {
    fields.push({ name: "knee_excursion", label: "Knee excursion", unit: "%", min: 10, max: 100,
      step: 1, value: round(100 * settings.rom_scale[0], 0) });
    fields.push({ name: "ankle_excursion", label: "Ankle excursion", unit: "%", min: 0, max: 100,
      step: 1, value: round(100 * settings.rom_scale[1], 0) });
  }
  return fields;
}

function round(x, digits) {
  const f = 10 ** digits;
  return Math.round(x * f) / f;
}

/** The request for ``values`` ({field name: the text typed}) against the settings now: only
 * what changed, in SI; {error: {field: words}} for a value that is not a number. */
export function adjustRequest(settings, values) {
  const body = {};
  const error = {};
  const num = (name) => {
    const text = String(values[name] ?? "").trim();
    const x = Number(text);
    if (text === "" || !Number.isFinite(x)) error[name] = "a number";
    return x;
  };
  for (const field of adjustFields(settings)) {
    const x = num(field.name);
    if (!error[field.name] && (x < field.min || x > field.max)) {
      error[field.name] = `between ${field.min} and ${field.max} ${field.unit}`;
    }
    if (error[field.name]) continue;
    if (x === field.value) continue;
    if (field.name === "cycle_duration") body.cycle_duration = x;
    else if (field.name === "amplitude") body.amplitude = x / 100;
  }
  if (settings && settings.rom_scale) {
    const knee = num("knee_excursion");
    const ankle = num("ankle_excursion");
    const now = adjustFields(settings);
    if (!Object.keys(error).length
        && (knee !== now[1].value || ankle !== now[2].value)) {
      body.rom_scale = [knee / 100, ankle / 100];
    }
  }
  return Object.keys(error).length ? { error } : { body };
}

/** Which form field an API error's field is ("rom_scale" is both excursions). */
export function formField(apiField) {
  return apiField === "rom_scale" ? "knee_excursion" : apiField;
}

/** The change the server took, in words: "From cycle 3 on: period 2.0 s → 3.0 s, amplitude
 * 60 % → 40 %". */
export function adjustedText(out) {
  const parts = [];
  const s = out.settings || {};
  if (s.cycle_duration) parts.push(`${out.unit === "cycle" ? "period" : "repetition"} ${s.cycle_duration[0].toFixed(1)} s → ${s.cycle_duration[1].toFixed(1)} s`);
  if (s.amplitude) parts.push(`amplitude ${Math.round(100 * s.amplitude[0])} % → ${Math.round(100 * s.amplitude[1])} %`);
  if (s.rom_scale) {
    ["knee", "ankle"].forEach((joint, i) => {
      const [a, b] = [s.rom_scale[0][i], s.rom_scale[1][i]];
      if (a !== b) parts.push(`${joint} excursion ${Math.round(100 * a)} % → ${Math.round(100 * b)} %`);
    });
  }
  return `From ${out.unit} ${out.from_cycle} on: ${parts.join(", ") || "no change"}`;
}
