// The live page's heartbeat, on its own thread and its own socket. The page's main thread
// can be held for long stretches (the 3D view's WebGL runs on the CPU without a GPU, the
// charts paint, ~200 sample messages a second arrive), and a late heartbeat stops the leg:
// a worker's timers do not wait for it. Two paths, so one slow path alone does not stop the
// leg: a WebSocket that carries nothing else (every SOCKET_MS) and POST …/heartbeat (every
// periodMs). The loop faults after 1 s without one. Closing the tab ends the worker, so the
// heartbeat stops and the leg is made safe.
//
// It stops by itself when the session has ended: a POST answered 409 says the session's
// loop takes no more commands, and none of this session's ever will again (an ended
// session is never started afresh; a new one has a new id). The page learns it from the
// message { ended: true }.
//
// One page controls a session: the beats carry the page's own id (pageId: the socket's
// ?page=, the POST's X-Console-Page header). A beat from a page that another one has taken
// the session from is answered by closing the socket with NOT_CONTROLLER: the worker stops
// for good too and tells the page { takenOver: true, reason }.
//
// Each answer also carries the loop's state; the answers to beats sent after the page's
// E-STOP say so (afterEstop), and beats go at once with the E-STOP and soon after it. The
// socket answers the E-STOP itself with the loop's state once the loop has latched it. The
// page confirms the stop on its button from the first of these, without waiting behind the
// samples queued on its live socket.
const SOCKET_MS = 100;
// [ms] after the page's E-STOP, beats besides the one at once: the loop takes a few
// milliseconds to stop, and the next regular beat may be a period away.
const ESTOP_KICKS_MS = [15, 30, 50, 75, 100, 150];
const ENDED = 409;
const NOT_CONTROLLER = 4409;
let timers = [];
let socket = null;
let stats = { sent: 0, worstGapMs: 0, last: null };
// Which run of the heartbeat is current: an answer to an earlier run's POST changes nothing.
let run = 0;
// The page's E-STOP presses so far (a beat's answer counts for the latest press only if
// the beat was sent after it), and the beat to post at once on one.
let presses = 0;
let kick = null;

function openSocket(sessionId, pageId, onTakenOver, onStopAnswer) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const page = pageId ? `?page=${encodeURIComponent(pageId)}` : "";
  socket = new WebSocket(`${scheme}//${location.host}/api/v1/sessions/${sessionId}/heartbeat${page}`);
  // The server's one reply: the loop's state once it has latched this socket's E-STOP.
  socket.onmessage = (ev) => { if (typeof ev.data === "string") onStopAnswer(ev.data); };
  socket.onclose = (ev) => {
    socket = null;
    if (ev.code === NOT_CONTROLLER) onTakenOver(ev.reason);
  };
}

function halt() {
  for (const t of timers) clearInterval(t);
  timers = [];
  if (socket) socket.close();
  socket = null;
}

onmessage = (ev) => {
  if (ev.data.estop) {
    // The page's E-STOP, on this socket too (it also POSTs it): see routers/heartbeat.py.
    if (socket && socket.readyState === WebSocket.OPEN) socket.send("estop");
    presses += 1;
    if (kick) {
      kick();
      for (const ms of ESTOP_KICKS_MS) setTimeout(() => { if (kick) kick(); }, ms);
    }
    return;
  }
  const { sessionId, csrf, periodMs, stop, pageId } = ev.data;
  halt();
  run += 1;
  presses = 0;
  kick = null;
  if (stop) return;
  const mine = run;
  stats = { sent: 0, worstGapMs: 0, last: null };
  openSocket(sessionId, pageId, (reason) => {
    if (mine !== run) return;
    halt();
    run += 1;
    kick = null;
    postMessage({ ok: false, status: NOT_CONTROLLER, stats, takenOver: true, reason });
  }, (state) => answered(true, 200, state, presses > 0));
  const answered = (ok, status, state, afterEstop) => {
    if (mine !== run) return;
    if (status === ENDED) {
      halt();
      run += 1;
      kick = null;
      postMessage({ ok, status, stats, ended: true });
      return;
    }
    // When the answer reached this thread, on the page's clock (a worker's own time origin
    // differs): the page tells the loop's answer apart from its own delay in showing it.
    postMessage({ ok, status, stats, state, afterEstop, at: performance.timeOrigin + performance.now() });
  };
  const beat = () => {
    const sentFor = presses;
    fetch(`/api/v1/sessions/${sessionId}/heartbeat`, {
      method: "POST", credentials: "same-origin",
      headers: { "X-CSRF-Token": csrf || "", ...(pageId ? { "X-Console-Page": pageId } : {}) },
    }).then((r) => (r.ok ? r.json().then((body) => body.state, () => null) : Promise.resolve(null))
      .then((state) => answered(r.ok, r.status, state, sentFor > 0 && sentFor === presses)),
    () => answered(false, 0, null, false));
  };
  kick = beat;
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
