// A running session (#/sessions/<id>/live): E-STOP (also the Escape key), the controls,
// the 3D view, the live charts, the loop's timing and the alarms. Its cleanup stops the
// heartbeat (so the leg is made safe), the live socket, the charts' timer and the key.
import { get, liveSocketUrl, post } from "../api.js";
import { LiveCharts } from "../charts.js";
import { h } from "../dom.js";
import { chartLegs, decayedWorst, jointNames, latenessText, liveMessageLine, plannedDuration, timeLeftText } from "../format.js";
import { estopHeartbeat, startHeartbeat, stopHeartbeat } from "../heartbeat.js";
import { show, title } from "../components/page.js";

export async function render(root, { id }) {
  const s = await get(`/sessions/${id}`);
  const joints = jointNames(s);
  const state = h("output", { id: "state", class: `state ${s.status}`, "aria-live": "assertive" }, s.live ? s.live.state : s.status);
  const timeLeft = h("output", { id: "time-left" }, "—");
  const health = h("output", { id: "loop-health" }, "—");
  const alarms = h("ul", { id: "alarms", "aria-live": "assertive" });
  const alarm = (text, error = true) => alarms.prepend(h("li", error ? { class: "error" } : {}, text));
  const send = async (command) => {
    try {
      // The state shown comes from the live socket only: a command's reply carries the
      // state at the moment it was sent, which can arrive after the socket's newer one.
      await post(`/sessions/${id}/${command}`);
    } catch (err) {
      alarm(`${command}: ${err.message}`);
    }
  };
  const estop = h("button", { type: "button", class: "estop", id: "estop", "aria-keyshortcuts": "Escape" }, "E-STOP (Esc)");
  const start = h("button", { type: "button", id: "start", class: "primary" }, "Start");
  const pause = h("button", { type: "button", id: "pause" }, "Pause");
  const resume = h("button", { type: "button", id: "resume" }, "Resume");
  const stop = h("button", { type: "button", id: "stop" }, "Stop");
  const setState = (value) => {
    state.textContent = value; state.className = `state ${value}`;
    start.hidden = value !== "idle";
    const st = window.exoStats;
    if (value === "estopped" && st.estopPressedAt && st.estopShownAfterMs === null) {
      st.estopShownAfterMs = performance.now() - st.estopPressedAt;
    }
  };
  // When E-STOP was pressed and how long the page took to show it (tests, bench live).
  const pressEstop = () => {
    window.exoStats.estopPressedAt = performance.now();
    window.exoStats.estopShownAfterMs = null;
    estopHeartbeat(id);
    send("estop");
  };
  start.addEventListener("click", () => send("start"));
  estop.addEventListener("click", () => pressEstop());
  pause.addEventListener("click", () => send("pause"));
  resume.addEventListener("click", () => send("resume"));
  stop.addEventListener("click", () => send("stop"));
  const onKey = (ev) => { if (ev.key === "Escape") { ev.preventDefault(); pressEstop(); } };
  document.addEventListener("keydown", onKey);
  const controls = h("div", { class: "controls", role: "toolbar", "aria-label": "Session controls" }, estop, start, pause, resume, stop,
    h("a", { class: "button", href: `#/sessions/${id}` }, "Summary"));
  const view = h("iframe", { id: "view3d", title: "3D view: measured leg (solid) and desired pose (ghost)", src: `/viewer/live-${id}/` });
  const charts = new LiveCharts(joints, chartLegs(s));
  show(root, controls, title(`Session ${id} · ${s.routine} · ${s.legs_run}`),
    s.bilateral_note ? h("p", { class: "hint" }, s.bilateral_note) : null,
    h("dl", { class: "facts status-line" }, h("dt", {}, "State"), h("dd", {}, state), h("dt", {}, "Time left"), h("dd", {}, timeLeft),
      h("dt", {}, "Loop timing"), h("dd", {}, health)),
    h("div", { class: "live-grid" }, h("div", { class: "view" }, view), charts.element),
    h("section", { class: "card", "aria-labelledby": "alarms-h" }, h("h2", { id: "alarms-h" }, "Alarms and events"), alarms));
  charts.mount();
  const duration = plannedDuration(s);
  // The heartbeat keeps a real-time session running: closing the tab stops the leg safely.
  // It runs on a worker thread over two paths of its own (see heartbeat.js), not on this
  // page's thread, which the 3D view and the charts can hold.
  const ws = new WebSocket(liveSocketUrl(id));
  startHeartbeat(id, (status) => { health.textContent = `heartbeat failing (HTTP ${status})`; });
  setState(state.textContent);
  let worstLate = 0;
  ws.addEventListener("message", (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "samples") {
      charts.push(msg);
      worstLate = decayedWorst(worstLate, Math.max(...msg.lateness));
      const timing = latenessText(worstLate);
      health.textContent = timing.text;
      health.className = timing.className;
      timeLeft.textContent = timeLeftText(msg.duration ?? duration, msg.t.at(-1));
      return;
    }
    if (msg.type === "state") setState(msg.state);
    const line = liveMessageLine(msg);
    if (line) alarm(line.text, line.error);
  });
  ws.addEventListener("close", (ev) => { if (ev.code === 1008) alarm(`live view refused: ${ev.reason}`); });
  return () => {
    document.removeEventListener("keydown", onKey);
    charts.stop();
    stopHeartbeat();
    ws.close();
  };
}
