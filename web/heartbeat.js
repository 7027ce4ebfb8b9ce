// The heartbeat that keeps a real-time session running, on a worker thread of its own
// (heartbeat-worker.js: the page's thread can be held by the 3D view and the charts, and a
// late heartbeat stops the leg). It lives while the live page is shown, and across the hop
// from "new session" to it: the new-session screen starts it before the start command, so
// a start never waits for the live page to load; the live page's cleanup stops it. It ends
// with the session too: the worker stops on the first beat answered 409 (the session's
// loop takes no more commands) and says so, and the live page stops it on the live
// socket's "end".

const heart = { id: null, worker: null };

/** This page's own id (one per loaded page, never stored: a reload or a second tab is a
 * new page). The heartbeat and the page's commands carry it: one page controls a session. */
export const PAGE_ID = (crypto.randomUUID ? crypto.randomUUID()
  : Array.from(crypto.getRandomValues(new Uint8Array(16)), (b) => b.toString(16).padStart(2, "0")).join(""));

// The sessions this tab's pages have kept running (sessionStorage: it outlives a reload of
// the tab, not the tab), so that a reloaded live page can say the stop was its own.
const KEPT = "exo_heartbeat_sessions";

/** Whether a page of this tab sent session ``id``'s heartbeat. */
export function keptByThisTab(id) {
  return (sessionStorage.getItem(KEPT) || "").split(",").includes(String(id));
}

function noteKept(id) {
  const kept = (sessionStorage.getItem(KEPT) || "").split(",").filter(Boolean).slice(-19);
  if (!kept.includes(String(id))) sessionStorage.setItem(KEPT, [...kept, String(id)].join(","));
}

/** Whether a heartbeat runs now, and for which session (tests and `exoconsole bench live`). */
function note() {
  window.exoStats.heartbeatSession = heart.id;
}

/** Run the heartbeat of session ``id`` (kept if it already runs); ``onFailure(status)`` on
 * a failed POST other than 409 (the session no longer runs: the heartbeat then stops);
 * ``onLoopState(state, at)`` with the loop's state from each answer to a beat sent after the
 * page's E-STOP (estopHeartbeat), ``at`` when the worker had it (performance.timeOrigin +
 * performance.now() there); ``onTakenOver(reason)`` when another page has taken the
 * session over (the heartbeat has then stopped). */
export function startHeartbeat(id, onFailure, onLoopState, onTakenOver) {
  if (heart.id !== id) {
    stopHeartbeat();
    heart.id = id;
    heart.worker = new Worker("/heartbeat-worker.js");
    heart.worker.postMessage({ sessionId: id, csrf: sessionStorage.getItem("exo_csrf"), periodMs: 200, pageId: PAGE_ID });
    noteKept(id);
  }
  const worker = heart.worker;
  worker.onmessage = (ev) => {
    window.exoStats.heartbeat = ev.data.stats;
    if (ev.data.ended || ev.data.takenOver) {
      if (heart.worker === worker) stopHeartbeat();
      if (ev.data.takenOver && onTakenOver) onTakenOver(ev.data.reason);
      return;
    }
    if (!ev.data.ok && ev.data.status !== 409 && onFailure) onFailure(ev.data.status);
    if (ev.data.ok && ev.data.afterEstop && ev.data.state && onLoopState) onLoopState(ev.data.state, ev.data.at);
  };
  note();
}

/** The session whose heartbeat this page sends now (null: none). */
export const heartbeatSession = () => heart.id;

export function stopHeartbeat() {
  if (heart.worker) heart.worker.terminate();
  heart.id = null;
  heart.worker = null;
  note();
}

/** The page's E-STOP on the heartbeat's own socket too (the page also POSTs it); the
 * worker then posts a beat at once, whose answer says whether the loop has stopped. */
export function estopHeartbeat(id) {
  if (heart.worker && heart.id === id) heart.worker.postMessage({ estop: true });
}
