// A running session (#/sessions/<id>/live): E-STOP (also the Escape key), the controls,
// what stopped it and the way back, the routine's progress, the 3D view, the live charts,
// the loop's timing and the alarms. Its cleanup stops the heartbeat (so the leg is made
// safe), the live socket, the charts' timer and the key.
//
// One page controls a session (live-control.js): it sends the heartbeat and the commands;
// another page on the same session watches, without the controls, until taken over.
import { ApiError, get, liveSocketUrl, post } from "../api.js";
import { LiveCharts } from "../charts.js";
import { h } from "../dom.js";
import { alarmLine, chartLegs, decayedWorst, jointNames, latenessText, liveMessageLine, progressText, relayedText } from "../format.js";
import { PAGE_ID, estopHeartbeat, heartbeatSession, keptByThisTab, startHeartbeat, stopHeartbeat } from "../heartbeat.js";
import { show, title } from "../components/page.js";
import { claimControl, releaseControl, watchingBanner } from "../components/live-control.js";
import { recoveryPanel } from "../components/live-recovery.js";

const ESTOP_TEXT = {
  ready: "E-STOP (Esc)", sent: "E-STOP sent", stopped: "Stopped",
  held: "Stopped — holding the leg", off: "Stopped — torque off",
};
// States in which the loop drives the leg: leaving the page then stops it by heartbeat.
const MOVING = ["lead_in", "running", "paused", "lead_out"];
const NOT_MOVING = ["idle", "faulted", "estopped"];

export async function render(root, { id }) {
  const s = await get(`/sessions/${id}`);
  const joints = jointNames(s);
  // A page of this tab kept this session running, and this one is a fresh load (not the hop
  // from the new-session screen, which beats already): the tab was reloaded.
  const reloaded = keptByThisTab(id) && heartbeatSession() !== id;
  // What the page knows of the session: the server's snapshot (GET, then the live socket's
  // state messages), and whether its loop has ended.
  const view = { ...(s.live || { state: s.status }), ended: !s.live, endStatus: s.status, reloaded };
  const state = h("output", { id: "state", class: `state ${view.state}`, "aria-live": "assertive" }, view.state);
  const progress = h("output", { id: "progress" }, "—");
  const timeLeft = h("output", { id: "time-left" }, "—");
  const health = h("output", { id: "loop-health" }, "—");
  const alarms = h("ul", { id: "alarms", "aria-live": "assertive" });
  const commandError = h("p", { id: "command-error", class: "error", role: "alert", hidden: true });
  // The newest alarm also stays in view in the page's head, beside E-STOP and the state.
  const latestAlarm = h("p", { id: "latest-alarm", class: "latest-alarm", "aria-hidden": "true" }, "");
  const alarm = (text, error = true) => {
    alarms.prepend(h("li", error ? { class: "error" } : {}, text));
    // An alarm stays in the head until a newer alarm; plain events show only until then.
    if (error || !latestAlarm.classList.contains("error")) {
      latestAlarm.textContent = text;
      latestAlarm.classList.toggle("error", error);
    }
  };
  // Whether this page controls the session: null while it asks the server (then its
  // controls are shown, disabled), true, or false (it watches).
  let controlling = null;
  // The station that runs this session when it is another one (its live socket is relayed
  // from there to watch; its controls and E-STOP are on that station): null otherwise.
  let relayed = null;
  const send = async (command) => {
    commandError.hidden = true;
    try {
      // The state shown comes from the live socket only: a command's reply carries the
      // state at the moment it was sent, which can arrive after the socket's newer one.
      await post(`/sessions/${id}/commands`, { command, page_id: PAGE_ID });
    } catch (err) {
      // A refusal by the loop also comes on the live socket, as an alarm line; this says
      // it beside the controls, where the press was.
      commandError.hidden = false;
      commandError.textContent = err instanceof ApiError ? err.message : `${command}: ${err.message}`;
    }
  };
  // E-STOP answers on the button itself: "E-STOP sent" from the press's own handler (so the
  // next frame paints it, however busy the page is with samples), then what the loop
  // confirms. The state line and the charts wait their turn on this thread; the button
  // does not wait for them.
  const estop = h("button", { type: "button", class: "estop", id: "estop", "aria-keyshortcuts": "Escape", "data-estop": "ready" },
    ESTOP_TEXT.ready);
  // Per leg, whether its newest sample had the torque off (undefined until one arrives; a
  // session whose loop has exited has it off).
  const torqueOff = Object.fromEntries(chartLegs(s).map((leg) => [leg, s.live ? undefined : true]));
  const start = h("button", { type: "button", id: "start", class: "primary" }, "Start");
  const pause = h("button", { type: "button", id: "pause" }, "Pause");
  const resume = h("button", { type: "button", id: "resume" }, "Resume");
  const acknowledge = h("button", { type: "button", id: "acknowledge" }, "Acknowledge");
  const stop = h("button", { type: "button", id: "stop" }, "Stop");
  const showEstop = (phase) => {
    if (estop.dataset.estop === phase) return;
    estop.dataset.estop = phase;
    estop.textContent = ESTOP_TEXT[phase];
    const st = window.exoStats;
    if (st.estopPressedAt !== null && st.estopPressedAt !== undefined && (phase === "sent" || phase === "held" || phase === "off")) {
      const key = phase === "sent" ? "estopSentFrameMs" : "estopConfirmedFrameMs";
      // The time the frame that paints it runs its scripts (its own time stamp can be older:
      // the frame's begin, queued behind a busy thread).
      if (st[key] === null) requestAnimationFrame(() => { if (st[key] === null) st[key] = performance.now() - st.estopPressedAt; });
    }
  };
  // What the loop does with the leg once it has confirmed the stop: a category-1 stop holds
  // the leg (then releases it and turns the torque off); a category-0 stop, or a leg that was
  // not driven, has its torque off at once. Said from the samples' own torque.
  const confirmedEstop = () => {
    const legs = Object.values(torqueOff);
    if (legs.includes(undefined)) return "stopped";
    return legs.every(Boolean) ? "off" : "held";
  };
  const recovery = recoveryPanel();
  const controlButtons = [start, pause, resume, acknowledge, stop];
  // Each button acts, or is disabled with the reason in its title: the loop's own reason
  // for a refusal now (the snapshot's ``refusals``), the session's end, or another page's
  // control.
  const able = (button, why) => {
    button.disabled = Boolean(why);
    if (why) button.title = why; else button.removeAttribute("title");
  };
  let stoppedOnce = Boolean(s.live && s.live.fault_t !== null && s.live.fault_t !== undefined);
  const showControls = () => {
    const refusals = view.refusals || {};
    const gone = view.ended ? "the session has ended" : "";
    const watching = !view.ended && controlling === false ? "another page controls this session: take over to control it here" : "";
    const asking = !view.ended && controlling === null ? "asking the server whether this page controls the session" : "";
    const blocked = gone || watching || asking;
    start.textContent = stoppedOnce && NOT_MOVING.includes(view.state) ? "Start again" : "Start";
    able(start, blocked || refusals.start);
    able(pause, blocked || refusals.pause);
    able(resume, blocked || refusals.resume);
    able(acknowledge, blocked || refusals.acknowledge);
    // Stop brings a moving leg to rest; on a session that no longer moves it ends it.
    const ends = NOT_MOVING.includes(view.state);
    stop.textContent = ends ? "End session" : "Stop";
    able(stop, blocked || (view.state === "lead_out" ? "already ramping down to rest" : ""));
    for (const b of controlButtons) b.hidden = Boolean(watching || relayed);
    estop.hidden = Boolean(relayed);
  };
  const showProgress = (doc) => {
    if (doc) view.progress = doc;
    const words = progressText(view.progress, view.state, view.ended);
    progress.textContent = words.count;
    timeLeft.textContent = words.left;
  };
  const redraw = () => {
    recovery.update(view);
    showControls();
    showProgress();
  };
  let shownState = null;
  const setState = (value) => {
    if (shownState !== null && value !== shownState) alarm(alarmLine({ kind: "state", t: view.t, detail: { state: value } }).text, false);
    if (value !== "idle" && NOT_MOVING.includes(value)) stoppedOnce = true;
    shownState = value;
    state.textContent = value; state.className = `state ${value}`;
    if (value === "estopped") showEstop(confirmedEstop());
    else if (estop.dataset.estop !== "sent") showEstop("ready");
    const st = window.exoStats;
    if (value === "estopped" && st.estopPressedAt && st.estopShownAfterMs === null) {
      st.estopShownAfterMs = performance.now() - st.estopPressedAt;
    }
  };
  // The press: the stop is posted first, then sent over the heartbeat worker's socket, then
  // the button says so; nothing else. When it was pressed (the input event's own time) and
  // how long the page took to show it are for the tests and `exoconsole bench live`. Any
  // page may press it, a watching one too.
  const pressEstop = (ev) => {
    post(`/sessions/${id}/estop`).catch((err) => alarm(`estop: ${err.message}`));
    estopHeartbeat(id);
    const st = window.exoStats;
    st.estopPressedAt = ev.timeStamp;
    st.estopShownAfterMs = null; st.estopSentFrameMs = null; st.estopConfirmedFrameMs = null;
    showEstop("sent");
  };
  start.addEventListener("click", () => send("start"));
  estop.addEventListener("click", (ev) => pressEstop(ev));
  pause.addEventListener("click", () => send("pause"));
  resume.addEventListener("click", () => send("resume"));
  acknowledge.addEventListener("click", () => send("acknowledge"));
  stop.addEventListener("click", () => send("stop"));
  // Esc anywhere, and Space on the focused button, press it on the key's way down (the
  // button's own Space would click on the way up); Enter on it clicks at once.
  const onKey = (ev) => {
    if (ev.key !== "Escape" && !(ev.key === " " && ev.target === estop)) return;
    ev.preventDefault();
    if (!ev.repeat) pressEstop(ev);
  };
  document.addEventListener("keydown", onKey);
  // Leaving the page of a session that moves stops it (no heartbeat): the browser asks
  // first. Going, the page lets go of its control, so that its reload takes it back at once.
  const onBeforeUnload = (ev) => {
    if (!controlling || view.ended || !MOVING.includes(view.state)) return;
    ev.preventDefault();
    ev.returnValue = "";
  };
  const onPageHide = () => { if (controlling) releaseControl(id); };
  window.addEventListener("beforeunload", onBeforeUnload);
  window.addEventListener("pagehide", onPageHide);
  const banner = watchingBanner(() => takeControl(true));
  const relayedNote = h("p", { id: "relayed", class: "watching", role: "status", hidden: true });
  const controls = h("div", { class: "controls", role: "toolbar", "aria-label": "Session controls" }, estop, ...controlButtons,
    h("a", { class: "button", href: `#/sessions/${id}` }, "Summary"));
  const view3d = h("iframe", { id: "view3d", title: "3D view: measured leg (solid) and desired pose (ghost)", src: `/viewer/live-${id}/` });
  const charts = new LiveCharts(joints, chartLegs(s));
  // E-STOP, the controls, the state, the progress and the newest alarm stay in view (a
  // sticky head) however far the page scrolls, on a tablet too.
  const head = h("div", { class: "live-head" }, controls,
    h("dl", { class: "facts status-line" }, h("dt", {}, "State"), h("dd", {}, state), h("dt", {}, "Progress"), h("dd", {}, progress),
      h("dt", {}, "Time left"), h("dd", {}, timeLeft), h("dt", {}, "Loop timing"), h("dd", {}, health)),
    latestAlarm);
  show(root, head, banner.element, relayedNote, commandError, title(`Session ${id} · ${s.routine} · ${s.legs_run}`),
    s.bilateral_note ? h("p", { class: "hint" }, s.bilateral_note) : null,
    recovery.element,
    h("div", { class: "live-grid" }, h("div", { class: "view" }, view3d), charts.element),
    h("section", { class: "card", "aria-labelledby": "alarms-h" }, h("h2", { id: "alarms-h" }, "Alarms and events"), alarms));
  charts.mount();
  const ws = new WebSocket(liveSocketUrl(id));
  // The heartbeat's answers after a press confirm the stop on the button as soon as the
  // loop has it (the state line waits for the live socket, behind its queued samples).
  const loopState = (value) => { if (value === "estopped" && estop.dataset.estop === "sent") showEstop(confirmedEstop()); };
  const takenOver = (reason) => {
    controlling = false;
    banner.show(`Another page took it over${reason ? ` (${reason})` : ""}. This page sends no heartbeat and has no controls but E-STOP.`);
    showControls();
  };
  // The heartbeat keeps a real-time session running: closing the tab stops the leg safely.
  // It runs on a worker thread over two paths of its own (see heartbeat.js), not on this
  // page's thread, which the 3D view and the charts can hold. A session that no longer runs
  // gets none (every beat would only be answered 409), nor one this page only watches. A
  // reloaded page does not beat for a session still moving: the reload has stopped it (the
  // loop's heartbeat limit), and the page says so; it beats again once it has.
  let beatWhenStopped = false;
  const beat = () => {
    if (reloaded && MOVING.includes(view.state)) { beatWhenStopped = true; return; }
    beatWhenStopped = false;
    startHeartbeat(id, (status) => { health.textContent = `heartbeat failing (HTTP ${status})`; }, loopState, takenOver);
  };
  const takeControl = async (takeOver) => {
    try {
      controlling = await claimControl(id, takeOver);
    } catch (err) {
      controlling = false;
      alarm(`control: ${err.message}`);
    }
    if (controlling) { banner.hide(); beat(); } else {
      stopHeartbeat();
      banner.show(view.controlled === false ? "No page sends its heartbeat now: take over to control it here." : "");
    }
    showControls();
  };
  Object.assign(window.exoStats, { estopPressedAt: null, estopShownAfterMs: null, estopSentFrameMs: null, estopConfirmedFrameMs: null });
  setState(state.textContent);
  redraw();
  // The session's whole alarm history, each line stamped with its own session time (the
  // live socket adds what happens from now on).
  get(`/sessions/${id}/events`).then((events) => {
    for (const e of events) {
      const line = alarmLine(e, reloaded && e.kind === "fault" && (e.detail || {}).fault === "heartbeat");
      alarm(line.text, line.error);
    }
  }).catch((err) => alarm(`alarm history: ${err.message}`));
  let worstLate = 0;
  ws.addEventListener("message", (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "samples") {
      charts.push(msg);
      worstLate = decayedWorst(worstLate, Math.max(...msg.lateness));
      const timing = latenessText(worstLate);
      health.textContent = timing.text;
      health.className = timing.className;
      showProgress(msg.progress);
      // The torque the loop sent is exactly zero once it has turned the torque off.
      const off = msg.tau.at(-1).every((tau) => tau === 0);
      if (torqueOff[msg.leg] !== off) {
        torqueOff[msg.leg] = off;
        if (shownState === "estopped") showEstop(confirmedEstop());
      }
      return;
    }
    if (msg.type === "relayed") {
      relayed = msg;
      Object.assign(view, { ended: false, relayedFrom: msg.station });
      relayedNote.textContent = relayedText(msg);
      relayedNote.hidden = false;
      // No 3D view here (it draws that station's loop): the charts take the page's width.
      view3d.closest(".live-grid").classList.add("without-view");
      view3d.closest(".view").hidden = true;
      charts.fit();
      redraw();
      return;
    }
    if (msg.type === "state") {
      Object.assign(view, msg);
      setState(msg.state);
      if (beatWhenStopped && controlling && !MOVING.includes(msg.state)) beat();
      if (!controlling && !relayed && !view.ended && msg.controlled === false) banner.show("No page sends its heartbeat now: take over to control it here.");
      redraw();
    }
    // The loop has exited: nothing is left to keep alive, and the leg's torque is off.
    if (msg.type === "end") {
      stopHeartbeat();
      Object.assign(view, { ended: true, endStatus: msg.status });
      if (estop.dataset.estop !== "ready") showEstop("off");
      banner.hide();
      redraw();
    }
    const line = liveMessageLine(msg);
    if (line) alarm(line.text, line.error);
  });
  ws.addEventListener("close", (ev) => {
    if (ev.code === 1008) alarm(`live view refused: ${ev.reason}`);
    // 4410: another station runs this session (its loop, its samples): watch it there.
    if (ev.code === 4410) alarm(ev.reason || "this session runs on another station");
  });
  // Control is asked for once the socket's messages have their handler (none is lost
  // while the answer comes); a reloaded page's request may wait for its old self's to lapse.
  if (s.live) takeControl(false);
  else stopHeartbeat();
  return () => {
    document.removeEventListener("keydown", onKey);
    window.removeEventListener("beforeunload", onBeforeUnload);
    window.removeEventListener("pagehide", onPageHide);
    if (controlling) releaseControl(id);
    charts.stop();
    stopHeartbeat();
    ws.close();
  };
}
