// Tables of a session's figures: its metrics, and two sessions side by side.
import { h } from "../dom.js";
import { compareRows, metricsRows } from "../format.js";

/** The session's metrics as a table (the first 80 figures). */
export function metricsTable(metrics) {
  if (!metrics) return h("p", {}, "No metrics recorded.");
  const rows = metricsRows(metrics).slice(0, 80)
    .map(([label, text]) => h("tr", {}, h("th", { scope: "row" }, label), h("td", {}, text)));
  return h("section", {}, h("h2", {}, "Metrics"), h("table", { class: "list metrics" }, h("tbody", {}, ...rows)));
}

/** Two sessions' figures side by side (see format.js compareRows; ``reports``: each
 * session's report, whose tracking figures are the ones shown; ``names``: "Session n"). */
export function compareTable(sessions, reports = [], names = []) {
  return h("table", { class: "list", id: "compare-table" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Figure"), ...sessions.map((x, i) => h("th", { scope: "col" }, names[i] || "Session")))),
    h("tbody", {}, ...compareRows(sessions, reports).map(([label, ...cells]) => h("tr", {}, h("th", { scope: "row" }, label), ...cells.map((c) => h("td", {}, c))))));
}
