// Reading the text of a number field, strictly: what the user typed is either the number
// sent or refused at its field with the field's name and range. It is never dropped, cut to
// a whole number or replaced by a default (Number("") is 0, parseInt("2.5") is 2,
// Number("two") is NaN, which JSON sends as null: each would store a value nobody entered).
// Pure functions (no DOM), so that they can be tested on their own.

// A decimal number as people type it: optional sign, digits with an optional point, an
// optional exponent. No hex, no "Infinity", no thousands separators.
const NUMBER = /^[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?$/;
const DECIMAL_COMMA = /^[+-]?\d*,\d+$/;

/**
 * A number field's declaration.
 * @typedef {{label: string, unit?: string, kind?: "number"|"integer",
 *   min?: number, max?: number, minExclusive?: boolean, maxExclusive?: boolean,
 *   required?: boolean}} NumberSpec
 */

function withUnit(value, unit) {
  if (!unit) return String(value);
  return unit === "°" ? `${value}°` : `${value} ${unit}`;
}

/** What the field accepts, in words: "a number from 20 to 250 kg". */
export function rangeWords(spec) {
  const what = spec.kind === "integer" ? "a whole number" : "a number";
  const { min, max, unit } = spec;
  const hasMin = min !== undefined && min !== null;
  const hasMax = max !== undefined && max !== null;
  if (hasMin && hasMax) {
    const low = spec.minExclusive ? `above ${min}` : `from ${min}`;
    const high = spec.maxExclusive ? `and below ${withUnit(max, unit)}` : `${spec.minExclusive ? "and up to" : "to"} ${withUnit(max, unit)}`;
    return `${what} ${low} ${high}`;
  }
  if (hasMin) return `${what} ${spec.minExclusive ? "above" : "of at least"} ${withUnit(min, unit)}`;
  if (hasMax) return `${what} ${spec.maxExclusive ? "below" : "of at most"} ${withUnit(max, unit)}`;
  return unit ? `${what} in ${unit}` : what;
}

function quoted(text) {
  const t = text.length > 40 ? `${text.slice(0, 39)}…` : text;
  return `“${t}”`;
}

function inRange(v, spec) {
  const { min, max } = spec;
  if (min !== undefined && min !== null && (spec.minExclusive ? !(v > min) : !(v >= min))) return false;
  if (max !== undefined && max !== null && (spec.maxExclusive ? !(v < max) : !(v <= max))) return false;
  return true;
}

/** One number's text against its spec: {value}, {empty: true} (nothing typed) or {error}. */
export function parseNumber(text, spec) {
  const raw = String(text ?? "");
  // The typographic minus (as in the range hints) is the same sign as "-".
  const t = raw.trim().replaceAll("−", "-");
  const enter = `enter ${rangeWords(spec)}`;
  if (t === "") return spec.required ? { error: `${spec.label}: required; ${enter}` } : { empty: true };
  if (DECIMAL_COMMA.test(t)) {
    return { error: `${spec.label}: ${quoted(raw.trim())} has a comma; write the decimal point as “.” and ${enter}` };
  }
  const v = NUMBER.test(t) ? Number(t) : NaN;
  if (!Number.isFinite(v)) return { error: `${spec.label}: ${quoted(raw.trim())} is not a number; ${enter}` };
  if (spec.kind === "integer" && !Number.isInteger(v)) {
    return { error: `${spec.label}: ${raw.trim()} is not a whole number; ${enter}` };
  }
  if (!inRange(v, spec)) return { error: `${spec.label}: ${withUnit(raw.trim(), spec.unit)} is not allowed; ${enter}` };
  return { value: v };
}

/** A comma-separated list of numbers (one per joint), each against the spec. */
export function parseNumberList(text, spec) {
  const t = String(text ?? "").trim();
  if (t === "") return spec.required ? { error: `${spec.label}: required; enter ${rangeWords(spec)} per item, comma-separated` } : { empty: true };
  const out = [];
  for (const item of t.split(",")) {
    const one = parseNumber(item, { ...spec, required: true });
    if (one.error) {
      const why = item.trim() === "" ? "an item is empty" : one.error.slice(spec.label.length + 2);
      return { error: `${spec.label}: ${why} (numbers separated by commas)` };
    }
    out.push(one.value);
  }
  return { value: out };
}

/** The field's value when the browser could not read its text as a number at all (an
 * <input type=number> whose validity says badInput reads "": it is not an emptied field). */
export function badInputError(spec) {
  return `${spec.label}: what was typed is not a number; enter ${rangeWords(spec)}`;
}
