// The therapist's change of the routine during a session, in the console's units: what the
// form's values (seconds, percent) ask of POST /sessions/{id}/adjust (SI), and the change in
// words (format.js, re-exported); and the live page's figures that follow from it
// (screens/live.js): the time left of the routine as adjusted, the alarm list in time order.
// Pure functions (no page, no API): tested in web/tests/adjust.test.js and
// web/tests/live-events.test.js.
import { adjustedText } from "./format.js";

export { adjustedText };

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


// -- the live page's words -------------------------------------------------------------------


/** The progress the live page shows, from the one shown (``kept``) and a message's
 * (``doc``: the server's progress document with ``at``, the loop time of the message):
 * the newest by loop time (the socket's state and change messages overtake queued samples,
 * which are then older news); the routine as last adjusted (``routineS``: the adjust
 * answer's or ``adjusted`` message's routine_s, null before any); within one start
 * (``since``: the loop time of the latest start) the time done never goes back, and while
 * ``frozen`` (paused, stopped) it stands at what was shown. */
export function progressShown(kept, doc, { routineS = null, frozen = false, since = null } = {}) {
  if (!doc) return kept;
  const at = doc.at ?? -Infinity;
  const keptAt = kept ? kept.at ?? -Infinity : -Infinity;
  if (kept && at < keptAt) return kept;
  const sameStart = Boolean(kept) && (since === null || since === undefined || keptAt >= since);
  const base = sameStart && (frozen || kept.done_s > doc.done_s) ? kept : doc;
  const routine = routineS ?? doc.routine_s;
  const done = Math.min(base.done_s, routine);
  return { ...base, at, done_s: done, routine_s: routine, left_s: Math.max(0, routine - done) };
}

const STANDS = { paused: "paused", faulted: "stopped", estopped: "stopped", idle: "not running" };

/** The head's "Time left" from the progress shown: "9 min 7 s", said with why it stands
 * ("(paused)", "(stopped)"); once the session has ended, none (never a time still to run). */
export function liveTimeLeft(progress, state, ended = false) {
  if (ended) return "none: the session has ended";
  if (!progress) return "—";
  const secs = Math.max(0, Math.ceil(progress.routine_s - progress.done_s - 1e-9));
  if (state === "finished" || secs === 0) return "0 s (routine done)";
  const left = secs < 60 ? `${secs} s` : `${Math.floor(secs / 60)} min ${secs % 60} s`;
  return STANDS[state] ? `${left} (${STANDS[state]})` : left;
}

/** Put ``entry`` ({ t, body, error }) into the alarm list ``entries`` in session-time
 * order (oldest first; one without a time is heard now: after what is known); the index it
 * took, or -1 when the same line (time and words) is there already (the history repeats
 * what the live socket said). */
export function insertEntry(entries, entry) {
  const key = entry.t ?? (entries.length ? entries[entries.length - 1].key : -Infinity);
  if (entry.t !== null && entry.t !== undefined
      && entries.some((x) => x.t === entry.t && x.body === entry.body)) return -1;
  let i = entries.length;
  while (i > 0 && entries[i - 1].key > key) i -= 1;
  entries.splice(i, 0, { ...entry, key });
  return i;
}
