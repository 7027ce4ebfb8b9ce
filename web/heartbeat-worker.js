// The live page's heartbeat, on its own thread: the 3D view's WebGL (same-origin iframe,
// same main thread) can hold the page's main thread for long stretches on a software
// renderer, and a late heartbeat stops the leg. A worker's timer does not wait for it.
// Closing the tab ends the worker, so the heartbeat stops and the leg is made safe.
let timer = null;

onmessage = (ev) => {
  const { sessionId, csrf, periodMs, stop } = ev.data;
  clearInterval(timer);
  if (stop) return;
  const beat = () => {
    fetch(`/api/v1/sessions/${sessionId}/heartbeat`, {
      method: "POST", credentials: "same-origin", headers: { "X-CSRF-Token": csrf || "" },
    }).then((r) => postMessage({ ok: r.ok, status: r.status }), () => postMessage({ ok: false, status: 0 }));
  };
  beat();
  timer = setInterval(beat, periodMs);
};
