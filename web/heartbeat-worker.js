// The live page's heartbeat, on its own thread and its own socket. The page's main thread
// can be held for long stretches (the 3D view's WebGL runs on the CPU without a GPU, the
// charts paint, ~200 sample messages a second arrive), and a late heartbeat stops the leg:
// a worker's timers do not wait for it. Two paths, so one slow path alone does not stop the
// leg: a WebSocket that carries nothing else (every SOCKET_MS) and POST …/heartbeat (every
// periodMs). The loop faults after 1 s without one. Closing the tab ends the worker, so the
// heartbeat stops and the leg is made safe.
const SOCKET_MS = 100;
let timers = [];
let socket = null;
let stats = { sent: 0, worstGapMs: 0, last: null };

function openSocket(sessionId) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  socket = new WebSocket(`${scheme}//${location.host}/api/v1/sessions/${sessionId}/heartbeat`);
  socket.onclose = () => { socket = null; };
}

onmessage = (ev) => {
  if (ev.data.estop) {
    // The page's E-STOP, on this socket too (it also POSTs it): see routers/heartbeat.py.
    if (socket && socket.readyState === WebSocket.OPEN) socket.send("estop");
    return;
  }
  const { sessionId, csrf, periodMs, stop } = ev.data;
  for (const t of timers) clearInterval(t);
  timers = [];
  if (socket) socket.close();
  socket = null;
  if (stop) return;
  stats = { sent: 0, worstGapMs: 0, last: null };
  openSocket(sessionId);
  const beat = () => {
    fetch(`/api/v1/sessions/${sessionId}/heartbeat`, {
      method: "POST", credentials: "same-origin", headers: { "X-CSRF-Token": csrf || "" },
    }).then((r) => postMessage({ ok: r.ok, status: r.status, stats }),
      () => postMessage({ ok: false, status: 0, stats }));
  };
  const tick = () => {
    // How regular this thread's timer is (tests and `exoconsole bench live` read it).
    const now = performance.now();
    if (stats.last !== null) stats.worstGapMs = Math.max(stats.worstGapMs, now - stats.last);
    stats.last = now;
    if (socket && socket.readyState === WebSocket.OPEN) { socket.send("beat"); stats.sent += 1; }
  };
  beat();
  timers.push(setInterval(beat, periodMs));
  timers.push(setInterval(tick, SOCKET_MS));
};
