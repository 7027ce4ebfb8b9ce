// The heartbeat that keeps a real-time session running, on a worker thread of its own
// (heartbeat-worker.js: the page's thread can be held by the 3D view and the charts, and a
// late heartbeat stops the leg). It lives while the live page is shown, and across the hop
// from "new session" to it: the new-session screen starts it before the start command, so
// a start never waits for the live page to load; the live page's cleanup stops it.

const heart = { id: null, worker: null };

/** Run the heartbeat of session ``id`` (kept if it already runs); ``onFailure(status)`` on
 * a failed POST other than 409 (the session no longer runs). */
export function startHeartbeat(id, onFailure) {
  if (heart.id !== id) {
    stopHeartbeat();
    heart.id = id;
    heart.worker = new Worker("/heartbeat-worker.js");
    heart.worker.postMessage({ sessionId: id, csrf: sessionStorage.getItem("exo_csrf"), periodMs: 200 });
  }
  heart.worker.onmessage = (ev) => {
    window.exoStats.heartbeat = ev.data.stats;
    if (!ev.data.ok && ev.data.status !== 409 && onFailure) onFailure(ev.data.status);
  };
}

export function stopHeartbeat() {
  if (heart.worker) heart.worker.terminate();
  heart.id = null;
  heart.worker = null;
}

/** The page's E-STOP on the heartbeat's own socket too (the page also POSTs it). */
export function estopHeartbeat(id) {
  if (heart.worker && heart.id === id) heart.worker.postMessage({ estop: true });
}
