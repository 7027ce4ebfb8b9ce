// Who is logged in, shared by the router (which needs a user for most screens) and the
// setup and login screens (which make one).
import { get, post, setCsrf } from "./api.js";

let me = null;

export const currentUser = () => me;

export function forget() {
  me = null;
}

/** Show the user in the top bar, and the log-out button while one is logged in. */
export function showWho() {
  document.getElementById("who").textContent = me ? `${me.username} · ${me.clinic}` : "";
  document.getElementById("logout").hidden = !me;
}

/** The logged-in user from the server's session cookie (throws when there is none). */
export async function loadMe() {
  me = await get("/auth/me");
  if (me.csrf_token) setCsrf(me.csrf_token);
  return me;
}

export async function login(username, password) {
  me = await post("/auth/login", { username, password });
  if (me && me.csrf_token) setCsrf(me.csrf_token);
  if (!me || !me.username) me = await get("/auth/me");
  showWho();
}

export async function logout() {
  await post("/auth/logout").catch(() => null);
  me = null; setCsrf(null); showWho();
}
