// The clinical report's figures in words (pure functions, no DOM): the server's report
// (GET /sessions/{id}/report) is SI with degrees in its `_deg` fields; these write them
// for a therapist — degrees with one decimal, seconds, N·m.

// A typographic minus for negative figures ("−7.4°"), as the changes are written.
const num = (v, digits = 1) => (v === null || v === undefined ? "—" : Number(v).toFixed(digits).replace(/^-/, "−"));

/** "12.4 s" (one decimal), "—" when unknown. */
export const seconds = (s) => (s === null || s === undefined ? "—" : `${num(s)} s`);

/** "1.2°" (one decimal unless told), "—" when unknown. */
export const degrees = (d, digits = 1) => (d === null || d === undefined ? "—" : `${num(d, digits)}°`);

/** "10.0° to 90.0°" from a { min, max } in degrees. */
export const degRange = (r) => (r ? `${num(r.min)}° to ${num(r.max)}°` : "—");

/** A signed change in degrees: "+2.5°", "−1.0°". */
export function degChange(d) {
  if (d === null || d === undefined) return "—";
  const sign = d > 0.05 ? "+" : d < -0.05 ? "−" : "±";
  return `${sign}${num(Math.abs(d))}°`;
}

/** A share as a percentage: "99 %". */
export const percent = (f) => (f === null || f === undefined ? "—" : `${Math.round(100 * f)} %`);

/** The dose's first line, in whole repetitions or cycles (never a fraction): "3 of 3
 * repetitions"; a routine planned by its duration that ends on a partial one says so,
 * "1 of 1 repetitions, plus a partial one of 2.0 s" (or "… partial one of 2.0 s not
 * reached" when the session ended before it); a routine shorter than one: "no complete
 * repetition: the routine is one partial repetition of 4.0 s (a whole one is 18.0 s)". */
export function doseCountText(dose) {
  if (dose.cycles_done === null || dose.cycles_done === undefined) return "not known (the plan could not be rebuilt)";
  const planned = dose.cycles_planned;
  const unit = (n) => `${dose.unit}${n === 1 ? "" : "s"}`;
  const partial = dose.partial_cycle;
  if (partial === null || partial === undefined) return `${dose.cycles_done} of ${planned} ${unit(planned)}`;
  const tail = `partial one of ${seconds(partial)}${dose.partial_cycle_done ? "" : " not reached"}`;
  if (planned === 0) {
    return `no complete ${dose.unit}: the routine is one partial ${dose.unit} of ${seconds(partial)} (a whole one is ${seconds(dose.cycle_duration)})${dose.partial_cycle_done ? "" : ", not run to its end"}`;
  }
  return `${dose.cycles_done} of ${planned} ${unit(planned)}, plus a ${tail}`;
}

/** The routine's planned length, as changed during the session when it was: "610.0 s of
 * routine (as changed from gait cycle 11 on)", "5 gait cycles". The dose's figures, so the
 * report has one planned figure. */
export function plannedText(routine, dose) {
  const changed = dose.adjusted_from_cycle === null || dose.adjusted_from_cycle === undefined
    ? "" : ` (as changed from ${dose.unit} ${dose.adjusted_from_cycle} on)`;
  const byTime = routine.duration !== null && routine.duration !== undefined;
  if (byTime) return `${seconds(dose.routine_time_planned ?? routine.duration)} of routine${changed}`;
  const n = dose.cycles_planned ?? routine.repetitions;
  return `${n} ${dose.unit}${n === 1 ? "" : "s"}${changed}`;
}

/** The routine's own settings as [label, text] rows. */
export function routineRows(routine, dose) {
  const rows = [["Controller", routine.controller || "—"], ["Legs", routine.legs], ["Pace", routine.pace]];
  rows.push(["Planned", plannedText(routine, dose)]);
  // The cycle's length and the gait amplitude are the dose's (doseRows).
  if (routine.ramp_time !== null && routine.ramp_time !== undefined) rows.push(["Amplitude ramp", seconds(routine.ramp_time)]);
  if (routine.rom_scale) rows.push(["Excursion scale", routine.rom_scale.map((x) => percent(x)).join(", ")]);
  if (routine.rom_margin_deg !== null && routine.rom_margin_deg !== undefined) rows.push(["Braking margin", `${num(routine.rom_margin_deg)}°`]);
  rows.push(["Lead-in / lead-out", `${seconds(dose.lead_in)} / ${seconds(dose.lead_out)}`]);
  return rows;
}

/** The dose as [label, text] rows. */
export function doseRows(dose) {
  const rows = [
    [dose.unit === "gait cycle" ? "Gait cycles done" : "Repetitions done", doseCountText(dose)],
    ["Routine time", `${seconds(dose.routine_time_done)} of ${seconds(dose.routine_time_planned)}`],
    ["Active time", seconds(dose.active_time)],
    ["Paused", seconds(dose.paused_time)],
    [dose.unit === "gait cycle" ? "Gait period" : "Repetition length", seconds(dose.cycle_duration)],
  ];
  if (dose.amplitude !== null && dose.amplitude !== undefined) rows.push(["Gait amplitude", num(dose.amplitude, 2)]);
  return rows;
}

/** "14.5 of 20.0 N·m" and whether the applied torque stayed within the cap. */
export function torqueText(j) {
  if (j.torque_applied_peak === null || j.torque_applied_peak === undefined) return "—";
  return `${num(j.torque_applied_peak)} of ${num(j.torque_cap)} N·m`;
}

export function capText(j) {
  if (j.torque_within_cap === null || j.torque_within_cap === undefined) return "—";
  if (!j.torque_within_cap) return "above the cap";
  return j.commanded_above_cap ? "at the cap (command limited)" : "within the cap";
}

/** "Left knee" from a joint entry. */
export const jointName = (j) => `${j.leg[0].toUpperCase()}${j.leg.slice(1)} ${j.joint}`;

/** Pain or comfort out of 10, "not scored" when empty. */
export const scoreText = (v) => (v === null || v === undefined || v === "" ? "not scored" : `${v} / 10`);

const legList = (legs) => legs.join(" and ");

/** The words under the ROM table about the last session: what it is compared with, or why
 * some or all of it cannot be (``legs``: this report's legs; ``name``, ``day``: the previous
 * session's, e.g. "Session 2", " (2026-12-23)"). */
export function previousText(prev, legs, name, day) {
  if (!prev) return "No previous completed session of this routine on these legs to compare with.";
  const compared = prev.legs_compared || [];
  const what = `${name}${day}, the patient's previous completed session of this routine`;
  if (!compared.length) {
    return `${what}, has no range-of-motion figures for the ${legList(legs)} ${legs.length > 1 ? "legs" : "leg"}: nothing to compare.`;
  }
  const missing = legs.filter((l) => !compared.includes(l));
  const ran = prev.legs_run === "both" ? "both legs" : `the ${prev.legs_run} leg only`;
  const gap = missing.length ? ` It ran ${ran}: the ${legList(missing)} ${missing.length > 1 ? "legs have" : "leg has"} no previous figures.` : "";
  return `Compared with ${what}${legs.length > 1 || missing.length ? ` (${legList(compared)} ${compared.length > 1 ? "legs" : "leg"})` : ""}.${gap}`;
}
