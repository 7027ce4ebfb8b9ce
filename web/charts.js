// Charts with uPlot (from npm at install time): live, replay (with compare) and progress.
import uPlot from "/node_modules/uplot/dist/uPlot.esm.js";
import { h } from "./dom.js";
import { alignLegs, appendSamples, chartSize, columns, deg, legBuffer, overlayNearest, progressSeries, romJointsAndLegs, trimBuffer } from "./chart-data.js";

// Colours with at least 3:1 contrast on white (WCAG 2.1 non-text contrast).
const ACTUAL = "#1f4fa3";
const DESIRED = "#1a7f37";
const TORQUE = "#b3541e";
const OTHER = "#7a3fa0";
const WINDOW_S = 10;
const MAX_POINTS = 3000;

// Paint statistics for the tests and `exoconsole bench live` (read-only for the page).
// samplePaint: [the newest painted sample's loop clock (s, CLOCK_MONOTONIC), the paint's
// wall time (ms since the epoch)] per paint, the newest PAINT_LOG.
export const stats = { paints: 0, samples: 0, lastSampleWall: null, lastPaintAt: null, latencies: [], samplePaint: [] };
window.exoStats = stats;
window.exoCharts = [];
const PAINT_LOG = 2000;
// Chart repaints per second at most: a chart read by eye needs no more, and each repaint
// redraws every live chart on the page's main thread (in software without a GPU), which
// the 3D view and the heartbeat's messages share.
const PAINT_HZ = 30;

const size = (el) => chartSize(el.clientWidth);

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

// Per leg: the angle chart's and the error/torque chart's colours (3:1 on white).
const LEG_STYLE = {
  left: { measured: ACTUAL, desired: DESIRED, error: OTHER, torque: TORQUE },
  right: { measured: TORQUE, desired: OTHER, error: ACTUAL, torque: DESIRED },
};

/** Desired vs actual angle, tracking error and torque per joint (both legs of a bilateral
 * session on the same charts), fed by the live socket. */
export class LiveCharts {
  constructor(joints, legs = ["left"]) {
    this.joints = joints;
    this.legs = legs;
    this.element = h("div", { class: "charts", id: "live-charts" });
    this.buf = Object.fromEntries(legs.map((leg) => [leg, legBuffer(joints)]));
    this.plots = [];
    this.dirty = false;
  }

  mount() {
    window.exoCharts = [];
    const both = this.legs.length > 1;
    const name = (leg, what) => (both ? `${leg} ${what}` : what);
    this.joints.forEach((j, i) => {
      const box = h("figure", { class: "chart", "aria-label": `${j}: desired and measured angle${both ? ", both legs" : ""}` });
      this.element.append(box);
      const angle = this.legs.flatMap((leg) => [
        { label: name(leg, "measured [°]"), stroke: LEG_STYLE[leg].measured, unit: "°" },
        { label: name(leg, "desired [°]"), stroke: LEG_STYLE[leg].desired, dash: [6, 4] }]);
      this.plots.push(["angle", i, makePlot(box, `${j} angle`, angle, [[], ...angle.map(() => [])])]);
      const box2 = h("figure", { class: "chart", "aria-label": `${j}: tracking error and torque${both ? ", both legs" : ""}` });
      this.element.append(box2);
      const torque = this.legs.flatMap((leg) => [
        { label: name(leg, "error [°]"), stroke: LEG_STYLE[leg].error, unit: "° / N·m" },
        { label: name(leg, "torque [N·m]"), stroke: LEG_STYLE[leg].torque, dash: both ? [2, 2] : undefined }]);
      this.plots.push(["torque", i, makePlot(box2, `${j} error and torque`, torque, [[], ...torque.map(() => [])])]);
    });
    // On a timer, not requestAnimationFrame: the page's frames wait for the 3D view's
    // (same page, same compositor), which without a GPU renders on the CPU and can take
    // seconds a frame on a busy machine; the charts' data and axes then still follow the
    // session, and show on the next frame.
    this.timer = setInterval(() => { if (this.dirty) this.paint(); }, 1000 / PAINT_HZ);
  }

  stop() {
    clearInterval(this.timer);
  }

  push(msg) {
    const b = this.buf[msg.leg] || this.buf[this.legs[0]];
    appendSamples(b, msg, this.joints.length);
    trimBuffer(b, WINDOW_S, MAX_POINTS);
    stats.samples += msg.t.length;
    stats.lastSampleWall = msg.wall ? msg.wall.at(-1) : null;
    stats.lastReceivedAt = performance.now();
    this.dirty = true;
  }

  /** The legs' buffers cut to the samples every leg has (see chart-data.js alignLegs). */
  aligned() {
    return alignLegs(this.legs.map((leg) => this.buf[leg]));
  }

  paint() {
    const legs = this.aligned();
    this.dirty = false;
    if (!legs) return;
    for (const [kind, i, plot] of this.plots) {
      const ys = legs.flatMap((b) => (kind === "angle" ? [b.q[i], b.qr[i]] : [b.err[i], b.tau[i]]));
      plot.setData([legs[0].t, ...ys]);
    }
    stats.paints += 1;
    stats.lastPaintAt = performance.now();
    if (stats.lastReceivedAt) stats.latencies.push(stats.lastPaintAt - stats.lastReceivedAt);
    if (stats.latencies.length > 1000) stats.latencies.splice(0, 500);
    const wall = legs[0].wall;
    if (wall !== null && wall !== undefined) stats.samplePaint.push([wall, performance.timeOrigin + stats.lastPaintAt]);
    if (stats.samplePaint.length > PAINT_LOG) stats.samplePaint.splice(0, PAINT_LOG / 2);
  }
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
      d.push(overlayNearest(leg.t, other.t, columns(other, "q_deg", i)));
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

/** Progress across sessions: tracking error, length, pain and comfort per session (the ROM
 * reached: romProgressCharts). */
export function progressChart(progress) {
  const items = progress.sessions || [];
  if (!items.length) return null;
  const box = h("figure", { class: "chart", "aria-label": "Tracking error, session length, pain and comfort across sessions" });
  const { x, rms, minutes, pain, comfort } = progressSeries(items);
  queueMicrotask(() => new uPlot({
    title: `${items.length} sessions: tracking error, length, pain and comfort`, width: 560, height: 200,
    scales: { x: { time: false } },
    axes: [{ label: "session" }, { label: "° / min / 0–10" }],
    series: [{ label: "session" },
      { label: "tracking RMS [°]", stroke: ACTUAL, width: 2 },
      { label: "length [min]", stroke: DESIRED, width: 2 },
      { label: "pain (0–10)", stroke: TORQUE, width: 2 },
      { label: "comfort (0–10)", stroke: OTHER, width: 2, dash: [6, 4] }],
  }, [x, rms, minutes, pain, comfort], box));
  return box;
}

// The ROM charts' leg colours (3:1 on white) and the bands' fills (the lines carry the contrast).
const REACHED = { left: ACTUAL, right: TORQUE };
const EFFECTIVE_FILL = "rgba(26, 127, 55, 0.13)";

/** The ROM reached per session, one chart per joint: per session and leg a bar from the
 * lowest to the highest measured angle, over the effective ROM (a band) and the patient's
 * measured ROM (dashed) that session was planned with. Degrees on screen; the API's
 * figures are radians. Returns null when no session reports a ROM. */
export function romProgressCharts(progress) {
  const items = progress.sessions || [];
  const { joints, legs } = romJointsAndLegs(items);
  if (!legs.length) return null;
  const element = h("div", { class: "rom-progress", id: "rom-progress" });
  const legend = h("p", { class: "legend" },
    ...legs.flatMap((leg) => [h("span", { class: "swatch", style: { background: REACHED[leg] || ACTUAL } }), `reached, ${leg} leg `]),
    h("span", { class: "swatch band" }), "effective ROM ",
    h("span", { class: "swatch dashed" }), "measured ROM");
  element.append(legend);
  window.exoProgressCharts = {};
  const x = items.map((_, i) => i + 1);
  const rows = [];
  for (const joint of joints) {
    const entry = (s, leg) => Object.values(s.joints || {}).find((j) => j.joint === joint && (leg === undefined || j.leg === leg));
    const pick = (fn) => items.map((s) => { const j = entry(s); return j ? fn(j) : null; });
    const effLo = pick((j) => deg(j.rom_effective_rad && j.rom_effective_rad[0]));
    const effHi = pick((j) => deg(j.rom_effective_rad && j.rom_effective_rad[1]));
    const meaLo = pick((j) => deg(j.rom_measured_rad && j.rom_measured_rad[0]));
    const meaHi = pick((j) => deg(j.rom_measured_rad && j.rom_measured_rad[1]));
    const reached = legs.map((leg) => [0, 1].map((k) => items.map((s) => {
      const j = entry(s, leg);
      return j && j.rom_reached_rad ? deg(j.rom_reached_rad[k]) : null;
    })));
    items.forEach((s, i) => legs.forEach((leg, l) => {
      if (reached[l][0][i] === null) return;
      rows.push(h("tr", {}, h("td", {}, String(i + 1)), h("td", {}, String(s.session_id)), h("td", {}, joint), h("td", {}, leg),
        h("td", {}, `${reached[l][0][i].toFixed(1)} … ${reached[l][1][i].toFixed(1)}`),
        h("td", {}, effLo[i] === null ? "—" : `${effLo[i].toFixed(0)} … ${effHi[i].toFixed(0)}`)));
    }));
    const box = h("figure", { class: "chart", id: `rom-progress-${joint}`,
      "aria-label": `${joint}: range of motion reached per session (bars) within the effective ROM (band) and the measured ROM (dashed), degrees; the table below gives the figures` });
    element.append(box);
    const hidden = { stroke: "transparent", paths: () => null, points: { show: false } };
    const series = [{ label: "session" },
      { label: "effective min [°]", stroke: DESIRED, width: 1.5 },
      { label: "effective max [°]", stroke: DESIRED, width: 1.5 },
      { label: "measured min [°]", stroke: OTHER, width: 1.5, dash: [6, 4] },
      { label: "measured max [°]", stroke: OTHER, width: 1.5, dash: [6, 4] },
      ...legs.flatMap((leg) => [{ label: `${leg} reached min [°]`, ...hidden }, { label: `${leg} reached max [°]`, ...hidden }])];
    const data = [x, effLo, effHi, meaLo, meaHi, ...reached.flat()];
    const n = items.length;
    // Bars between each leg's reached min and max, side by side when both legs ran.
    const drawBars = (u) => {
      const ctx = u.ctx;
      const step = n > 1 ? Math.abs(u.valToPos(2, "x", true) - u.valToPos(1, "x", true)) : u.bbox.width / 2;
      const width = Math.max(3, Math.min(28 * devicePixelRatio, (0.6 * step) / legs.length));
      ctx.save();
      legs.forEach((leg, l) => {
        ctx.fillStyle = REACHED[leg] || ACTUAL;
        const shift = (l - (legs.length - 1) / 2) * width * 1.15;
        for (let i = 0; i < n; i++) {
          const lo = reached[l][0][i];
          const hi = reached[l][1][i];
          if (lo === null || hi === null) continue;
          const cx = u.valToPos(x[i], "x", true) + shift;
          const top = u.valToPos(hi, "y", true);
          const bottom = u.valToPos(lo, "y", true);
          ctx.fillRect(cx - width / 2, top, width, Math.max(2, bottom - top));
        }
      });
      ctx.restore();
    };
    queueMicrotask(() => {
      window.exoProgressCharts[joint] = new uPlot({
        title: `${joint}: ROM reached per session [°]`, ...chartSize(box.clientWidth, 380, 220),
        scales: { x: { time: false, range: () => [0.5, n + 0.5] } },
        axes: [{ label: "session", incrs: [1, 2, 5, 10, 20, 50], values: (u, vals) => vals.map((v) => (Number.isInteger(v) ? String(v) : "")) },
          { label: "°" }],
        series,
        bands: [{ series: [2, 1], fill: EFFECTIVE_FILL }],
        legend: { show: false },
        hooks: { draw: [drawBars] },
      }, data, box);
    });
  }
  element.append(h("details", {}, h("summary", {}, "ROM reached, as a table"),
    h("table", { class: "list", id: "rom-progress-table" },
      h("thead", {}, h("tr", {}, ...["Session", "Id", "Joint", "Leg", "Reached [°]", "Effective ROM [°]"].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...rows))));
  return element;
}
