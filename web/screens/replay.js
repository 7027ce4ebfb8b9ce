// A recorded session replayed (#/sessions/<id>/replay): the 3D view and the charts at the
// scrubber's time, played at a chosen speed, optionally beside another session.
import { get, viewerPost } from "../api.js";
import { replayCharts } from "../charts.js";
import { h } from "../dom.js";
import { fmt, jointNames, sessionName, trackingFigures, whenDay } from "../format.js";
import { compareTable } from "../components/figures.js";
import { show, title } from "../components/page.js";
import { sessionNumbersOf } from "../components/session-number.js";

const CHANNELS = "t,q_deg,q_ref_deg,tau";
const PLAY_TICK_MS = 50;

export async function render(root, { id }) {
  let viewError = null;
  const s = await get(`/sessions/${id}`);
  const [list, numbers, report, patient] = await Promise.all([get(`/sessions?patient_id=${s.patient_id}&limit=100`),
    sessionNumbersOf(s.patient_id), get(`/sessions/${id}/report`).catch(() => null), get(`/patients/${s.patient_id}`).catch(() => null)]);
  const others = list.items.filter((x) => x.id !== id);
  const name = (sid) => sessionName(numbers.get(sid));
  const data = await get(`/sessions/${id}/samples?every=10&channels=${CHANNELS}`);
  const joints = jointNames(s);
  const view = await viewerPost(`/viewer/replay/${id}`).catch((err) => { viewError = err; return null; });
  const frame = h("iframe", { id: "view3d", title: "3D replay", src: view ? `/viewer/${view.view}/` : "about:blank" });
  const legs = Object.keys(data.legs);
  const t = data.legs[legs[0]].t;
  const scrub = h("input", { type: "range", id: "scrub", min: 0, max: t.length - 1, value: 0, step: 1, "aria-label": "Replay position" });
  const clock = h("output", { id: "replay-t" }, "0.0 s");
  const speed = h("select", { id: "speed", "aria-label": "Speed" }, ...["0.5", "1", "2", "4"].map((v) => h("option", { value: v, selected: v === "1" }, `${v}×`)));
  const play = h("button", { type: "button", id: "play" }, "Play");
  const compareSel = h("select", { id: "compare", "aria-label": "Compare with" }, h("option", { value: "" }, "compare with…"),
    ...others.map((o) => h("option", { value: o.id }, `${name(o.id)} (${whenDay(o.created_at)}, ${o.routine}, ${o.status})`)));
  const charts = replayCharts(joints, data.legs[legs[0]], legs[0]);
  // The session's tracking figures: the report's own (one definition: the routine itself,
  // before any stop), so that the replay and the report never disagree.
  const figures = trackingFigures(s, report);
  const figureList = h("dl", { class: "facts replay-figures", id: "replay-figures" },
    ...Object.entries(figures).flatMap(([joint, f]) => [h("dt", {}, `${joint.replace("_", " ")} tracking RMS`),
      h("dd", { "data-joint": joint }, f.rms === null || f.rms === undefined ? "—" : `${fmt(f.rms)}°`)]));
  let timer = null;
  // One seek in flight at a time; the newest position asked meanwhile follows it.
  let pending = null;
  async function seek(i) {
    clock.textContent = `${t[i].toFixed(1)} s`;
    charts.cursor(t[i]);
    if (!view) return;
    if (pending) { pending.next = i; return; }
    pending = { next: null };
    await viewerPost(`/viewer/${view.view}/seek`, { t: t[i] }).catch(() => null);
    const next = pending.next; pending = null;
    if (next !== null) seek(next);
  }
  scrub.addEventListener("input", () => seek(Number(scrub.value)));
  play.addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = "Play"; return; }
    play.textContent = "Pause";
    const dt = t.length > 1 ? t[1] - t[0] : 0.01;
    timer = setInterval(() => {
      const step = Math.max(1, Math.round((0.05 * Number(speed.value)) / dt));
      const i = Math.min(t.length - 1, Number(scrub.value) + step);
      scrub.value = i; seek(i);
      if (i >= t.length - 1) play.click();
    }, PLAY_TICK_MS);
  });
  // Compare: the other session's measured angle overlaid on the charts (same session
  // time, same leg when it has it), and both sessions' figures side by side.
  const compareOut = h("section", { id: "compare-out", class: "card", "aria-live": "polite", hidden: true });
  compareSel.addEventListener("change", async () => {
    if (!compareSel.value) { charts.compare(null); compareOut.hidden = true; return; }
    const otherId = Number(compareSel.value);
    const [other, otherRow, otherReport] = await Promise.all([
      get(`/sessions/${otherId}/samples?every=10&channels=${CHANNELS}`), get(`/sessions/${otherId}`),
      get(`/sessions/${otherId}/report`).catch(() => null)]);
    const otherLeg = other.legs[legs[0]] ? legs[0] : Object.keys(other.legs)[0];
    charts.compare(other.legs[otherLeg]);
    compareOut.replaceChildren(h("h2", {}, `${name(id)} beside ${name(otherId)}`),
      h("p", { class: "hint" }, `Charts: ${name(otherId)}'s measured ${otherLeg} leg overlaid (“compared session”) on ${name(id)}'s ${legs[0]} leg, at the same session time.`),
      compareTable([s, otherRow], [report, otherReport], [name(id), name(otherId)]));
    compareOut.hidden = false;
  });
  show(root, title(`Replay · ${patient ? `${patient.code} · ` : ""}${name(id)}`),
    viewError ? h("p", { class: "error", role: "alert" }, `3D replay unavailable: ${viewError.message}`) : null,
    h("div", { class: "controls", role: "toolbar", "aria-label": "Replay controls" }, play, speed, scrub, clock, compareSel,
      h("a", { class: "button", href: `#/sessions/${id}` }, "Summary")),
    h("div", { class: "live-grid" }, h("div", { class: "view" }, frame), charts.element),
    h("section", { class: "card", "aria-labelledby": "replay-figures-h" }, h("h2", { id: "replay-figures-h" }, "Tracking (as on the report)"), figureList),
    compareOut);
  charts.mount();
  return () => {
    if (timer) clearInterval(timer);
    // The server keeps a replay's 3D view until it is closed.
    if (view) viewerPost(`/viewer/${view.view}/close`).catch(() => null);
  };
}
