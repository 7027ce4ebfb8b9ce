// The therapist's console: a hash-routed single page of plain ES modules (no build step).
// This file is the router and the boot; each screen is a module of screens/ whose
// render(root, params) shows it and returns its cleanup (timers, sockets, workers and
// listeners to stop when the router leaves it).
import { ApiError, get } from "./api.js";
import { currentUser, forget, loadMe, logout, showWho } from "./auth.js";
import { h } from "./dom.js";
import { isAdmin } from "./admin-text.js";
import { currentHash, isSetupHash, matchRoute, needsLogin, setupDoneRoute, setupRedirect } from "./router.js";
import * as admin from "./screens/admin.js";
import * as live from "./screens/live.js";
import * as login from "./screens/login.js";
import * as newSession from "./screens/new-session.js";
import * as patientForm from "./screens/patient-form.js";
import * as patient from "./screens/patient.js";
import * as patients from "./screens/patients.js";
import * as replay from "./screens/replay.js";
import * as setup from "./screens/setup.js";
import * as summary from "./screens/summary.js";

const SCREENS = {
  setup, login, admin, "patient-form": patientForm, "new-session": newSession, patient, live, replay, summary, patients,
};

const main = document.getElementById("main");
// The current screen's cleanups. A screen still rendering when the router moves on adds
// its cleanup here once it is done: it then runs when the router leaves the current one.
let leaving = [];

/** The top bar's link to the administrator's screen, for administrators only. */
function showAdminLink() {
  document.getElementById("nav-admin").hidden = !isAdmin(currentUser());
}

/** Where #/setup goes instead on a console already set up (null: show the setup screen). */
async function setupDoneTarget() {
  const status = await get("/setup").catch(() => null);
  if (!status || status.needed) return null;
  const loggedIn = currentUser() !== null || await loadMe().then(() => true, () => false);
  return setupDoneRoute(status.needed, loggedIn);
}

async function route() {
  const redirect = setupRedirect(location.pathname, location.search);
  if (redirect) { location.replace(redirect); return; }
  for (const cleanup of leaving) cleanup();
  leaving = [];
  const hash = currentHash(location.hash);
  if (isSetupHash(hash)) {
    // replace, not a new history entry: Back must not land on #/setup and bounce again.
    const target = await setupDoneTarget();
    if (target) { location.replace(target); return; }
  }
  if (needsLogin(hash) && currentUser() === null) {
    const status = await get("/setup").catch(() => null);
    if (status && status.needed) { location.hash = "#/setup"; return; }
    try {
      await loadMe();
    } catch (err) {
      location.hash = "#/login"; return;
    }
  }
  showWho();
  showAdminLink();
  const found = matchRoute(hash);
  if (!found) return;
  main.replaceChildren();
  try {
    const cleanup = await SCREENS[found.screen].render(main, found.params);
    if (typeof cleanup === "function") leaving.push(cleanup);
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) { forget(); showAdminLink(); location.hash = "#/login"; return; }
    main.append(h("p", { class: "error", role: "alert" }, String(err.message || err)));
  }
  main.focus({ preventScroll: true });
}

document.getElementById("logout").addEventListener("click", async () => {
  await logout();
  showAdminLink();
  location.hash = "#/login";
});

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", route);
