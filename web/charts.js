// Charts with uPlot (from npm at install time): live, replay (with compare) and progress.
import uPlot from "/node_modules/uplot/dist/uPlot.esm.js";
import { h } from "./dom.js";

// Colours with at least 3:1 contrast on white (WCAG 2.1 non-text contrast).
const ACTUAL = "#1f4fa3";
const DESIRED = "#1a7f37";
const TORQUE = "#b3541e";
const OTHER = "#7a3fa0";
const WINDOW_S = 10;
const MAX_POINTS = 3000;

// Paint statistics for the tests and `exoconsole bench live` (read-only for the page).
export const stats = { paints: 0, samples: 0, lastSampleWall: null, lastPaintAt: null, latencies: [] };
window.exoStats = stats;
window.exoCharts = [];

function size(el) {
  const w = Math.max(280, Math.floor((el.clientWidth || 560) - 8));
  return { width: w, height: 150 };
}

function makePlot(container, title, series, data) {
  const plot = new uPlot({
    title, ...size(container),
    scales: { x: { time: false } },
    axes: [{ label: "t [s]" }, { label: series[0].unit || "" }],
    series: [{ label: "t [s]" }, ...series.map((s) => ({ label: s.label, stroke: s.stroke, width: 1.5, dash: s.dash }))],
    legend: { live: false },
  }, data, container);
  window.exoCharts.push(plot);
  return plot;
}

/** Desired vs actual angle, tracking error and torque per joint, fed by the live socket. */
export class LiveCharts {
  constructor(joints) {
    this.joints = joints;
    this.element = h("div", { class: "charts", id: "live-charts" });
    this.t = [];
    this.q = joints.map(() => []);
    this.qr = joints.map(() => []);
    this.err = joints.map(() => []);
    this.tau = joints.map(() => []);
    this.plots = [];
    this.dirty = false;
  }

  mount() {
    window.exoCharts = [];
    this.joints.forEach((j, i) => {
      const box = h("figure", { class: "chart", "aria-label": `${j}: desired and measured angle` });
      this.element.append(box);
      this.plots.push(["angle", i, makePlot(box, `${j} angle`, [
        { label: "measured [°]", stroke: ACTUAL, unit: "°" }, { label: "desired [°]", stroke: DESIRED, dash: [6, 4] }], [[], [], []])]);
      const box2 = h("figure", { class: "chart", "aria-label": `${j}: tracking error and torque` });
      this.element.append(box2);
      this.plots.push(["torque", i, makePlot(box2, `${j} error and torque`, [
        { label: "error [°]", stroke: OTHER, unit: "° / N·m" }, { label: "torque [N·m]", stroke: TORQUE }], [[], [], []])]);
    });
    const frame = () => {
      if (this.dirty) this.paint();
      this.raf = requestAnimationFrame(frame);
    };
    this.raf = requestAnimationFrame(frame);
  }

  push(msg) {
    for (let k = 0; k < msg.t.length; k++) {
      this.t.push(msg.t[k]);
      this.joints.forEach((_, i) => {
        const q = msg.q_deg[k][i];
        const qr = msg.q_ref_deg[k][i];
        this.q[i].push(q); this.qr[i].push(qr); this.err[i].push(qr - q);
        this.tau[i].push(msg.tau[k][i]);
      });
    }
    const t1 = this.t.at(-1);
    let cut = 0;
    while (cut < this.t.length && (this.t[cut] < t1 - WINDOW_S || this.t.length - cut > MAX_POINTS)) cut++;
    if (cut) {
      this.t.splice(0, cut);
      for (const arr of [this.q, this.qr, this.err, this.tau]) arr.forEach((a) => a.splice(0, cut));
    }
    stats.samples += msg.t.length;
    stats.lastSampleWall = msg.wall ? msg.wall.at(-1) : null;
    stats.lastReceivedAt = performance.now();
    this.dirty = true;
  }

  paint() {
    for (const [kind, i, plot] of this.plots) {
      plot.setData(kind === "angle" ? [this.t, this.q[i], this.qr[i]] : [this.t, this.err[i], this.tau[i]]);
    }
    this.dirty = false;
    stats.paints += 1;
    stats.lastPaintAt = performance.now();
    if (stats.lastReceivedAt) stats.latencies.push(stats.lastPaintAt - stats.lastReceivedAt);
    if (stats.latencies.length > 1000) stats.latencies.splice(0, 500);
  }
}

function columns(legData, key, i) {
  const rows = legData[key];
  if (!rows) return [];
  return Array.isArray(rows[0]) ? rows.map((r) => r[i]) : (rows[i] || []);
}

/** Replay charts of one session's recording, a cursor at the scrubber, an optional overlay. */
export function replayCharts(joints, leg) {
  const element = h("div", { class: "charts", id: "replay-charts" });
  const plots = [];
  let other = null;
  const dataFor = (i) => {
    const d = [leg.t, columns(leg, "q_deg", i), columns(leg, "q_ref_deg", i)];
    if (other) {
      // Overlay: the other session resampled onto this one's time axis (nearest sample).
      const ot = other.t;
      const oq = columns(other, "q_deg", i);
      let k = 0;
      d.push(leg.t.map((tt) => { while (k < ot.length - 1 && ot[k + 1] <= tt) k++; return tt <= ot.at(-1) ? oq[k] : null; }));
    } else d.push(leg.t.map(() => null));
    return d;
  };
  return {
    element,
    mount() {
      window.exoCharts = [];
      joints.forEach((j, i) => {
        const box = h("figure", { class: "chart", "aria-label": `${j} angle over the session` });
        element.append(box);
        plots.push(makePlot(box, `${j} angle`, [
          { label: "measured [°]", stroke: ACTUAL, unit: "°" }, { label: "desired [°]", stroke: DESIRED, dash: [6, 4] },
          { label: "compared session [°]", stroke: OTHER }], dataFor(i)));
      });
    },
    cursor(t) {
      for (const p of plots) {
        const left = p.valToPos(t, "x");
        p.setCursor({ left, top: 10 });
      }
    },
    compare(otherLeg) {
      other = otherLeg;
      plots.forEach((p, i) => p.setData(dataFor(i)));
    },
  };
}

/** Progress across sessions: tracking error and ROM reached per session. */
export function progressChart(progress) {
  const items = progress.sessions || [];
  if (!items.length) return null;
  const box = h("figure", { class: "chart", "aria-label": "Tracking error and session length across sessions" });
  const x = items.map((_, i) => i + 1);
  const mean = (s, key) => {
    const v = Object.values(s.joints || {}).map((j) => j[key]).filter((y) => y !== null && y !== undefined);
    return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
  };
  const rms = items.map((s) => mean(s, "tracking_rmse_deg"));
  const minutes = items.map((s) => (s.duration_s ? s.duration_s / 60 : null));
  const pain = items.map((s) => s.pain_score ?? null);
  queueMicrotask(() => new uPlot({
    title: `${items.length} sessions: tracking error, length and pain`, width: 560, height: 200,
    scales: { x: { time: false } },
    axes: [{ label: "session" }, { label: "° / min / 0–10" }],
    series: [{ label: "session" },
      { label: "tracking RMS [°]", stroke: ACTUAL, width: 2 },
      { label: "length [min]", stroke: DESIRED, width: 2 },
      { label: "pain (0–10)", stroke: TORQUE, width: 2 }],
  }, [x, rms, minutes, pain], box));
  return box;
}
