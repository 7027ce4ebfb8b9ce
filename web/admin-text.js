// The administrator's screen's words and times (screens/admin.js). Pure (no DOM, no API),
// so that web/tests/admin-text.test.js checks them on their own.

/** The roles a console user may have, in the API's words, and as an administrator reads them. */
export const ROLE_NAMES = { therapist: "therapist", admin: "clinic admin", system: "system administrator" };

/** The audit trail's object types (the API's filter), the accounts' ones first. */
export const AUDIT_OBJECT_TYPES = [
  "user", "users", "api_token", "api_tokens", "clinic", "audit",
  "patient", "session", "custom_routine",
];

/** Page sizes the audit table offers; the first is the default. */
export const AUDIT_PAGE_SIZES = [50, 25, 100];

/** Whether a user (GET /auth/me) may see the administrator's screen: a clinic admin or the
 * system administrator (the server's own rule, access.Principal.is_admin). */
export const isAdmin = (user) => Boolean(user) && (user.role === "admin" || user.role === "system");

export const roleText = (role) => ROLE_NAMES[role] || role;

/** The roles an administrator may give: only the system administrator grants "system". */
export const roleChoices = (me) => (me && me.role === "system" ? ["therapist", "admin", "system"] : ["therapist", "admin"]);

const pad = (n) => String(n).padStart(2, "0");

/** A time as "2026-12-24 14:05:03" (ISO-like, to the second) in the local time whose offset
 * from UTC is ``offsetMin`` minutes (Date's getTimezoneOffset sign: UTC − local; the
 * browser's own by default). "—" for none. */
export function isoLikeTime(epochS, offsetMin) {
  if (epochS === null || epochS === undefined || !Number.isFinite(epochS)) return "—";
  const ms = Math.floor(epochS) * 1000;
  const offset = offsetMin === undefined ? new Date(ms).getTimezoneOffset() : offsetMin;
  const t = new Date(ms - offset * 60_000);
  return `${t.getUTCFullYear()}-${pad(t.getUTCMonth() + 1)}-${pad(t.getUTCDate())} `
    + `${pad(t.getUTCHours())}:${pad(t.getUTCMinutes())}:${pad(t.getUTCSeconds())}`;
}

/** Who an audit row names: the username when known, else the id; a sign-in with an unknown
 * username has no user at all. */
export function auditUserText(userId, names) {
  if (userId === null || userId === undefined) return "— (no account)";
  return names.get(userId) || `user #${userId}`;
}

/** What an audit row acted on: "user #5 (tess)", "api_token #3", "users" (a list); a read
 * of a user's token list names the user ("api_tokens of user #5 (tess)"). */
export function auditObjectText(entry, names) {
  const { object_type: type, object_id: id } = entry;
  if (id === null || id === undefined) return type;
  if (type !== "user" && type !== "api_tokens") return `${type} #${id}`;
  const user = names.has(id) ? `user #${id} (${names.get(id)})` : `user #${id}`;
  return type === "user" ? user : `${type} of ${user}`;
}

/** An audit row's detail in one line: "username: tess, role: therapist"; a user's id with
 * their username when known ("user_id: 2 (tess)"). */
export function auditDetailText(detail, names = new Map()) {
  const value = (k, v) => {
    if (typeof v === "object") return JSON.stringify(v);
    return k === "user_id" && names.has(v) ? `${v} (${names.get(v)})` : String(v);
  };
  const parts = Object.entries(detail || {})
    .filter(([, v]) => v !== null && v !== undefined)
    .map(([k, v]) => `${k}: ${value(k, v)}`);
  return parts.length ? parts.join(", ") : "—";
}

/** Which rows of how many a page shows: "26–50 of 234", "none" for an empty trail. */
export function pageRangeText(offset, shown, total) {
  if (!total || !shown) return total ? `none of ${total} here` : "none";
  return `${offset + 1}–${offset + shown} of ${total}`;
}

/** How many rows the screen's own last read of the log put at the top of the trail it
 * pages through: each read records one "read audit" row, which is in the unfiltered trail
 * and in the "audit" object type's, not in another's. Newest first, those rows push every
 * row already shown one place on. */
export const ownReadShift = (objectType) => (!objectType || objectType === "audit" ? 1 : 0);

/** The offset of the page before (null at the first) or after (null at the last), the
 * trail having grown by ``shift`` rows at its top since the page shown was read. The page
 * before the second is the first: the newest rows, those recorded meanwhile included. */
export function previousOffset(offset, limit, shift = 0) {
  if (offset <= 0) return null;
  return offset - limit <= shift ? 0 : offset - limit + shift;
}
export const nextOffset = (offset, limit, total, shift = 0) => (offset + limit < total ? offset + limit + shift : null);

/** A turned-to page's rows less those the page left showed (someone else's rows recorded
 * meanwhile shift the trail further than the screen's own read): ``before``, how many of
 * them came before the first row kept. */
export function withoutShown(items, shownIds) {
  const kept = items.filter((e) => !shownIds.has(e.id));
  const first = kept.length ? items.indexOf(kept[0]) : items.length;
  return { items: kept, before: first };
}

/** The audit list's query: its page and, when one is chosen, its object type. */
export function auditQuery({ offset, limit, objectType }) {
  const q = new URLSearchParams({ offset: String(offset), limit: String(limit) });
  if (objectType) q.set("object_type", objectType);
  return `/audit?${q}`;
}

/** The new-user form's field a refusal that is not a 422 belongs to (POST /users): the
 * taken username (409), the system role only the system administrator grants (403), a
 * clinic out of reach (404). null: shown in the form's own error box. */
export function createUserErrorField(status, message) {
  const text = String(message || "");
  if (status === 409) return "username";
  if (status === 403 && text.includes("system role")) return "role";
  if (status === 404 && text.includes("clinic")) return "clinic_id";
  return null;
}

/** A user's state in words. */
export const activeText = (user) => (user.disabled ? "deactivated" : "active");

/** An API token's state: "active", or when it was revoked. */
export const tokenStateText = (token, offsetMin) => (
  token.revoked_at === null || token.revoked_at === undefined ? "active" : `revoked ${isoLikeTime(token.revoked_at, offsetMin)}`);

/** Why a user's row offers no change (the server refuses it), or null when it may be changed:
 * nobody deactivates themself or changes their own role, and a clinic admin does not
 * manage the system administrator. */
export function lockedReason(user, me) {
  if (user.id === me.id) return "you cannot deactivate yourself or change your own role";
  if (user.role === "system" && me.role !== "system") return "only the system administrator manages this account";
  return null;
}
