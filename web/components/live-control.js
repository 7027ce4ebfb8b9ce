// Which page controls a live session (screens/live.js). One page sends the session's
// heartbeat and its commands; any other page on it watches: labelled so, without the
// controls and without a heartbeat, until the therapist takes it over here (confirmed, as it
// stops the other page's control). E-STOP stays on every page: stopping the leg is never
// refused to anyone looking at it.
import { ApiError, post } from "../api.js";
import { h } from "../dom.js";
import { PAGE_ID, keptByThisTab } from "../heartbeat.js";

/** [ms] a reloaded page waits at most this long for its previous self's control to lapse
 * (the server's CONTROLLER_LAPSE_S, plus a margin) before it shows itself as watching. */
const RELOAD_WAIT_MS = 4000;

/** Ask for control of session ``id`` for this page: true when granted, false when another
 * page has it. A page of this tab that kept the session running (a reload) waits for its
 * old self's control to lapse (it let go on unload, unless that request was lost). */
export async function claimControl(id, takeOver = false) {
  const until = performance.now() + (keptByThisTab(id) && !takeOver ? RELOAD_WAIT_MS : 0);
  for (;;) {
    try {
      await post(`/sessions/${id}/control`, { page_id: PAGE_ID, take_over: takeOver });
      return true;
    } catch (err) {
      if (!(err instanceof ApiError) || err.status !== 409) throw err;
      if (performance.now() >= until) return false;
      await new Promise((done) => setTimeout(done, 500));
    }
  }
}

/** Let go of session ``id`` as the page goes away (kept alive past the page's unload). */
export function releaseControl(id) {
  const csrf = sessionStorage.getItem("exo_csrf") || "";
  fetch(`/api/v1/sessions/${id}/control/release`, {
    method: "POST", keepalive: true, credentials: "same-origin",
    headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf },
    body: JSON.stringify({ page_id: PAGE_ID }),
  }).catch(() => {});
}

/** The watching banner: ``show(why)`` (why: another page controls it, or it was taken from
 * this page), ``hide()``. ``onTakeOver`` runs once the therapist has confirmed. */
export function watchingBanner(onTakeOver) {
  const why = h("span", { id: "watching-why", class: "hint" });
  const take = h("button", { type: "button", id: "take-over" }, "Take over");
  const element = h("div", { id: "watching", class: "watching", role: "status", hidden: true },
    h("strong", {}, "Watching — controlled from another page"), " ", why, " ", take);
  take.addEventListener("click", () => {
    if (window.confirm("Take over this session here? The other page will then only watch it.")) onTakeOver();
  });
  return {
    element,
    show(text) { why.textContent = text || "This page only watches: E-STOP works here, the other controls are on the page in control."; element.hidden = false; },
    hide() { element.hidden = true; },
  };
}
