// The therapist's console: a hash-routed single page of plain ES modules (no build step).
import { ApiError, exportUrl, get, liveSocketUrl, patch, post, put, setCsrf, upload, viewerPost } from "./api.js";
import { LiveCharts, progressChart, replayCharts, romProgressCharts } from "./charts.js";
import { h, checkNumberFields, describedUnit, fieldFromSchema, isNumberField, numberInput, readNumberInput, resolveRef, setFieldError,
  showFieldErrors, specFromSchema, clearFieldErrors } from "./dom.js";

const main = document.getElementById("main");
let me = null;
let leaving = [];  // cleanups of the current screen (sockets, timers)

// -- routing ------------------------------------------------------------------------------
const routes = [
  [/^#\/setup/, setupScreen],
  [/^#\/login/, loginScreen],
  [/^#\/patients\/new$/, (m) => patientForm(null)],
  [/^#\/patients\/(\d+)\/edit$/, (m) => patientForm(Number(m[1]))],
  [/^#\/patients\/(\d+)\/new-session$/, (m) => newSession(Number(m[1]))],
  [/^#\/patients\/(\d+)$/, (m) => patientPage(Number(m[1]))],
  [/^#\/sessions\/(\d+)\/live$/, (m) => liveSession(Number(m[1]))],
  [/^#\/sessions\/(\d+)\/replay$/, (m) => replay(Number(m[1]))],
  [/^#\/sessions\/(\d+)$/, (m) => summary(Number(m[1]))],
  [/^#\/patients/, patientsList],
];

async function route() {
  // The server prints its one-time link as /setup?token=…: the page's own route is #/setup.
  if (location.pathname === "/setup") {
    location.replace(`/#/setup${location.search}`);
    return;
  }
  for (const cleanup of leaving) cleanup();
  leaving = [];
  const hash = location.hash || "#/patients";
  if (!hash.startsWith("#/setup") && !hash.startsWith("#/login") && me === null) {
    const status = await get("/setup").catch(() => null);
    if (status && status.needed) { location.hash = "#/setup"; return; }
    try {
      me = await get("/auth/me");
      if (me.csrf_token) setCsrf(me.csrf_token);
    } catch (err) {
      location.hash = "#/login"; return;
    }
  }
  showWho();
  for (const [pattern, screen] of routes) {
    const m = hash.match(pattern);
    if (m) {
      main.replaceChildren();
      try {
        await screen(m);
      } catch (err) {
        if (err instanceof ApiError && err.status === 401) { me = null; location.hash = "#/login"; return; }
        show(h("p", { class: "error", role: "alert" }, String(err.message || err)));
      }
      main.focus({ preventScroll: true });
      return;
    }
  }
}

function showWho() {
  document.getElementById("who").textContent = me ? `${me.username} · ${me.clinic}` : "";
  document.getElementById("logout").hidden = !me;
}

document.getElementById("logout").addEventListener("click", async () => {
  await post("/auth/logout").catch(() => null);
  me = null; setCsrf(null); showWho();
  location.hash = "#/login";
});

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", route);

/** Put a screen's parts on the page (a missing optional part is skipped, not "null"). */
function show(...nodes) {
  main.append(...nodes.filter((n) => n !== null && n !== undefined && n !== false));
}

function title(text) {
  document.title = `${text} · exoconsole`;
  return h("h1", {}, text);
}

function errorBox() {
  return h("p", { class: "error", role: "alert", hidden: true });
}

function showError(box, err) {
  box.hidden = false;
  box.textContent = err instanceof ApiError ? err.message : String(err);
}

// -- setup and login ----------------------------------------------------------------------
async function setupScreen() {
  const token = new URLSearchParams(location.hash.split("?")[1] || "").get("token") || "";
  const box = errorBox();
  const form = h("form", { class: "card narrow", "aria-labelledby": "setup-title", novalidate: true },
    h("h1", { id: "setup-title" }, "Set up the first administrator"),
    h("p", {}, "This one-time link creates the console's first administrator."),
    labelled("Setup token", h("input", { name: "token", value: token, required: true, autocomplete: "off" })),
    labelled("Clinic", h("input", { name: "clinic", required: true })),
    labelled("Username", h("input", { name: "username", required: true, autocomplete: "username" })),
    labelled("Password (at least 10 characters)", h("input", { name: "password", type: "password", required: true, minlength: 10, autocomplete: "new-password" })),
    box,
    h("button", { type: "submit", class: "primary" }, "Create administrator"));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const data = Object.fromEntries(new FormData(form));
    clearFieldErrors(form);
    try {
      await post("/setup", data);
      await login(data.username, data.password);
      location.hash = "#/patients";
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      showError(box, err);
    }
  });
  show(form);
}

async function login(username, password) {
  me = await post("/auth/login", { username, password });
  if (me && me.csrf_token) setCsrf(me.csrf_token);
  if (!me || !me.username) me = await get("/auth/me");
  showWho();
}

async function loginScreen() {
  const box = errorBox();
  const form = h("form", { class: "card narrow", "aria-labelledby": "login-title" },
    h("h1", { id: "login-title" }, "Log in"),
    labelled("Username", h("input", { name: "username", required: true, autocomplete: "username" })),
    labelled("Password", h("input", { name: "password", type: "password", required: true, autocomplete: "current-password" })),
    box,
    h("button", { type: "submit", class: "primary" }, "Log in"));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const data = Object.fromEntries(new FormData(form));
    try {
      await login(data.username, data.password);
      location.hash = "#/patients";
    } catch (err) {
      showError(box, err);
    }
  });
  show(form);
}

function labelled(text, input, hint) {
  const id = input.id || `f-${input.name}`;
  input.id = id;
  const hintEl = hint ? h("span", { class: "hint", id: `${id}-hint` }, hint) : null;
  if (hintEl) input.setAttribute("aria-describedby", `${id}-hint ${id}-error`);
  else input.setAttribute("aria-describedby", `${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, text), input, hintEl,
    h("span", { class: "field-error", id: `${id}-error`, "aria-live": "polite" }));
}

// -- patients -----------------------------------------------------------------------------
async function patientsList() {
  const search = h("input", { type: "search", id: "patient-search", name: "q", placeholder: "Code or name" });
  const tbody = h("tbody");
  const table = h("table", { class: "list" },
    h("caption", { class: "sr-only" }, "Patients"),
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Code"), h("th", { scope: "col" }, "Name"),
      h("th", { scope: "col" }, "Sex"), h("th", { scope: "col" }, "Height"), h("th", { scope: "col" }, "Affected side"),
      h("th", { scope: "col" }, "Version"))),
    tbody);
  async function load() {
    const q = search.value.trim();
    const page = await get(`/patients?limit=100${q ? `&q=${encodeURIComponent(q)}` : ""}`);
    tbody.replaceChildren(...page.items.map((p) => h("tr", {},
      h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.code)),
      h("td", {}, p.name || "—"),
      h("td", {}, p.profile.sex || ""),
      h("td", {}, p.profile.height_m ? `${p.profile.height_m} m` : ""),
      h("td", {}, p.profile.affected_side || ""),
      h("td", {}, String(p.version)))));
    if (!page.items.length) tbody.append(h("tr", {}, h("td", { colspan: 6 }, "No patients yet.")));
  }
  let timer = null;
  search.addEventListener("input", () => { clearTimeout(timer); timer = setTimeout(load, 200); });
  show(title("Patients"),
    h("div", { class: "toolbar" }, labelled("Search", search),
      h("a", { class: "button primary", href: "#/patients/new" }, "New patient")),
    table);
  await load();
}

let schemaCache = null;
async function schemas() {
  if (!schemaCache) schemaCache = await get("/schema");
  return schemaCache;
}

async function patientForm(id) {
  const schema = (await schemas()).patient;
  const existing = id ? await get(`/patients/${id}`) : null;
  const box = errorBox();
  const form = h("form", { class: "card", novalidate: true, id: "patient-form" });
  form.append(title(existing ? `Edit patient ${existing.code}` : "New patient"));
  const values = existing ? existing.profile : {};
  for (const [name, prop] of Object.entries(schema.properties)) {
    const resolved = resolveRef(schema, prop);
    if (resolved.type === "object" && resolved.properties) {
      const fs = h("fieldset", {}, h("legend", {}, resolved.title || name));
      for (const [sub, sprop] of Object.entries(resolved.properties)) {
        const subResolved = resolveRef(schema, sprop);
        if (subResolved.type === "object" && subResolved.properties) {
          const inner = h("fieldset", { class: "inline" }, h("legend", {}, sub));
          for (const [leaf, lprop] of Object.entries(subResolved.properties)) {
            const v = ((values[name] || {})[sub] || {})[leaf];
            inner.append(fieldFromSchema(schema, `${name}.${sub}.${leaf}`, leaf, lprop, v));
          }
          fs.append(inner);
        } else {
          fs.append(fieldFromSchema(schema, `${name}.${sub}`, sub, sprop, (values[name] || {})[sub], describedUnit(resolved)));
        }
      }
      form.append(fs);
    } else {
      form.append(fieldFromSchema(schema, name, name, prop, values[name]));
    }
  }
  form.append(box, h("div", { class: "actions" },
    h("button", { type: "submit", class: "primary" }, existing ? "Save a new version" : "Create patient"),
    h("a", { class: "button", href: existing ? `#/patients/${id}` : "#/patients" }, "Cancel")));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    box.hidden = true;
    // A number field whose text is not a number in range is refused at the field and
    // nothing is sent: the server would store its default in the place of what was typed.
    const { values: body, ok } = collect(form);
    if (!ok) return;
    try {
      const saved = existing ? await put(`/patients/${id}`, body) : await post("/patients", body);
      location.hash = `#/patients/${saved.id}`;
    } catch (err) {
      if (err instanceof ApiError) {
        const fields = err.fieldErrors();
        const unplaced = showFieldErrors(form, fields);
        if (unplaced.length) showError(box, err);
      } else showError(box, err);
    }
  });
  show(form);
}

/** The form's values as the API's nested document and whether every number field reads as
 * a number in range (each refusal is then shown at its field, the first focused). A field
 * the user left or made empty is left out (the server's default, or none); a number field
 * whose text does not read is never left out silently: ok is then false. ``quiet``: check
 * without showing anything (to compare configurations). */
function collect(form, quiet = false) {
  const out = {};
  const fields = [...form.querySelectorAll("[data-path]")].filter((el) => !el.disabled);
  const ok = quiet ? fields.filter(isNumberField).every((el) => !readNumberInput(el).error)
    : checkNumberFields(form, fields);
  for (const el of fields) {
    let value;
    if (el.type === "checkbox") value = el.checked;
    else if (isNumberField(el)) {
      const r = readNumberInput(el);
      if (r.error || r.empty) continue;
      value = r.value;
    } else if (el.value === "") continue;
    else value = el.value;
    const parts = el.dataset.path.split(".");
    let node = out;
    for (const p of parts.slice(0, -1)) node = node[p] = node[p] || {};
    node[parts.at(-1)] = value;
  }
  return { values: out, ok };
}

async function patientPage(id) {
  const [patient, devices, sessions, versions, progress] = await Promise.all([
    get(`/patients/${id}`), get("/devices"), get(`/sessions?patient_id=${id}&limit=100`),
    get(`/patients/${id}/versions`).catch(() => []), get(`/patients/${id}/progress`).catch(() => null)]);
  const p = patient.profile;
  show(title(`Patient ${patient.code}`),
    h("div", { class: "toolbar" },
      h("a", { class: "button primary", href: `#/patients/${id}/new-session` }, "New session"),
      h("a", { class: "button", href: `#/patients/${id}/edit` }, "Edit profile")),
    h("section", { class: "card", "aria-labelledby": "profile-h" }, h("h2", { id: "profile-h" }, "Profile"),
      h("dl", { class: "facts" }, ...facts([
        ["Name", patient.name || "—"], ["Sex", p.sex], ["Birth year", p.birth_year ?? "—"],
        ["Height", `${p.height_m} m`], ["Mass", `${p.mass_kg} kg`], ["Affected side", p.affected_side],
        ["Diagnosis", p.diagnosis || "—"], ["ACL grade", p.acl_grade ?? "—"],
        ["Thigh / shank / foot", [p.thigh_m, p.shank_m, p.foot_m].map((v) => (v ? `${v} m` : "est.")).join(" / ")],
      ]))),
    romSection(p, devices.devices),
    sessionHistory(sessions.items),
    progressSection(progress),
    h("section", { class: "card", "aria-labelledby": "versions-h" }, h("h2", { id: "versions-h" }, "Profile versions"),
      h("ol", {}, ...versions.map((v) => h("li", {}, `v${v.version} · ${new Date(v.changed_at * 1000).toLocaleString()}`)))));
}

function facts(rows) {
  return rows.flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, String(v))]);
}

/** Measured ROM against the device's, and the effective ROM (their intersection), as bars. */
function romSection(profile, devices) {
  const rows = [];
  const seen = new Set();
  for (const device of devices) {
    for (const joint of device.joints) {
      const key = `${device.name}.${joint.name}`;
      if (seen.has(key)) continue;
      seen.add(key);
      const measured = (profile.rom || {})[joint.name];
      const [dlo, dhi] = joint.rom_deg;
      const lo = measured ? Math.max(dlo, measured.min_deg) : dlo;
      const hi = measured ? Math.min(dhi, measured.max_deg) : dhi;
      const scaleLo = Math.min(dlo, measured ? measured.min_deg : dlo) - 10;
      const scaleHi = Math.max(dhi, measured ? measured.max_deg : dhi) + 10;
      const pct = (v) => `${(100 * (v - scaleLo)) / (scaleHi - scaleLo)}%`;
      const bar = (cls, a, b, label) => h("span", { class: `rom ${cls}`, title: label, style: { left: pct(a), width: `calc(${pct(b)} - ${pct(a)})` } });
      rows.push(h("div", { class: "rom-row" },
        h("span", { class: "rom-label" }, `${device.name.replace("_", "–")} ${joint.name}`),
        h("div", { class: "rom-track", role: "img", "aria-label": `${joint.name}: device ${dlo}° to ${dhi}°, ${measured ? `measured ${measured.min_deg}° to ${measured.max_deg}°, ` : ""}effective ${lo}° to ${hi}°` },
          bar("device", dlo, dhi, "device ROM"),
          measured ? bar("measured", measured.min_deg, measured.max_deg, "measured ROM") : null,
          bar("effective", lo, hi, "effective ROM")),
        h("span", { class: "rom-values" }, `effective ${lo.toFixed(0)}°…${hi.toFixed(0)}°`)));
    }
  }
  return h("section", { class: "card", "aria-labelledby": "rom-h" }, h("h2", { id: "rom-h" }, "Range of motion"),
    h("p", { class: "legend" }, h("span", { class: "swatch device" }), "device ",
      h("span", { class: "swatch measured" }), "measured ", h("span", { class: "swatch effective" }), "effective"),
    ...rows);
}

function sessionHistory(items) {
  return h("section", { class: "card", "aria-labelledby": "history-h" }, h("h2", { id: "history-h" }, "Sessions"),
    items.length ? h("table", { class: "list" },
      h("thead", {}, h("tr", {}, ...["#", "When", "Routine", "Legs", "Status", ""].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...items.map((s) => h("tr", {},
        h("td", {}, String(s.id)),
        h("td", {}, new Date(s.created_at * 1000).toLocaleString()),
        h("td", {}, s.routine), h("td", {}, s.legs_run),
        h("td", {}, h("span", { class: `status ${s.status}` }, s.status)),
        h("td", {}, h("a", { href: ["idle", "running", "paused", "starting", "stopping"].includes(s.status) ? `#/sessions/${s.id}/live` : `#/sessions/${s.id}` }, "Open"))))))
      : h("p", {}, "No sessions yet."));
}

function progressSection(progress) {
  const sec = h("section", { class: "card", "aria-labelledby": "progress-h" }, h("h2", { id: "progress-h" }, "Progress"));
  const chart = progress ? progressChart(progress) : null;
  sec.append(chart || h("p", {}, "Progress appears after the first completed session."));
  const rom = progress ? romProgressCharts(progress) : null;
  if (rom) sec.append(h("h3", {}, "Range of motion reached"), rom);
  else if (chart) sec.append(h("p", { class: "hint" }, "No session recorded its ROM reached yet (sessions before this console version have none)."));
  return sec;
}

// -- new session with preview -------------------------------------------------------------
async function newSession(patientId) {
  const [patient, routines, controllers, devices, imported, uploadParams, published] = await Promise.all([
    get(`/patients/${patientId}`), get("/routines"), get("/controllers"), get("/devices"),
    get(`/patients/${patientId}/routines`).catch(() => ({ items: [] })), uploadParameters(), schemas()]);
  const box = errorBox();
  // The patient's imported routines are choices beside the built-in ones ("custom:<id>";
  // the request then says routine "custom" and custom_routine_id).
  const customGroup = h("optgroup", { label: "Imported routines" });
  const customs = new Map();
  const addCustom = (c) => {
    customs.set(c.id, c);
    customGroup.append(h("option", { value: `custom:${c.id}` },
      `${c.name} (imported ${c.source_format}, ${c.device}, ${fmt(c.duration_s)} s)`));
  };
  imported.items.forEach(addCustom);
  const routineSel = h("select", { name: "routine", "data-path": "routine" },
    ...routines.routines.map((r) => h("option", { value: r.name }, r.title)), customGroup);
  const controllerSel = h("select", { name: "controller", "data-path": "controller" },
    ...controllers.controllers.map((c) => h("option", { value: c.name }, `${c.name} — ${c.summary || ""}`)));
  const legsSel = h("select", { name: "legs", "data-path": "legs" },
    ...["right", "left", "both"].map((l) => h("option", { value: l, selected: l === (patient.profile.affected_side || "right") }, l)));
  const deviceSel = h("select", { name: "device", "data-path": "device" },
    ...devices.bridges.map((b) => h("option", { value: b.name }, `${b.name} (${b.kind})`)));
  const paceSel = h("select", { name: "pace", "data-path": "pace" },
    h("option", { value: "realtime" }, "real time"), h("option", { value: "fast" }, "fast (simulator only)"));
  // Their ranges are the server's own (its published session schema).
  const sessionSchema = published.session;
  const sessionSpec = (name, label, unit) => ({ ...specFromSchema(resolveRef(sessionSchema, sessionSchema.properties[name]), unit), label });
  const reps = numberInput({ name: "repetitions", "data-path": "repetitions", value: 2 }, sessionSpec("repetitions", "Repetitions"));
  const duration = numberInput({ name: "duration_s", "data-path": "duration_s" }, sessionSpec("duration_s", "Duration", "s"));
  const gains = h("details", {}, h("summary", {}, "Advanced: controller gains"), h("div", { id: "gains" }));
  const params = h("div", { id: "routine-params" });
  const customOf = () => (routineSel.value.startsWith("custom:") ? customs.get(Number(routineSel.value.slice(7))) : null);
  function syncRoutine() {
    const custom = customOf();
    const r = custom ? routines.routines.find((x) => x.device === custom.device) : routines.routines.find((x) => x.name === routineSel.value);
    controllerSel.value = r.default_controller;
    // A custom routine lasts as long as its table (times repetitions, default 1). A two-leg
    // table (legs "both") drives both legs or either one; a one-leg table drives one leg.
    duration.disabled = Boolean(custom);
    const twoLeg = Boolean(custom && custom.legs === "both");
    if (custom) {
      duration.value = "";
      reps.value = 1;
      if (twoLeg && patient.profile.affected_side === "both") legsSel.value = "both";
      else if (!twoLeg && legsSel.value === "both") legsSel.value = patient.profile.affected_side === "left" ? "left" : "right";
    }
    params.replaceChildren(h("p", { class: "hint" }, custom
      ? `Imported routine “${custom.name}”: device ${custom.device}; joints ${custom.joints.join(", ")}; ${custom.n_samples} rows at ${fmt(custom.rate_hz)} Hz, ${fmt(custom.duration_s)} s a play; played as recorded on ${twoLeg ? "each leg from its own columns" : "one leg"}`
      : `Device: ${r.device}; joints ${r.joints.join(", ")}`));
    syncGains();
  }
  // Advanced gains, editable: each starts at the catalogue's default and is sent only once
  // edited (it then gets its data-path), so the server's own defaults (some set by rule
  // from the patient) stand for every gain left alone.
  function syncGains() {
    const c = controllers.controllers.find((x) => x.name === controllerSel.value);
    const list = h("div", { class: "grid" });
    for (const g of (c && c.gains) || []) {
      const id = `f-gain-${g.name}`;
      const many = Array.isArray(g.default);
      const unitName = g.unit || undefined;
      const input = typeof g.default === "boolean"
        ? h("input", { id, type: "checkbox", checked: g.default })
        : numberInput({ id, value: many ? g.default.join(", ") : g.default },
          { kind: many ? "list" : "number", label: g.name, unit: unitName, min: g.min ?? undefined, max: g.max ?? undefined });
      const mark = () => { input.dataset.path = `gains.${g.name}`; };
      input.addEventListener("input", mark);
      input.addEventListener("change", mark);
      const unit = g.unit ? ` [${g.unit}]` : "";
      list.append(labelled(`${g.name}${unit}`, input, `${g.doc || ""}${g.min !== undefined ? ` · range ${g.min} … ${g.max}` : ""}${many ? " · one per joint, comma-separated" : ""}`));
    }
    gains.querySelector("#gains").replaceChildren(list);
  }
  routineSel.addEventListener("change", syncRoutine);
  controllerSel.addEventListener("change", syncGains);
  const previewOut = h("section", { class: "card", id: "preview", "aria-live": "polite" }, h("h2", {}, "Preview"),
    h("p", {}, "Run a preview: the exact configuration simulated on the patient's model."));
  const previewBtn = h("button", { type: "button", id: "preview-button" }, "Preview");
  const startSim = h("button", { type: "submit", class: "primary", id: "start-button" }, "Start");
  const form = h("form", { class: "card", id: "session-form" }, title(`New session for ${patient.code}`),
    h("div", { class: "grid" },
      labelled("Routine", routineSel), labelled("Legs", legsSel), labelled("Controller", controllerSel),
      labelled("Device", deviceSel), labelled("Pace", paceSel),
      labelled("Repetitions", reps, "cycles; or give a duration"), labelled("Duration [s]", duration, "overrides repetitions")),
    params, gains, box, h("div", { class: "actions" }, previewBtn, startSim));
  let passedHash = null;
  // The request's body, or null when a number field does not read (each refusal shown at
  // its field unless quiet): nothing is sent then.
  const body = (quiet = false) => {
    const { values, ok } = collect(form, quiet);
    if (!ok) return null;
    const out = { patient_id: patientId, ...values };
    const custom = customOf();
    if (custom) {
      out.routine = "custom";
      out.custom_routine_id = custom.id;
      delete out.duration_s;
    }
    return out;
  };
  function syncStart() {
    const hardware = deviceSel.value !== "sim";
    const now = body(true);
    const ok = !hardware || (now !== null && passedHash === JSON.stringify(now));
    startSim.disabled = !ok;
    startSim.textContent = hardware ? "Start on hardware" : "Start simulated session";
    startSim.title = ok ? "" : "a hardware start needs a passing preview of this exact configuration";
  }
  form.addEventListener("change", syncStart);
  previewBtn.addEventListener("click", async () => {
    box.hidden = true; clearFieldErrors(form);
    const sent = body();
    if (sent === null) return;
    previewBtn.disabled = true; previewBtn.textContent = "Previewing…";
    try {
      const res = await post("/sessions/preview", sent);
      passedHash = res.passed ? JSON.stringify(sent) : null;
      renderPreview(previewOut, res);
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      showError(box, err);
    } finally {
      previewBtn.disabled = false; previewBtn.textContent = "Preview"; syncStart();
    }
  });
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    box.hidden = true; clearFieldErrors(form);
    const sent = body();
    if (sent === null) return;
    startSim.disabled = true;
    try {
      // Created idle; the heartbeat runs before the start command, so a start never waits
      // for the live page to load (the loop faults after 1 s without a heartbeat). Starting
      // at once matters too: an unpowered simulated leg left idle swings, and a start from
      // a moving leg is refused or trips the tracking limit.
      const s = await post("/sessions", { ...sent, start: false });
      startHeartbeat(s.id);
      await post(`/sessions/${s.id}/start`);
      location.hash = `#/sessions/${s.id}/live`;
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      showError(box, err);
      syncStart();
    }
  });
  syncRoutine();
  syncStart();
  const upload = uploadForm(patientId, routines.custom, uploadParams, (row) => {
    addCustom(row);
    routineSel.value = `custom:${row.id}`;
    syncRoutine();
    syncStart();
  });
  show(form, previewOut, upload);
}

/** The custom-routine upload's query parameters as the server publishes them (its OpenAPI
 * document: the device, format and side enums), so a side the server learns (e.g. both
 * legs of a .mot) appears here without a console change; the values known today if the
 * document cannot be read. */
async function uploadParameters() {
  const known = { device: ["knee_ankle", "gait_hip_knee"], format: ["csv", "mot"], side: ["r", "l"] };
  try {
    const doc = await fetch("/openapi.json", { credentials: "same-origin" }).then((r) => (r.ok ? r.json() : null));
    const op = doc && doc.paths["/api/v1/patients/{patient_id}/routines"] && doc.paths["/api/v1/patients/{patient_id}/routines"].post;
    const out = { ...known };
    for (const p of (op && op.parameters) || []) {
      if (!(p.name in known)) continue;
      const schema = p.schema || {};
      const choices = schema.enum || ((schema.anyOf || []).find((x) => x.enum) || {}).enum;
      if (choices && choices.length) out[p.name] = choices;
    }
    return out;
  } catch (err) {
    return known;
  }
}

const SIDE_WORDS = { r: "right leg (…_r columns)", l: "left leg (…_l columns)", both: "both legs (…_r and …_l columns)" };

/** Import a custom routine for the patient: the file (CSV or OpenSim .mot) is sent as it
 * is, judged by the server for this patient; a refusal is shown at its field (the file's
 * line and column for what is in the file) and nothing is stored. */
function uploadForm(patientId, custom, choices, onStored) {
  const file = h("input", { type: "file", name: "file", id: "f-upload-file", accept: ".csv,.mot,.txt,text/csv,text/plain" });
  const name = h("input", { type: "text", name: "name", id: "f-upload-name", maxlength: 120, required: true, autocomplete: "off" });
  const device = h("select", { name: "device", id: "f-upload-device" },
    ...choices.device.map((d) => h("option", { value: d }, d.replace("_", "–"))));
  const format = h("select", { name: "format", id: "f-upload-format" },
    ...choices.format.map((f) => h("option", { value: f }, f === "mot" ? "OpenSim .mot" : f.toUpperCase())));
  const side = h("select", { name: "side", id: "f-upload-side" }, h("option", { value: "" }, "the affected side (default)"),
    ...choices.side.map((v) => h("option", { value: v }, SIDE_WORDS[v] || v)));
  // What the server will check, from its own declaration (GET /routines: custom).
  const num = (v) => String(Number(v.toPrecision(3)));
  const unit = (p) => (p.unit ? ` ${p.unit}` : "");
  const limits = ((custom && custom.parameters) || []).filter((p) => p.name !== "repetitions" && (p.min !== null || p.max !== null))
    .map((p) => {
      const range = p.min !== null && p.max !== null && p.min !== 0 ? `${num(p.min)}–${num(p.max)}${unit(p)}`
        : p.max !== null ? `at most ${num(p.max)}${unit(p)}` : `at least ${num(p.min)}${unit(p)}`;
      return `${p.name.replaceAll("_", " ")} ${range}`;
    }).join(", ");
  const status = h("p", { role: "status", id: "upload-status" });
  const box = errorBox();
  const submit = h("button", { type: "submit", id: "upload-button" }, "Upload and check");
  const form = h("form", { class: "card", id: "upload-form", "aria-labelledby": "upload-h", novalidate: true },
    h("h2", { id: "upload-h" }, "Import a custom routine"),
    h("p", { class: "hint" }, "CSV: a time column (t or time [s]) and one column per joint of the device, named with its unit (knee [deg], ankle [deg] on the knee–ankle device; hip [deg], knee [deg] on the hip–knee one); clinical angles. ",
      "OpenSim .mot: gait2392 names and signs, inDegrees in the header. ",
      "The server checks it for this patient and keeps it only if it passes",
      limits ? ` (${limits}; uniform steps)` : "", ": it must fit the effective ROM as recorded, never scaled."),
    h("div", { class: "grid" },
      labelled("Routine file (CSV or OpenSim .mot)", file),
      labelled("Name", name),
      labelled("Device", device, "whose two joints the file gives"),
      labelled("Format", format, "set from the file's name"),
      labelled("Side (.mot)", side, "whose columns a .mot is read from")),
    box, h("div", { class: "actions" }, submit), status);
  file.addEventListener("change", () => {
    const f = file.files[0];
    if (!f) return;
    if (/\.mot$/i.test(f.name) && choices.format.includes("mot")) format.value = "mot";
    else if (/\.(csv|txt)$/i.test(f.name)) format.value = "csv";
    if (!name.value) name.value = f.name.replace(/\.[^.]+$/, "");
  });
  const syncSide = () => { side.disabled = format.value !== "mot"; };
  format.addEventListener("change", syncSide);
  file.addEventListener("change", syncSide);
  syncSide();
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    for (const el of form.querySelectorAll(".field-error")) { delete el.dataset.line; delete el.dataset.column; }
    box.hidden = true; status.textContent = "";
    const f = file.files[0];
    if (!f) { setFieldError(file, "choose a CSV or .mot file"); file.focus(); return; }
    const query = new URLSearchParams({ name: name.value.trim(), device: device.value, format: format.value });
    if (!name.value.trim()) query.delete("name");
    if (format.value === "mot" && side.value) query.set("side", side.value);
    submit.disabled = true; submit.textContent = "Checking…";
    try {
      const row = await upload(`/patients/${patientId}/routines?${query}`, await f.text(),
        format.value === "csv" ? "text/csv" : "text/plain");
      status.textContent = `Imported “${row.name}” (${row.n_samples} rows, ${fmt(row.duration_s)} s): selected as the session's routine above.`;
      status.className = "ok";
      form.reset(); syncSide();
      onStored(row);
    } catch (err) {
      status.className = "";
      if (!(err instanceof ApiError) || !Array.isArray(err.detail)) { showError(box, err); return; }
      let first = null;
      for (const item of err.detail) {
        const loc = item.loc || [];
        const input = loc[0] === "query" ? form.querySelector(`[name="${CSS.escape(String(loc[1]))}"]`)
          : loc[0] === "body" ? file : null;
        if (!input) { showError(box, err); continue; }
        // What is wrong in the file is shown at the file's field with its line and column.
        const [, line, column] = loc[1] === "line" ? [null, loc[2], loc[3]] : [];
        const where = line !== undefined ? `line ${line}${column !== undefined ? `, column “${column}”` : ""}` : "";
        const msg = where && !item.msg.includes(`line ${line}`) ? `${where}: ${item.msg}` : item.msg;
        setFieldError(input, msg);
        const errEl = document.getElementById(`${input.id}-error`);
        if (errEl && line !== undefined) { errEl.dataset.line = line; if (column !== undefined) errEl.dataset.column = column; }
        first = first || input;
      }
      if (first) first.focus();
    } finally {
      submit.disabled = false; submit.textContent = "Upload and check";
    }
  });
  return form;
}

function renderPreview(out, res) {
  const rows = Object.entries(res.joints || {}).map(([joint, j]) => h("tr", {},
    h("th", { scope: "row" }, joint),
    h("td", { class: j.torque_use > 1 ? "error" : "" }, fmt(j.peak_torque_nm)),
    h("td", {}, `${fmt(j.patient_cap_nm)} (actuator ${fmt(j.actuator_limit_nm)})`),
    h("td", {}, `${(j.reached_deg || []).map(fmt).join(" … ")} of ${(j.effective_rom_deg || []).map(fmt).join(" … ")}`),
    h("td", {}, `${fmt(j.tracking_rms_deg)} (max ${fmt(j.tracking_max_deg)})`)));
  out.replaceChildren(...[h("h2", {}, "Preview"),
    h("p", { class: res.passed ? "ok" : "error", id: "preview-result" }, res.passed ? "Passed: within the actuator and patient limits." : "Did not pass."),
    res.bilateral_note ? h("p", { class: "hint" }, res.bilateral_note) : null,
    h("table", { class: "list" }, h("thead", {}, h("tr", {}, ...["Joint", "Peak torque [N·m]", "Cap [N·m]", "Reached of effective ROM [°]", "Tracking RMS [°]"].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, ...rows)),
    res.violations && res.violations.length ? h("ul", { class: "violations" }, ...res.violations.map((v) => h("li", {}, v.message || JSON.stringify(v)))) : null].filter(Boolean));
}

function fmt(v) {
  if (v === undefined || v === null) return "—";
  if (typeof v === "number") return Math.abs(v) >= 100 ? v.toFixed(0) : v.toFixed(2);
  return String(v);
}

// -- live session -------------------------------------------------------------------------
async function liveSession(id) {
  const s = await get(`/sessions/${id}`);
  const joints = jointNames(s);
  const state = h("output", { id: "state", class: `state ${s.status}`, "aria-live": "assertive" }, s.live ? s.live.state : s.status);
  const timeLeft = h("output", { id: "time-left" }, "—");
  const health = h("output", { id: "loop-health" }, "—");
  const alarms = h("ul", { id: "alarms", "aria-live": "assertive" });
  const send = async (command) => {
    try {
      // The state shown comes from the live socket only: a command's reply carries the
      // state at the moment it was sent, which can arrive after the socket's newer one.
      await post(`/sessions/${id}/${command}`);
    } catch (err) {
      alarms.prepend(h("li", { class: "error" }, `${command}: ${err.message}`));
    }
  };
  const setState = (value) => {
    state.textContent = value; state.className = `state ${value}`;
    start.hidden = value !== "idle";
    const st = window.exoStats;
    if (value === "estopped" && st.estopPressedAt && st.estopShownAfterMs === null) {
      st.estopShownAfterMs = performance.now() - st.estopPressedAt;
    }
  };
  const estop = h("button", { type: "button", class: "estop", id: "estop", "aria-keyshortcuts": "Escape" }, "E-STOP (Esc)");
  const start = h("button", { type: "button", id: "start", class: "primary" }, "Start");
  start.addEventListener("click", () => send("start"));
  const pause = h("button", { type: "button", id: "pause" }, "Pause");
  const resume = h("button", { type: "button", id: "resume" }, "Resume");
  const stop = h("button", { type: "button", id: "stop" }, "Stop");
  estop.addEventListener("click", () => pressEstop());
  // When E-STOP was pressed and how long the page took to show it (tests, bench live).
  const pressEstop = () => {
    window.exoStats.estopPressedAt = performance.now();
    window.exoStats.estopShownAfterMs = null;
    if (heart.worker && heart.id === id) heart.worker.postMessage({ estop: true });
    send("estop");
  };
  pause.addEventListener("click", () => send("pause"));
  resume.addEventListener("click", () => send("resume"));
  stop.addEventListener("click", () => send("stop"));
  const onKey = (ev) => { if (ev.key === "Escape") { ev.preventDefault(); pressEstop(); } };
  document.addEventListener("keydown", onKey);
  leaving.push(() => document.removeEventListener("keydown", onKey));
  const controls = h("div", { class: "controls", role: "toolbar", "aria-label": "Session controls" }, estop, start, pause, resume, stop,
    h("a", { class: "button", href: `#/sessions/${id}` }, "Summary"));
  const view = h("iframe", { id: "view3d", title: "3D view: measured leg (solid) and desired pose (ghost)", src: `/viewer/live-${id}/` });
  const charts = new LiveCharts(joints, s.legs_run === "both" ? ["left", "right"] : [s.legs_run || "right"]);
  show(controls, title(`Session ${id} · ${s.routine} · ${s.legs_run}`),
    s.bilateral_note ? h("p", { class: "hint" }, s.bilateral_note) : null,
    h("dl", { class: "facts status-line" }, h("dt", {}, "State"), h("dd", {}, state), h("dt", {}, "Time left"), h("dd", {}, timeLeft),
      h("dt", {}, "Loop timing"), h("dd", {}, health)),
    h("div", { class: "live-grid" }, h("div", { class: "view" }, view), charts.element),
    h("section", { class: "card", "aria-labelledby": "alarms-h" }, h("h2", { id: "alarms-h" }, "Alarms and events"), alarms));
  charts.mount();
  leaving.push(() => charts.stop());
  const planned = s.config ? (s.config.session || s.config) : {};
  // Session time runs from the loop's start: the routine plus its lead-in and lead-out.
  const duration = planned.duration ? (planned.lead_in || 0) + planned.duration + (planned.lead_out || 0) : null;
  // The heartbeat keeps a real-time session running: closing the tab stops the leg safely.
  // It runs on a worker thread over two paths of its own (see heartbeat-worker.js), not on
  // this page's thread, which the 3D view and the charts can hold.
  const ws = new WebSocket(liveSocketUrl(id));
  startHeartbeat(id, (status) => { health.textContent = `heartbeat failing (HTTP ${status})`; });
  leaving.push(stopHeartbeat);
  leaving.push(() => ws.close());
  setState(state.textContent);
  let worstLate = 0;
  ws.addEventListener("message", (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "state") {
      setState(msg.state);
      if (msg.fault && msg.fault !== "none") alarms.prepend(h("li", { class: "error" }, `t = ${fmt(msg.t)} s: fault ${msg.fault}`));
    }
    else if (msg.type === "alarm") alarms.prepend(h("li", { class: "error" }, `t = ${fmt(msg.t)} s: ${msg.fault || msg.message || "alarm"}`));
    else if (msg.type === "event") alarms.prepend(h("li", {}, `${msg.kind || "event"} ${JSON.stringify(msg.detail || {})}`));
    else if (msg.type === "samples") {
      charts.push(msg);
      const late = Math.max(...msg.lateness);
      worstLate = Math.max(worstLate * 0.99, late);
      health.textContent = `worst lateness ${(worstLate * 1e3).toFixed(2)} ms`;
      health.className = worstLate > 1e-3 ? "warn" : "ok";
      const t = msg.t.at(-1);
      const total = msg.duration ?? duration;
      timeLeft.textContent = total ? `${Math.max(0, total - t).toFixed(0)} s` : `t = ${t.toFixed(1)} s`;
    }
  });
  ws.addEventListener("close", (ev) => { if (ev.code === 1008) alarms.prepend(h("li", { class: "error" }, `live view refused: ${ev.reason}`)); });
}

// The heartbeat that keeps a real-time session running, on a worker thread. It lives
// while the live page is shown (and across the hop from "new session" to it).
const heart = { id: null, worker: null };

function startHeartbeat(id, onFailure) {
  if (heart.id !== id) {
    stopHeartbeat();
    heart.id = id;
    heart.worker = new Worker("/heartbeat-worker.js");
    heart.worker.postMessage({ sessionId: id, csrf: sessionStorage.getItem("exo_csrf"), periodMs: 200 });
  }
  heart.worker.onmessage = (ev) => {
    window.exoStats.heartbeat = ev.data.stats;
    if (!ev.data.ok && ev.data.status !== 409 && onFailure) onFailure(ev.data.status);
  };
}

function stopHeartbeat() {
  if (heart.worker) heart.worker.terminate();
  heart.id = null;
  heart.worker = null;
}

function jointNames(session) {
  // A custom routine's session names the routine of its device in its configuration.
  const planned = session.config ? (session.config.session || session.config) : {};
  return (planned.routine || session.routine) === "gait" ? ["hip", "knee"] : ["knee", "ankle"];
}

// -- summary, report, export ---------------------------------------------------------------
async function summary(id) {
  const [s, events] = await Promise.all([get(`/sessions/${id}`), get(`/sessions/${id}/events`)]);
  const patient = await get(`/patients/${s.patient_id}`);
  const notes = h("textarea", { name: "notes", id: "f-notes", rows: 4 }, s.notes || "");
  const score = (name, id, label) => numberInput({ name, id, "data-path": name, value: s[name] ?? "" },
    { kind: "integer", label, min: 0, max: 10 });
  const pain = score("pain_score", "f-pain", "Pain");
  const comfort = score("comfort_score", "f-comfort", "Comfort");
  const saved = h("span", { role: "status" });
  const form = h("form", { class: "card no-print-controls", novalidate: true }, h("h2", {}, "Notes"),
    labelled("Therapist notes", notes), labelled("Pain (0–10)", pain), labelled("Comfort (0–10)", comfort),
    h("button", { type: "submit" }, "Save notes"), saved);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    saved.textContent = "";
    const { values, ok } = collect(form);
    if (!ok) return;
    // An emptied score is left out of the change: the stored one stays.
    const body = { notes: notes.value, ...values };
    try {
      await patch(`/sessions/${id}`, body);
      saved.textContent = "Saved.";
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      saved.textContent = err.message;
    }
  });
  show(
    h("div", { class: "toolbar no-print" },
      h("button", { type: "button", id: "print", onclick: () => window.print() }, "Print report"),
      h("a", { class: "button", href: `#/sessions/${id}/replay` }, "Replay"),
      h("a", { class: "button", href: `#/patients/${s.patient_id}` }, "Patient")),
    h("article", { class: "report" },
      title(`Session report ${id}`),
      h("dl", { class: "facts" }, ...facts([
        ["Patient", patient.code], ["Routine", s.routine], ["Legs", s.legs_run], ["Controller", (s.config.session || s.config).controller || "—"],
        ["Device", s.device], ["Pace", s.pace], ["Status", s.status], ["Stop category", s.stop_category || "—"],
        ["Fault", s.fault_message || s.fault || "none"], ["Skipped periods", s.skipped_periods ?? "—"],
        ["Started", s.started_at ? new Date(s.started_at * 1000).toLocaleString() : "—"],
        ["Software", s.software_version]])),
      metricsTable(s.metrics),
      h("section", {}, h("h2", {}, "Events"), h("ol", { class: "events" }, ...events.map((e) =>
        h("li", {}, `${e.t !== null && e.t !== undefined ? `${e.t.toFixed(2)} s · ` : ""}${e.kind} ${Object.keys(e.detail || {}).length ? JSON.stringify(e.detail) : ""}`)))),
      h("section", { class: "exports no-print" }, h("h2", {}, "Export"),
        h("ul", {}, ...[["csv", "CSV (units in headers, angles in degrees)"], ["mcap", "MCAP (Foxglove)"], ["mot", "OpenSim .mot"], ["bundle", "De-identified research bundle"]]
          .map(([k, label]) => h("li", {}, h("a", { href: exportUrl(id, k), id: `export-${k}`, download: "" }, label)))))),
    form);
}

function metricsTable(metrics) {
  if (!metrics) return h("p", {}, "No metrics recorded.");
  const rows = [];
  const walk = (prefix, obj) => {
    for (const [k, v] of Object.entries(obj)) {
      if (v && typeof v === "object" && !Array.isArray(v)) walk(prefix ? `${prefix} · ${k}` : k, v);
      else rows.push(h("tr", {}, h("th", { scope: "row" }, prefix ? `${prefix} · ${k}` : k), h("td", {}, Array.isArray(v) ? v.map(fmt).join(", ") : fmt(v))));
    }
  };
  walk("", metrics);
  return h("section", {}, h("h2", {}, "Metrics"), h("table", { class: "list metrics" }, h("tbody", {}, ...rows.slice(0, 80))));
}

// -- replay and compare ---------------------------------------------------------------------
async function replay(id) {
  let viewError = null;
  const s = await get(`/sessions/${id}`);
  const others = (await get(`/sessions?patient_id=${s.patient_id}&limit=100`)).items.filter((x) => x.id !== id);
  const data = await get(`/sessions/${id}/samples?every=10&channels=t,q_deg,q_ref_deg,tau`);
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
    ...others.map((o) => h("option", { value: o.id }, `session ${o.id} (${o.routine}, ${o.status})`)));
  const charts = replayCharts(joints, data.legs[legs[0]]);
  let timer = null;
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
    }, 50);
  });
  leaving.push(() => timer && clearInterval(timer));
  // Compare: the other session's measured angle overlaid on the charts (same session
  // time, same leg when it has it), and both sessions' figures side by side.
  const compareOut = h("section", { id: "compare-out", class: "card", "aria-live": "polite", hidden: true });
  compareSel.addEventListener("change", async () => {
    if (!compareSel.value) { charts.compare(null); compareOut.hidden = true; return; }
    const otherId = Number(compareSel.value);
    const [other, otherRow] = await Promise.all([
      get(`/sessions/${otherId}/samples?every=10&channels=t,q_deg,q_ref_deg,tau`), get(`/sessions/${otherId}`)]);
    const otherLeg = other.legs[legs[0]] ? legs[0] : Object.keys(other.legs)[0];
    charts.compare(other.legs[otherLeg]);
    compareOut.replaceChildren(h("h2", {}, `Session ${id} beside session ${otherId}`),
      h("p", { class: "hint" }, `Charts: session ${otherId}'s measured ${otherLeg} leg overlaid (“compared session”) on session ${id}'s ${legs[0]} leg, at the same session time.`),
      compareTable(joints, [s, otherRow]));
    compareOut.hidden = false;
  });
  show(title(`Replay of session ${id}`),
    viewError ? h("p", { class: "error", role: "alert" }, `3D replay unavailable: ${viewError.message}`) : null,
    h("div", { class: "controls", role: "toolbar", "aria-label": "Replay controls" }, play, speed, scrub, clock, compareSel,
      h("a", { class: "button", href: `#/sessions/${id}` }, "Summary")),
    h("div", { class: "live-grid" }, h("div", { class: "view" }, frame), charts.element), compareOut);
  charts.mount();
  leaving.push(() => view && viewerPost(`/viewer/${view.view}/close`).catch(() => null));
}

/** Two sessions' figures side by side: per joint (and leg) tracking error and peak torque,
 * then the session's length and the patient's scores. */
function compareTable(joints, sessions) {
  const perJoint = sessions.map((x) => ((x.metrics || {}).joints) || {});
  const keys = [...new Set(perJoint.flatMap((m) => Object.keys(m)))].sort();
  const length = (x) => (x.started_at && x.ended_at ? `${((x.ended_at - x.started_at) / 60).toFixed(1)} min` : "—");
  const rows = [
    ["Routine", ...sessions.map((x) => `${x.routine} · ${x.legs_run}`)],
    ["Status", ...sessions.map((x) => x.status)],
    ["Length", ...sessions.map(length)],
    ...keys.flatMap((k) => [
      [`${k} tracking RMS [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].rmse_deg))],
      [`${k} max error [°]`, ...perJoint.map((m) => fmt(m[k] && m[k].max_abs_deg))],
      [`${k} peak torque [N·m]`, ...perJoint.map((m) => fmt(m[k] && m[k].torque_peak))]]),
    ["Pain (0–10)", ...sessions.map((x) => fmt(x.pain_score))],
    ["Comfort (0–10)", ...sessions.map((x) => fmt(x.comfort_score))],
  ];
  return h("table", { class: "list", id: "compare-table" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Figure"), ...sessions.map((x) => h("th", { scope: "col" }, `Session ${x.id}`)))),
    h("tbody", {}, ...rows.map(([label, ...cells]) => h("tr", {}, h("th", { scope: "row" }, label), ...cells.map((c) => h("td", {}, c))))));
}
