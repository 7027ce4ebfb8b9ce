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

/** A planned count that may be fractional (a routine planned by its duration). */
const count = (n) => (Number.isInteger(n) ? String(n) : num(n));

/** The dose's first line: "3 of 3 repetitions", or, planned by time, "1 complete repetition
 * of 1.1 planned (20.0 s)". */
export function doseCountText(dose) {
  if (dose.cycles_done === null || dose.cycles_done === undefined) return "not known (the plan could not be rebuilt)";
  const unit = (n) => `${dose.unit}${n === 1 ? "" : "s"}`;
  const planned = dose.cycles_planned;
  const whole = Math.abs(planned - Math.round(planned)) < 1e-6;
  if (whole) return `${dose.cycles_done} of ${Math.round(planned)} ${unit(Math.round(planned))}`;
  return `${dose.cycles_done} complete ${unit(dose.cycles_done)} of ${count(planned)} planned (${seconds(dose.routine_time_planned)} routine)`;
}

/** The routine's own settings as [label, text] rows. */
export function routineRows(routine, dose) {
  const rows = [["Controller", routine.controller || "—"], ["Legs", routine.legs], ["Pace", routine.pace]];
  if (routine.duration !== null && routine.duration !== undefined) rows.push(["Planned", `${seconds(routine.duration)} of routine`]);
  else rows.push(["Planned", `${routine.repetitions} ${dose.unit}s`]);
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
