// The console's routes: which screen a location hash shows, with its parameters. Pure (no
// DOM), so that the matching can be tested on its own (web/tests/router.test.js); app.js
// maps each screen's name to its module.

const id = (m) => Number(m[1]);

/** [pattern, screen, params from the match], first match wins. */
export const ROUTES = [
  [/^#\/setup/, "setup", () => ({})],
  [/^#\/login/, "login", () => ({})],
  [/^#\/admin/, "admin", () => ({})],
  [/^#\/patients\/new$/, "patient-form", () => ({ id: null })],
  [/^#\/patients\/(\d+)\/edit$/, "patient-form", (m) => ({ id: id(m) })],
  [/^#\/patients\/(\d+)\/new-session$/, "new-session", (m) => ({ patientId: id(m) })],
  [/^#\/patients\/(\d+)$/, "patient", (m) => ({ id: id(m) })],
  [/^#\/sessions\/(\d+)\/live$/, "live", (m) => ({ id: id(m) })],
  [/^#\/sessions\/(\d+)\/replay$/, "replay", (m) => ({ id: id(m) })],
  [/^#\/sessions\/(\d+)$/, "summary", (m) => ({ id: id(m) })],
  [/^#\/patients/, "patients", () => ({})],
];

/** The hash a location shows: the patients' list when it has none. */
export const currentHash = (hash) => hash || "#/patients";

/** The screen and its parameters for a hash, or null when no route matches. */
export function matchRoute(hash, routes = ROUTES) {
  for (const [pattern, screen, params] of routes) {
    const m = hash.match(pattern);
    if (m) return { screen, params: params(m) };
  }
  return null;
}

/** Whether a hash's screen needs a logged-in user (all but setup and login). */
export const needsLogin = (hash) => !hash.startsWith("#/setup") && !hash.startsWith("#/login");

/** The server prints its one-time link as /setup?token=…: the page's own route is
 * #/setup. The address to go to instead, or null when the path is the console's own. */
export const setupRedirect = (pathname, search) => (pathname === "/setup" ? `/#/setup${search}` : null);

/** Whether a hash is the one-time setup's screen. */
export const isSetupHash = (hash) => hash.startsWith("#/setup");

/** Where #/setup goes on a console already set up (GET /setup says needed: false): the
 * console for a logged-in user, else the login; null while setup is still needed (or the
 * server could not say), when the setup screen shows. */
export function setupDoneRoute(needed, loggedIn) {
  if (needed !== false) return null;
  return loggedIn ? "#/patients" : "#/login";
}

/** The setup token a #/setup?token=… hash carries ("" when none). */
export const setupToken = (hash) => new URLSearchParams(hash.split("?")[1] || "").get("token") || "";
