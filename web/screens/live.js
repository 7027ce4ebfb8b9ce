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
import {
  alarmEntry, chartLegs, decayedWorst, furthestProgress, jointNames, latenessText, liveMessageEntry, progressText, relayedText,
  sessionName, sessionOrigin, sessionStamp, stopStateWords,
} from "../format.js";
import { PAGE_ID, estopHeartbeat, heartbeatSession, keptByThisTab, startHeartbeat, stopHeartbeat } from "../heartbeat.js";
import { show, title } from "../components/page.js";
import { claimControl, releaseControl, watchingBanner } from "../components/live-control.js";
import { recoveryPanel } from "../components/live-recovery.js";
import { adjustPanel } from "../components/adjust-panel.js";
import { adjustedText, insertEntry, liveTimeLeft, progressShown } from "../adjust-text.js";
import { sessionNumbersOf } from "../components/session-number.js";
import { doseCountText } from "../components/report-text.js";

// [ms] the charts wait at most after an E-STOP press for the loop's confirmation.
const ESTOP_CHART_HOLD_MS = 1000;
const ESTOP_TEXT = {
  ready: "E-STOP (Esc)", sent: "E-STOP sent", stopped: "Stopped",
  // The stop's state words (format.js stopStateWords, which the stop panel reads too).
  held: stopStateWords({ leg: 1 }, { leg: true }).button,
  releasing: stopStateWords({ leg: 2 }, { leg: true }).button,
  off: stopStateWords({ leg: 3 }, { leg: false }).button,
};
// States in which a stop is latched: the newest alarm in the head stands while in one.
const LATCHED = ["faulted", "estopped"];
// States in which the loop drives the leg: leaving the page then stops it by heartbeat.
const MOVING = ["lead_in", "running", "paused", "lead_out"];
const NOT_MOVING = ["idle", "faulted", "estopped"];
// Another page took control: the banner's words (no database id; the server's message is
// for scripts).
const TAKEN_OVER = "Another page took control of this session. This page now only watches; take over to control it here.";

export async function render(root, { id }) {
  const s = await get(`/sessions/${id}`);
  // Who and which session, as the therapist names them: the patient's code and the
  // session's number among the patient's sessions.
  const [patient, numbers] = await Promise.all([get(`/patients/${s.patient_id}`).catch(() => null), sessionNumbersOf(s.patient_id)]);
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
  const patientCode = h("output", { id: "live-patient" }, patient ? patient.code : "—");
  const commandError = h("p", { id: "command-error", class: "error", role: "alert", hidden: true });
  // The newest alarm also stays in view in the page's head, beside E-STOP and the state.
  const latestAlarm = h("p", { id: "latest-alarm", class: "latest-alarm", "aria-hidden": "true" }, "");
  // The alarm list's entries ({ t, body, error }, oldest by session time first: the history
  // heard after a live line goes before it; insertEntry), each stamped with its
  // session time as the report counts it: from the Start (``origin``, the loop time of
  // the first state out of idle, which the server recorded), not when this page heard of
  // it. Stamped again once the Start is known.
  const entries = [];
  let origin = null;
  // The head's line: the newest alarm while it stands; once the state has moved on (an
  // acknowledgement, a start again, the end) it says it was cleared. Plain events show
  // only until an alarm.
  let latest = null;
  let latestCleared = false;
  const showLatest = () => {
    if (!latest) { latestAlarm.textContent = ""; latestAlarm.className = "latest-alarm"; return; }
    const text = `${sessionStamp(latest.t, origin)}${latest.body}`;
    latestAlarm.textContent = latest.error && latestCleared ? `Last alarm: ${text} (cleared)` : text;
    latestAlarm.className = `latest-alarm${latest.error ? (latestCleared ? " cleared" : " error") : ""}`;
  };
  const item = (x) => h("li", x.error ? { class: "error" } : {}, `${sessionStamp(x.t, origin)}${x.body}`);
  const stampAll = () => {
    alarms.replaceChildren(...entries.map(item).reverse());
    showLatest();
  };
  // The head's line is the newest by time: an older line (the history, heard after the
  // live socket's) goes into its place in the list and leaves the head as it is.
  const addEntry = (entry) => {
    const at = insertEntry(entries, entry);
    if (at < 0) return;
    if (at < entries.length - 1) { stampAll(); return; }
    alarms.prepend(item(entries[at]));
    if (entry.error || !latest || !latest.error || latestCleared) {
      latest = entries[at];
      latestCleared = false;
    }
    showLatest();
  };
  const alarm = (text, error = true) => addEntry({ t: null, body: text, error });
  // The live state's move out of idle gives an estimate (the time of the view that showed
  // it, up to a drain later than the Start); the recorded Start event, the report's own
  // origin, replaces it once it is read, so both say the same time for the same event.
  let originRecorded = false;
  const knowOrigin = (t, recorded = false) => {
    if (t === null || t === undefined || originRecorded) return;
    if (origin !== null && !recorded) return;
    origin = t;
    originRecorded = recorded;
    stampAll();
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
      // Another page has control: said in the page's own words (the server's names the
      // session by its database id).
      if (err instanceof ApiError && err.status === 409 && /controlled from another page/.test(err.message)) {
        commandError.textContent = `${command} not sent. ${TAKEN_OVER}`;
        takenOver();
        return;
      }
      commandError.textContent = err instanceof ApiError ? err.message : `${command}: ${err.message}`;
    }
  };
  // E-STOP answers on the button itself: "E-STOP sent" from the press's own handler (so the
  // next frame paints it, however busy the page is with samples), then what the loop
  // confirms. The state line and the charts wait their turn on this thread; the button
  // does not wait for them.
  const estop = h("button", { type: "button", class: "estop", id: "estop", "aria-keyshortcuts": "Escape", "data-estop": "ready" },
    ESTOP_TEXT.ready);
  // Per leg, the newest stop phase and torque the loop reported (its samples, or the
  // snapshot when that is newer): the one source of what the stop does with the leg, for
  // the button and the stop panel alike. { t, phase, on } (undefined until known; a session
  // whose loop has exited has the torque off).
  const legStop = Object.fromEntries(chartLegs(s).map((leg) => [leg, s.live
    ? (s.live.stop_phase && leg in s.live.stop_phase ? { t: s.live.t ?? -Infinity, phase: s.live.stop_phase[leg], on: s.live.torque_on[leg] } : undefined)
    : { t: Infinity, phase: 3, on: false }]));
  const noteStop = (leg, t, phase, on) => {
    const known = legStop[leg];
    if (known && known.t > t) return false;
    const changed = !known || known.phase !== phase || known.on !== on;
    legStop[leg] = { t, phase, on };
    return changed;
  };
  const stopWords = () => {
    const legs = Object.values(legStop);
    if (legs.includes(undefined)) return null;
    return stopStateWords(Object.fromEntries(Object.entries(legStop).map(([leg, x]) => [leg, x.phase])),
      Object.fromEntries(Object.entries(legStop).map(([leg, x]) => [leg, x.on])));
  };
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
    // Confirmed (or back to ready): the charts paint again (see pressEstop).
    if (phase !== "sent") charts.hold(0);
    if (st.estopPressedAt !== null && st.estopPressedAt !== undefined && (phase === "sent" || phase === "held" || phase === "off")) {
      const key = phase === "sent" ? "estopSentFrameMs" : "estopConfirmedFrameMs";
      // The time the frame that paints it runs its scripts (its own time stamp can be older:
      // the frame's begin, queued behind a busy thread).
      if (st[key] === null) requestAnimationFrame(() => { if (st[key] === null) st[key] = performance.now() - st.estopPressedAt; });
    }
  };
  // What the loop does with the leg once it has confirmed the stop: a category-1 stop holds
  // the leg (then releases it and turns the torque off); a category-0 stop, or a leg that was
  // not driven, has its torque off at once. Said from the samples' own stop phase and torque
  // (stopStateWords: the stop panel says the same words).
  const confirmedEstop = () => {
    const words = stopWords();
    return words ? words.key : "stopped";
  };
  const recovery = recoveryPanel();
  // The routine's settings, changed from the next cycle on (controlling page only).
  const adjust = adjustPanel(id);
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
    adjust.update({ ...view, settings: blocked || relayed ? null : view.settings });
  };
  // The progress shown (progressShown): the newest by loop time, of the routine as last
  // adjusted (``routineS``, from the ``adjusted`` message), counted from the latest start
  // (``startedAt``, its loop time), frozen while paused or stopped.
  let shown = s.live && s.live.progress ? { ...s.live.progress, at: s.live.t ?? null } : null;
  let routineS = null;
  let startedAt = null;
  // The furthest progress of the current start: what the end says the routine reached
  // (a progress reset by the loop's exit would read "cycle 1 of n").
  let reached = shown;
  // An ended session loaded afresh: its dose as the report counts it.
  let endedDose = null;
  // ``doc``: a message's progress document, ``at`` its loop time.
  const showProgress = (doc, at = null) => {
    if (doc && !view.ended) {
      shown = progressShown(shown, { ...doc, at }, { routineS, since: startedAt, frozen: view.state === "paused" || LATCHED.includes(view.state) });
      view.progress = shown;
      reached = furthestProgress(reached, shown);
    }
    // Once ended, no time is left: what was done is said instead.
    timeLeft.textContent = liveTimeLeft(shown, view.state, view.ended);
    if (view.ended && !reached && endedDose) {
      progress.textContent = `${doseCountText(endedDose)} done`;
      return;
    }
    progress.textContent = progressText(view.ended ? reached : shown, view.state, view.ended, view.endStatus).count;
  };
  const redraw = () => {
    const words = stopWords();
    recovery.update({ ...view, origin, legNow: words ? words.panel : null });
    showControls();
    showProgress();
  };
  let shownState = null;
  const setState = (value) => {
    if (shownState !== null && value !== shownState) {
      // Out of idle: the Start, whose loop time the session's time counts from.
      if (shownState === "idle" && value !== "idle") knowOrigin(view.t);
      // A start again counts the routine from its beginning, with its latest settings.
      if (["idle", ...LATCHED].includes(shownState) && MOVING.includes(value)) {
        reached = null; routineS = null; startedAt = view.t ?? null;
      }
      addEntry(alarmEntry({ kind: "state", t: view.t, detail: { state: value } }));
      // The stop is over (acknowledged, started again): its alarm no longer stands.
      if (!LATCHED.includes(value) && latest && latest.error) { latestCleared = true; showLatest(); }
    }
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
    st.estopAnsweredMs = null; st.estopAnswerSeenMs = null;
    // Until the loop confirms the stop (a second at most) the charts do not repaint: a
    // repaint holds this thread for tens of ms on a machine without a GPU, and the
    // confirmation waits behind it. The samples keep coming in.
    charts.hold(ESTOP_CHART_HOLD_MS);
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
    h("dl", { class: "facts status-line" }, h("dt", {}, "Patient"), h("dd", {}, patientCode),
      h("dt", {}, "State"), h("dd", {}, state), h("dt", {}, "Progress"), h("dd", {}, progress),
      h("dt", {}, "Time left"), h("dd", {}, timeLeft), h("dt", {}, "Loop timing"), h("dd", {}, health)),
    latestAlarm);
  const name = sessionName(numbers.get(s.id));
  show(root, head, banner.element, relayedNote, commandError,
    title(`${patient ? `${patient.code} · ` : ""}${name} · ${s.routine} · ${s.legs_run}`),
    s.bilateral_note ? h("p", { class: "hint" }, s.bilateral_note) : null,
    recovery.element, adjust.element,
    h("div", { class: "live-grid" }, h("div", { class: "view" }, view3d), charts.element),
    h("section", { class: "card", "aria-labelledby": "alarms-h" }, h("h2", { id: "alarms-h" }, "Alarms and events"), alarms));
  charts.mount();
  const ws = new WebSocket(liveSocketUrl(id));
  // The heartbeat's answers after a press confirm the stop on the button as soon as the
  // loop has it (the state line waits for the live socket, behind its queued samples).
  // When the answer reached the worker and this thread are kept for `exoconsole bench live`.
  const loopState = (value, at) => {
    const st = window.exoStats;
    if (value === "estopped" && st.estopPressedAt !== null && st.estopAnsweredMs === null) {
      st.estopAnsweredMs = at - (performance.timeOrigin + st.estopPressedAt);
      st.estopAnswerSeenMs = performance.now() - st.estopPressedAt;
    }
    if (value === "estopped" && estop.dataset.estop === "sent") showEstop(confirmedEstop());
  };
  // Said in the page's own words: the server's reason is for scripts (it names the
  // session by its database id, which the page calls "Session n").
  const takenOver = () => {
    controlling = false;
    banner.show(TAKEN_OVER);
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
  Object.assign(window.exoStats, { estopPressedAt: null, estopShownAfterMs: null, estopSentFrameMs: null, estopConfirmedFrameMs: null, estopAnsweredMs: null, estopAnswerSeenMs: null });
  setState(state.textContent);
  redraw();
  // The session's whole alarm history, each line stamped with its own session time (the
  // live socket adds what happens from now on).
  const history = (events) => {
    for (const e of events) addEntry(alarmEntry(e, reloaded && e.kind === "fault" && (e.detail || {}).fault === "heartbeat"));
    knowOrigin(sessionOrigin(events), true);
    // A stop in the history that is over by now: said as cleared.
    if (!LATCHED.includes(view.state) && latest && latest.error) { latestCleared = true; showLatest(); }
    redraw();
  };
  get(`/sessions/${id}/events`).then(history).catch((err) => alarm(`alarm history: ${err.message}`));
  // The Start's own event can still be on its way to the database when the page loads
  // (the new-session screen starts the session before this page asks): asked again.
  let originTries = 0;
  const originTimer = setInterval(() => {
    if (originRecorded || view.ended || ++originTries > 10) { clearInterval(originTimer); return; }
    if (view.state === "idle") return;
    get(`/sessions/${id}/events`).then((events) => { knowOrigin(sessionOrigin(events), true); redraw(); }).catch(() => {});
  }, 1000);
  if (view.ended) get(`/sessions/${id}/report`).then((r) => { endedDose = r.dose; showProgress(); }).catch(() => {});
  let worstLate = 0;
  ws.addEventListener("message", (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "samples") {
      charts.push(msg);
      worstLate = decayedWorst(worstLate, Math.max(...msg.lateness));
      const timing = latenessText(worstLate);
      health.textContent = timing.text;
      health.className = timing.className;
      showProgress(msg.progress, msg.t.length ? msg.t[msg.t.length - 1] : null);
      // The newest sample's stop phase and torque: the button and the panel both follow it.
      const k = msg.t.length - 1;
      if (k >= 0 && msg.stop_phase && msg.torque_on && noteStop(msg.leg, msg.t[k], msg.stop_phase[k], Boolean(msg.torque_on[k]))) {
        if (shownState === "estopped") showEstop(confirmedEstop());
        if (LATCHED.includes(view.state)) recovery.update({ ...view, origin, legNow: (stopWords() || {}).panel || null });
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
      for (const leg of Object.keys(msg.stop_phase || {})) {
        if (leg in legStop) noteStop(leg, msg.t ?? -Infinity, msg.stop_phase[leg], Boolean((msg.torque_on || {})[leg]));
      }
      setState(msg.state);
      showProgress(msg.progress, msg.t ?? null);
      if (beatWhenStopped && controlling && !MOVING.includes(msg.state)) beat();
      if (!controlling && !relayed && !view.ended && msg.controlled === false) banner.show("No page sends its heartbeat now: take over to control it here.");
      redraw();
    }
    // The loop has exited: nothing is left to keep alive, and the leg's torque is off.
    if (msg.type === "end") {
      stopHeartbeat();
      Object.assign(view, { ended: true, endStatus: msg.status });
      for (const leg of Object.keys(legStop)) legStop[leg] = { t: Infinity, phase: 3, on: false };
      if (estop.dataset.estop !== "ready") showEstop("off");
      if (latest && latest.error) latestCleared = true;
      showLatest();
      banner.hide();
      redraw();
    }
    if (msg.type === "adjusted") {
      adjust.adjusted(msg);
      // The routine as adjusted: its time left from now on.
      if (typeof msg.routine_s === "number") routineS = msg.routine_s;
      showProgress(msg.progress, msg.t ?? null);
      addEntry({ t: msg.t ?? null, body: adjustedText(msg), error: false });
      return;
    }
    // A refused change was undone by the server: its routine is the one before it.
    if (msg.type === "refused" && msg.command === "adjust") routineS = null;
    // Any other event the socket says, in words too.
    const entry = msg.type === "event" ? alarmEntry({ kind: msg.kind, t: msg.t ?? null, detail: msg.detail }) : liveMessageEntry(msg);
    if (entry) addEntry(entry);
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
    clearInterval(originTimer);
    document.removeEventListener("keydown", onKey);
    window.removeEventListener("beforeunload", onBeforeUnload);
    window.removeEventListener("pagehide", onPageHide);
    if (controlling) releaseControl(id);
    charts.stop();
    stopHeartbeat();
    ws.close();
  };
}
