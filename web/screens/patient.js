// A patient's page: profile, ROM, sessions, progress and profile versions.
import { get } from "../api.js";
import { progressCharts, progressLegend, progressTable, romProgressCharts, sessionNumbers } from "../charts.js";
import { versionHistory } from "../chart-data.js";
import { h } from "../dom.js";
import { sessionHref, sessionName, when } from "../format.js";
import { loopHealthMarker } from "../loop-health.js";
import { facts, show, title } from "../components/page.js";
import { defaultMarginDeg, romSection } from "../components/rom-bars.js";

export async function render(root, { id }) {
  const [patient, devices, routines, sessions, versions, progress] = await Promise.all([
    get(`/patients/${id}`), get("/devices"), get("/routines").catch(() => null), get(`/sessions?patient_id=${id}&limit=100`),
    get(`/patients/${id}/versions`).catch(() => []), get(`/patients/${id}/progress`).catch(() => null)]);
  const p = patient.profile;
  show(root, title(`Patient ${patient.code}`),
    h("div", { class: "toolbar" },
      h("a", { class: "button primary", href: `#/patients/${id}/new-session` }, "New session"),
      h("a", { class: "button", href: `#/patients/${id}/edit` }, "Edit profile")),
    h("section", { class: "card", "aria-labelledby": "profile-h" }, h("h2", { id: "profile-h" }, "Profile"),
      h("dl", { class: "facts" }, ...facts([
        ["Name", patient.name || "—"], ["Sex", p.sex], ["Birth year", p.birth_year ?? "—"],
        ["Height", `${p.height_m} m`], ["Mass", `${p.mass_kg} kg`], ["Affected side", p.affected_side],
        ["Diagnosis", p.diagnosis || "—"], ["ACL grade", p.acl_grade ?? "—"],
        ["Thigh / shank / foot", [p.thigh_m, p.shank_m, p.foot_m].map((v) => (v ? `${Math.round(v * 1000) / 10} cm` : "est.")).join(" / ")],
        ["ACL repetitions", p.acl_repetitions ?? "—"],
        ["Torque caps", torqueCapsText(p.torque_caps)],
      ]))),
    romSection(p, devices.devices, defaultMarginDeg(routines)),
    sessionHistory(sessions.items, sessionNumbers(progress)),
    progressSection(progress),
    versionSection(versions));
  return () => {};
}

/** The profile's torque caps with their unit ("knee 15 N·m, ankle the actuator's"). */
function torqueCapsText(caps) {
  const set = Object.entries(caps || {}).filter(([, v]) => v !== null && v !== undefined);
  return set.length ? set.map(([joint, v]) => `${joint} ${v} N·m`).join(", ") : "the actuators' limits";
}

function sessionHistory(items, numbers) {
  return h("section", { class: "card", "aria-labelledby": "history-h" }, h("h2", { id: "history-h" }, "Sessions"),
    items.length ? h("table", { class: "list" },
      h("thead", {}, h("tr", {}, ...["Session", "When", "Routine", "Legs", "Status", ""].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...items.map((s) => h("tr", {},
        h("td", {}, sessionName(numbers.get(s.id))),
        h("td", {}, when(s.created_at)),
        h("td", {}, s.routine), h("td", {}, s.legs_run),
        h("td", {}, h("span", { class: `status ${s.status}` }, s.status), timingMarker(s)),
        h("td", {}, h("a", { href: sessionHref(s) }, "Open"))))))
      : h("p", {}, "No sessions yet."));
}

/** The sessions list's mark of a session whose loop kept poor time (its title says how). */
function timingMarker(s) {
  const marker = loopHealthMarker(s.loop_health);
  return marker ? h("span", { class: "warn loop-health-marker", title: marker.title }, ` ⚠ ${marker.label}`) : null;
}

function progressSection(progress) {
  const sec = h("section", { class: "card", "aria-labelledby": "progress-h" }, h("h2", { id: "progress-h" }, "Progress"));
  const charts = progress ? progressCharts(progress) : null;
  if (!charts) {
    sec.append(h("p", {}, "Progress appears after the first completed session."));
    return sec;
  }
  sec.append(progressLegend(), charts, progressTable(progress));
  const rom = romProgressCharts(progress);
  if (rom) sec.append(h("h3", {}, "Range of motion reached"), rom);
  else sec.append(h("p", { class: "hint" }, "No session recorded its ROM reached yet (sessions before this console version have none)."));
  return sec;
}

/** The profile's versions, newest first, each with what it changed (old → new). */
function versionSection(versions) {
  const items = versionHistory(versions).map((v) => h("li", { "data-version": String(v.version) },
    h("span", { class: "version-when" }, `v${v.version} · ${when(v.changed_at)}`),
    v.changes === null ? h("span", { class: "hint" }, " · the profile as created")
      : v.changes.length ? h("ul", { class: "version-changes" }, ...v.changes.map((c) => h("li", {},
        `${c.field}: `, h("span", { class: "old" }, c.from), " → ", h("span", { class: "new" }, c.to))))
        : h("span", { class: "hint" }, " · saved without a change")));
  return h("section", { class: "card", "aria-labelledby": "versions-h" }, h("h2", { id: "versions-h" }, "Profile versions"),
    items.length ? h("ol", { class: "versions", reversed: true }, ...items) : h("p", {}, "No versions."));
}
