// Charts with uPlot (from npm at install time): live, replay (with compare) and progress.
import uPlot from "/node_modules/uplot/dist/uPlot.esm.js";
import { h } from "./dom.js";
import {
  alignLegs, appendSamples, chartSize, columns, completed, deg, desiredColour, legBuffer, legColour, legendMarker, overlayNearest, progressPoints,
  progressSeries, romJointsAndLegs,
  SESSION_STEPS, spanAtLeast, sessionLabel, sessionNumber, sessionTicks, trimBuffer,
} from "./chart-data.js";

// Colours with at least 3:1 contrast on white (WCAG 2.1 non-text contrast). Blue and
// orange are the legs' (chart-data.js LEG_COLOURS) on every chart: a quantity that is no
// leg's (the progress charts' RMS, pain) has a colour of its own.
const RMS = "#0f6e6e";
const DESIRED = "#1a7f37";
const PAIN = "#8b1e5b";
const OTHER = "#7a3fa0";
const WINDOW_S = 10;
// The least span of the live charts' axes: angle [°], tracking error [°], torque [N·m].
const LIVE_SPANS = Object.freeze({ angle: 10, error: 1, torque: 2 });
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

/** A chart of series over time. A series with ``scale: "right"`` is drawn against an axis
 * of its own on the right (another quantity: its own unit and ticks). */
function makePlot(container, title, series, data, axis = {}) {
  const right = series.find((s) => s.scale === "right");
  // space: the least room [px] between ticks; uPlot's 30 leaves a 150 px chart's small
  // range (a torque of a few N·m) one tick.
  const axes = [{ label: "t [s]" }, { label: axis.y || series[0].unit || "", scale: "y", space: 18 }];
  if (right) axes.push({ label: axis.right || right.unit, scale: "right", side: 1, space: 18, grid: { show: false } });
  // A scale spans at least its ``spans`` entry: a leg held still (paused) would otherwise
  // fill the chart with its sensor's noise, which reads as a tremor.
  const scale = (key) => (axis.spans && axis.spans[key] ? { range: (u, lo, hi) => uPlot.rangeNum(...spanAtLeast(lo, hi, axis.spans[key]), 0.1, true) } : {});
  const plot = new uPlot({
    title, ...size(container),
    scales: { x: { time: false }, y: scale("y"), ...(right ? { right: scale("right") } : {}) },
    axes,
    series: [{ label: "t [s]" }, ...series.map((s) => ({ label: s.label, stroke: s.stroke, width: s.dash ? 1.5 : 2, dash: s.dash, scale: s.scale || "y" }))],
    // The legend says which line is which: a solid swatch for a solid line (measured), a
    // dashed outline for a dashed one (desired, torque).
    legend: { live: false, markers: {
      dash: (u, i) => (i ? legendMarker(series[i - 1]).dash : "solid"), fill: (u, i) => (i ? legendMarker(series[i - 1]).fill : "transparent") } },
  }, data, container);
  window.exoCharts.push(plot);
  return plot;
}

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

  /** Each chart sized again to its box (after the page's layout changed). */
  fit() {
    for (const [, , plot] of this.plots) plot.setSize(size(plot.root.parentElement));
  }

  mount() {
    window.exoCharts = [];
    const both = this.legs.length > 1;
    const name = (leg, what) => (both ? `${leg} ${what}` : what);
    this.joints.forEach((j, i) => {
      const box = h("figure", { class: "chart", "aria-label": `${j}: desired and measured angle${both ? ", both legs" : ""}` });
      this.element.append(box);
      // One hue per leg (chart-data.js LEG_COLOURS): measured in the leg's colour, solid;
      // desired lighter and dashed (the legend's swatches say so).
      const angle = this.legs.flatMap((leg) => [
        { label: name(leg, "measured [°]"), stroke: legColour(leg), unit: "°" },
        { label: name(leg, "desired [°]"), stroke: desiredColour(leg), dash: [6, 4] }]);
      this.plots.push(["angle", i, makePlot(box, `${j} angle`, angle, [[], ...angle.map(() => [])],
        { y: "angle [°]", spans: { y: LIVE_SPANS.angle } })]);
      const box2 = h("figure", { class: "chart", "aria-label": `${j}: tracking error and torque${both ? ", both legs" : ""}` });
      this.element.append(box2);
      // The error in degrees on the left axis, the torque in N·m on its own right axis.
      const torque = [
        ...this.legs.map((leg) => ({ label: name(leg, "error [°]"), stroke: legColour(leg), unit: "°" })),
        // the torque in the leg's lighter hue, dashed: another quantity than the error
        ...this.legs.map((leg) => ({ label: name(leg, "torque [N·m]"), stroke: desiredColour(leg), dash: [5, 3], unit: "N·m", scale: "right" }))];
      this.plots.push(["torque", i, makePlot(box2, `${j} error and torque`, torque, [[], ...torque.map(() => [])],
        { y: "error [°]", right: "torque [N·m]", spans: { y: LIVE_SPANS.error, right: LIVE_SPANS.torque } })]);
    });
    // On a timer, not requestAnimationFrame: the page's frames wait for the 3D view's
    // (same page, same compositor), which without a GPU renders on the CPU and can take
    // seconds a frame on a busy machine; the charts' data and axes then still follow the
    // session, and show on the next frame.
    // PAINT_HZ sweeps a second at most, one chart per task: a repaint of every chart at once
    // is one long task on the page's thread, which an E-STOP press arriving during it waits
    // for; between the sweep's charts the page takes its input. The next chart is a message
    // to this page (a timer's would wait 4 ms or more, and on a loaded machine far longer).
    this.step = new MessageChannel();
    this.step.port1.onmessage = () => { this.pending = false; this.tick(); };
    this.timer = setInterval(() => { if (!this.pending) this.tick(); }, 1000 / PAINT_HZ);
    // Sized again when their column's width changes (a tablet turned, a window resized): a
    // chart sized for a wider column would push the page wider than the screen.
    let width = null;
    this.resized = new ResizeObserver(() => {
      const now = this.element.clientWidth;
      if (now !== width) { width = now; this.fit(); }
    });
    this.resized.observe(this.element);
  }

  /** No repaint for ``ms`` (0: repaint again): the page's thread is left to what it must
   * show first (an E-STOP's confirmation); the samples still come into the buffers. */
  hold(ms) {
    this.heldUntil = ms > 0 ? performance.now() + ms : 0;
  }

  stop() {
    clearInterval(this.timer);
    if (this.step) this.step.port1.onmessage = null;
    if (this.resized) this.resized.disconnect();
  }

  heldUntil = 0;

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

  /** The next chart of the sweep under way, or a new sweep's first once new samples came
   * (the samples of a sweep are those at its start: its charts show the same moment). A
   * hold (an E-STOP's) stops the sweep where it is; the next tick after it goes on. */
  tick() {
    if (performance.now() < this.heldUntil) return;
    if (!this.sweep) {
      if (!this.dirty) return;
      this.dirty = false;
      this.sweep = this.aligned();
      this.next = 0;
      if (!this.sweep) return;
    }
    const legs = this.sweep;
    this.draw(this.plots[this.next], legs);
    this.next += 1;
    if (this.next >= this.plots.length) {
      this.sweep = null;
      this.painted(legs);
    } else {
      this.pending = true;
      this.step.port2.postMessage(null);
    }
  }

  sweep = null;

  next = 0;

  pending = false;

  draw([kind, i, plot], legs) {
    const ys = kind === "angle" ? legs.flatMap((b) => [b.q[i], b.qr[i]]) : [...legs.map((b) => b.err[i]), ...legs.map((b) => b.tau[i])];
    plot.setData([legs[0].t, ...ys]);
  }

  /** A sweep's statistics (every chart now shows the samples up to ``legs``' newest). */
  painted(legs) {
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
export function replayCharts(joints, leg, legName = null) {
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
          { label: `${legName ? `${legName} ` : ""}measured [°]`, stroke: legColour(legName), unit: "°" },
          { label: `${legName ? `${legName} ` : ""}desired [°]`, stroke: desiredColour(legName), dash: [6, 4] },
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

// -- progress across sessions --------------------------------------------------------------

/** A session that did not run to its end (stopped, E-STOP, fault): hollow red markers,
 * left out of the trend line (5.9:1 on white). */
export const STOPPED_COLOUR = "#b42318";
export { LEG_COLOURS } from "./chart-data.js";

/** The x axis of a progress chart: the sessions by number, whole numbers only, each tick
 * the number over its date. */
function sessionAxis(labels) {
  // space: the least room [px] a tick takes, so that "3" over "12-24" never overlaps.
  return { label: "session (number, date)", incrs: SESSION_STEPS, space: 40, size: 58, values: (u, vals) => sessionTicks(vals, labels) };
}

/** Half a session either side of the first and last (the first and last bars whole). */
const sessionRange = (x) => () => [Math.min(...x) - 0.5, Math.max(...x) + 0.5];

/** A quantity's two series: the completed sessions joined by the trend line (filled points)
 * and the others as hollow red markers, no line. */
function outcomeSeries(label, colour, dash) {
  return [
    { label, stroke: colour, width: 2, dash, spanGaps: true, points: { show: true, size: 7, fill: colour, stroke: colour } },
    { label: `${label}, stopped session`, stroke: STOPPED_COLOUR, width: 0, paths: () => null,
      points: { show: true, size: 11, width: 2, stroke: STOPPED_COLOUR, fill: "#fff" } },
  ];
}

/** One quantity per session on a small chart of its own (one unit on its axis). ``parts``:
 * [{label, colour, dash, values: byOutcome(...)}]; ``range`` fixes the y axis (scores). */
function quantityChart(key, title, unit, points, parts, range) {
  const { x, labels } = points;
  const box = h("figure", { class: "chart progress-chart", id: `progress-${key}`,
    "aria-label": `${title} per session (filled: completed, in the trend line; hollow red: stopped, left out); the table below gives the figures` });
  const series = [{ label: "session", value: (u, v) => (v === null || v === undefined ? "—" : labels.get(v) || "") },
    ...parts.flatMap((p) => outcomeSeries(p.label, p.colour, p.dash))];
  const data = [x, ...parts.flatMap((p) => [p.values.trend, p.values.stopped])];
  queueMicrotask(() => {
    window.exoProgressTrend[key] = new uPlot({
      title, ...chartSize(box.clientWidth, 380, 210),
      scales: { x: { time: false, range: sessionRange(x) }, y: range ? { range: () => range } : {} },
      axes: [sessionAxis(labels), { label: unit }],
      series,
    }, data, box);
  });
  return box;
}

/** The progress legend: what a filled and a hollow marker mean. */
export function progressLegend() {
  return h("p", { class: "legend progress-legend" },
    h("span", { class: "marker completed" }), "completed session (joined by the trend line) ",
    h("span", { class: "marker stopped" }), "stopped, E-STOP or fault (marked, left out of the trend)");
}

/** Progress across sessions, one quantity per chart: tracking RMS [°], session length
 * [min], pain and comfort (0–10); sessions on the x axis by number and date. Null without
 * sessions. (The ROM reached: romProgressCharts.) */
export function progressCharts(progress) {
  const items = progress.sessions || [];
  if (!items.length) return null;
  window.exoProgressTrend = {};
  const points = progressPoints(items);
  return h("div", { class: "progress-grid", id: "progress-charts" },
    quantityChart("rms", "Tracking RMS per joint", "°", points, rmsParts(points.rmsJoints)),
    quantityChart("length", "Session length", "min", points, [{ label: "length [min]", colour: DESIRED, values: points.minutes }]),
    quantityChart("scores", "Pain and comfort", "score 0–10", points, [
      { label: "pain (0–10)", colour: PAIN, values: points.pain },
      { label: "comfort (0–10)", colour: OTHER, dash: [6, 4], values: points.comfort }], [0, 10]));
}

/** The tracking RMS chart's series, one per joint and leg: a leg's joints in the leg's
 * colour (one-leg sessions: the joints in colours of their own), the second joint dashed. */
function rmsParts(joints) {
  const legs = new Set(joints.map((j) => j.leg).filter(Boolean));
  const order = [...new Set(joints.map((j) => j.joint))];
  return joints.map((j) => ({
    label: `${legs.size > 1 ? `${j.leg} ` : ""}${j.joint} RMS [°]`,
    colour: legs.size > 1 ? legColour(j.leg) : [RMS, OTHER][order.indexOf(j.joint) % 2],
    dash: order.indexOf(j.joint) % 2 ? [6, 4] : undefined,
    values: j.values,
  }));
}

/** The progress figures as a table, a row per session. */
export function progressTable(progress) {
  const items = progress.sessions || [];
  const { rms, minutes, pain, comfort } = progressSeries(items);
  const cell = (v, digits) => (v === null || v === undefined ? "—" : v.toFixed(digits));
  return h("details", { class: "progress-figures" }, h("summary", {}, "Progress, as a table"),
    h("table", { class: "list", id: "progress-table" },
      h("thead", {}, h("tr", {}, ...["Session", "Status", "In the trend", "Tracking RMS [°]", "Length [min]", "Pain (0–10)", "Comfort (0–10)"]
        .map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...items.map((s, i) => h("tr", { class: completed(s) ? "" : "stopped-session" },
        h("td", {}, sessionLabel(s, i)), h("td", {}, s.fault ? `${s.status} (${s.fault})` : s.status),
        h("td", {}, completed(s) ? "yes" : "no (stopped)"),
        h("td", {}, cell(rms[i], 2)), h("td", {}, cell(minutes[i], 1)),
        h("td", {}, cell(pain[i], 0)), h("td", {}, cell(comfort[i], 0)))))));
}

// The ROM bands' fills (the lines carry the contrast).
const EFFECTIVE_FILL = "rgba(26, 127, 55, 0.13)";

/** The ROM reached per session, one chart per joint: per session and leg a bar from the
 * lowest to the highest measured angle (of the session's active part, before any stop), in
 * the leg's colour (hollow red: a session that did not complete), over the effective ROM
 * (a band; dotted: the usable ROM inside it, less the braking margin) and the patient's
 * measured ROM (dashed) that session was planned with. Degrees on screen; the API's
 * figures are radians. Returns null when no session reports a ROM. */
export function romProgressCharts(progress) {
  const items = progress.sessions || [];
  const { joints, legs } = romJointsAndLegs(items);
  if (!legs.length) return null;
  const element = h("div", { class: "rom-progress", id: "rom-progress" });
  const legend = h("p", { class: "legend" },
    ...legs.flatMap((leg) => [h("span", { class: "swatch", style: { background: legColour(leg) } }), `reached, ${leg} leg `]),
    h("span", { class: "swatch hollow" }), "reached in a stopped session ",
    h("span", { class: "swatch band" }), "effective ROM ",
    h("span", { class: "swatch dotted" }), "usable (less the braking margin) ",
    h("span", { class: "swatch dashed" }), "measured ROM");
  element.append(legend);
  window.exoProgressCharts = {};
  const { x, labels } = progressPoints(items);
  const rows = [];
  for (const joint of joints) {
    const entry = (s, leg) => Object.values(s.joints || {}).find((j) => j.joint === joint && (leg === undefined || j.leg === leg));
    const pick = (fn) => items.map((s) => { const j = entry(s); return j ? fn(j) : null; });
    const end = (key, k) => pick((j) => deg(j[key] && j[key][k]));
    const [effLo, effHi, meaLo, meaHi, useLo, useHi] = [end("rom_effective_rad", 0), end("rom_effective_rad", 1),
      end("rom_measured_rad", 0), end("rom_measured_rad", 1), end("rom_usable_rad", 0), end("rom_usable_rad", 1)];
    const reached = legs.map((leg) => [0, 1].map((k) => items.map((s) => {
      const j = entry(s, leg);
      return j && j.rom_reached_rad ? deg(j.rom_reached_rad[k]) : null;
    })));
    items.forEach((s, i) => legs.forEach((leg, l) => {
      if (reached[l][0][i] === null) return;
      rows.push(h("tr", {}, h("td", {}, sessionLabel(s, i)), h("td", {}, completed(s) ? s.status : `${s.status} (stopped)`),
        h("td", {}, joint), h("td", {}, leg),
        h("td", {}, `${reached[l][0][i].toFixed(1)} … ${reached[l][1][i].toFixed(1)}`),
        h("td", {}, effLo[i] === null ? "—" : `${effLo[i].toFixed(0)} … ${effHi[i].toFixed(0)}`),
        h("td", {}, useLo[i] === null ? "—" : `${useLo[i].toFixed(0)} … ${useHi[i].toFixed(0)}`)));
    }));
    const box = h("figure", { class: "chart", id: `rom-progress-${joint}`,
      "aria-label": `${joint}: range of motion reached per session (bars; hollow red: a stopped session) within the effective ROM (band), the usable ROM (dotted) and the measured ROM (dashed), degrees; the table below gives the figures` });
    element.append(box);
    const hidden = { stroke: "transparent", paths: () => null, points: { show: false } };
    // Series 1–4 and the reached ones from 5 on (the tests read them there); usable last.
    const series = [{ label: "session", value: (u, v) => (v === null || v === undefined ? "—" : labels.get(v) || "") },
      { label: "effective min [°]", stroke: DESIRED, width: 1.5 },
      { label: "effective max [°]", stroke: DESIRED, width: 1.5 },
      { label: "measured min [°]", stroke: OTHER, width: 1.5, dash: [6, 4] },
      { label: "measured max [°]", stroke: OTHER, width: 1.5, dash: [6, 4] },
      ...legs.flatMap((leg) => [{ label: `${leg} reached min [°]`, ...hidden }, { label: `${leg} reached max [°]`, ...hidden }]),
      { label: "usable min [°]", stroke: DESIRED, width: 1, dash: [2, 3] },
      { label: "usable max [°]", stroke: DESIRED, width: 1, dash: [2, 3] }];
    const data = [x, effLo, effHi, meaLo, meaHi, ...reached.flat(), useLo, useHi];
    const n = items.length;
    // Bars between each leg's reached min and max, side by side when both legs ran.
    const drawBars = (u) => {
      const ctx = u.ctx;
      const step = n > 1 ? Math.abs(u.valToPos(x[1], "x", true) - u.valToPos(x[0], "x", true)) : u.bbox.width / 2;
      const width = Math.max(3, Math.min(28 * devicePixelRatio, (0.6 * step) / legs.length));
      ctx.save();
      legs.forEach((leg, l) => {
        const shift = (l - (legs.length - 1) / 2) * width * 1.15;
        for (let i = 0; i < n; i++) {
          const lo = reached[l][0][i];
          const hi = reached[l][1][i];
          if (lo === null || hi === null) continue;
          const cx = u.valToPos(x[i], "x", true) + shift;
          const top = u.valToPos(hi, "y", true);
          const height = Math.max(2, u.valToPos(lo, "y", true) - top);
          if (completed(items[i])) {
            ctx.fillStyle = legColour(leg);
            ctx.fillRect(cx - width / 2, top, width, height);
          } else {
            ctx.fillStyle = "#fff";
            ctx.fillRect(cx - width / 2, top, width, height);
            ctx.lineWidth = 2 * devicePixelRatio;
            ctx.strokeStyle = STOPPED_COLOUR;
            ctx.strokeRect(cx - width / 2, top, width, height);
          }
        }
      });
      ctx.restore();
    };
    queueMicrotask(() => {
      window.exoProgressCharts[joint] = new uPlot({
        title: `${joint}: ROM reached per session [°]`, ...chartSize(box.clientWidth, 380, 240),
        scales: { x: { time: false, range: sessionRange(x) } },
        axes: [sessionAxis(labels), { label: "°" }],
        series,
        bands: [{ series: [2, 1], fill: EFFECTIVE_FILL }],
        legend: { show: false },
        hooks: { draw: [drawBars] },
      }, data, box);
    });
  }
  element.append(h("details", {}, h("summary", {}, "ROM reached, as a table"),
    h("table", { class: "list", id: "rom-progress-table" },
      h("thead", {}, h("tr", {}, ...["Session", "Status", "Joint", "Leg", "Reached [°]", "Effective ROM [°]", "Usable ROM [°]"].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...rows))));
  return element;
}

/** A session's number on the patient's progress, by id (the sessions list shows it). */
export function sessionNumbers(progress) {
  return new Map(((progress && progress.sessions) || []).map((s, i) => [s.session_id, sessionNumber(s, i)]));
}
