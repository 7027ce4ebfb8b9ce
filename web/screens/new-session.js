// A new session for a patient, with its preview (#/patients/<id>/new-session): a hardware
// start needs a passing preview of the exact configuration.
import { ApiError, get, post } from "../api.js";
import { clearFieldErrors, h, numberInput, resolveRef, showFieldErrors, specFromSchema } from "../dom.js";
import { bridgeOption, bridgePortsText, controllerChoice, fmt } from "../format.js";
import { startHeartbeat } from "../heartbeat.js";
import { schemas } from "../schemas.js";
import { collect } from "../components/collect.js";
import { gainsEditor } from "../components/gains-editor.js";
import { errorBox, labelled, show, showError, title } from "../components/page.js";
import { previewPanel, renderPreview, showPreviewRefused, showPreviewRunning, showPreviewStale } from "../components/preview-panel.js";
import { uploadForm, uploadParameters } from "../components/upload-form.js";

export async function render(root, { patientId }) {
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
  // Each controller by its name and the summary's first words; its whole summary under
  // the box (a select as wide as a paragraph-long option would not fit any screen).
  const controllerSel = h("select", { name: "controller", "data-path": "controller" },
    ...controllers.controllers.map((c) => h("option", { value: c.name, title: c.summary || "" }, controllerChoice(c))));
  const controllerHint = h("span", { class: "hint", id: "controller-summary" });
  const showControllerSummary = () => {
    const c = controllers.controllers.find((x) => x.name === controllerSel.value);
    controllerHint.textContent = c && c.summary ? c.summary : "";
  };
  const legsSel = h("select", { name: "legs", "data-path": "legs" });
  const deviceSel = h("select", { name: "device", "data-path": "device" },
    ...devices.bridges.map((b) => h("option", { value: b.name }, bridgeOption(b))));
  const deviceHint = h("p", { class: "hint", id: "device-ports" });
  // Only the legs the chosen device drives: both on the simulator, one on a one-leg
  // device (the knee–ankle hardware and the emulated rig); the patient's side by default.
  const bridgeOf = () => devices.bridges.find((b) => b.name === deviceSel.value);
  function syncLegs(wanted = legsSel.value || patient.profile.affected_side || "right") {
    const custom = customOf();
    const offered = legsOffered(bridgeOf(), custom);
    const pick = offered.includes(wanted) ? wanted : oneLeg(patient.profile.affected_side, wanted);
    legsSel.replaceChildren(...offered.map((l) => h("option", { value: l, selected: l === pick }, l)));
    legsSel.value = pick;
  }
  const paceSel = h("select", { name: "pace", "data-path": "pace" },
    h("option", { value: "realtime" }, "real time"), h("option", { value: "fast" }, "fast (simulator only)"));
  // Their ranges are the server's own (its published session schema).
  const sessionSchema = published.session;
  const sessionSpec = (name, label, unit) => ({ ...specFromSchema(resolveRef(sessionSchema, sessionSchema.properties[name]), unit), label });
  const reps = numberInput({ name: "repetitions", "data-path": "repetitions" }, sessionSpec("repetitions", "Repetitions"));
  const duration = numberInput({ name: "duration_s", "data-path": "duration_s" }, sessionSpec("duration_s", "Duration", "s"));
  const gains = gainsEditor(controllers.controllers);
  const params = h("div", { id: "routine-params" });
  const customOf = () => (routineSel.value.startsWith("custom:") ? customs.get(Number(routineSel.value.slice(7))) : null);
  function syncRoutine() {
    const custom = customOf();
    const r = custom ? routines.routines.find((x) => x.device === custom.device) : routines.routines.find((x) => x.name === routineSel.value);
    controllerSel.value = r.default_controller;
    // Repetitions as the server would default them: the profile's for the ACL routine,
    // the routine's declared default otherwise (a custom routine: played once).
    reps.value = custom ? 1 : defaultRepetitions(r, patient.profile);
    // A custom routine lasts as long as its table (times repetitions, default 1). A two-leg
    // table (legs "both") drives both legs or either one; a one-leg table drives one leg.
    duration.disabled = Boolean(custom);
    const twoLeg = Boolean(custom && custom.legs === "both");
    if (custom) {
      duration.value = "";
      syncLegs(twoLeg && patient.profile.affected_side === "both" ? "both" : undefined);
    } else syncLegs();
    params.replaceChildren(h("p", { class: "hint" }, custom
      ? `Imported routine “${custom.name}”: device ${custom.device}; joints ${custom.joints.join(", ")}; ${custom.n_samples} rows at ${fmt(custom.rate_hz)} Hz, ${fmt(custom.duration_s)} s a play; played as recorded on ${twoLeg ? "each leg from its own columns" : "one leg"}`
      : `Device: ${r.device}; joints ${r.joints.join(", ")}`));
    gains.show(controllerSel.value);
    showControllerSummary();
  }
  routineSel.addEventListener("change", syncRoutine);
  // The legs the user chose stand when a device change takes "both" away and gives it back.
  let chosenLegs = null;
  legsSel.addEventListener("change", () => { chosenLegs = legsSel.value; });
  const showDevicePorts = () => { deviceHint.textContent = bridgePortsText(bridgeOf() || {}); };
  deviceSel.addEventListener("change", () => { syncLegs(chosenLegs || undefined); showDevicePorts(); });
  showDevicePorts();
  controllerSel.addEventListener("change", () => { gains.show(controllerSel.value); showControllerSummary(); });
  const previewOut = previewPanel();
  const previewBtn = h("button", { type: "button", id: "preview-button" }, "Preview");
  const startSim = h("button", { type: "submit", class: "primary", id: "start-button" }, "Start");
  const form = h("form", { class: "card", id: "session-form" }, title(`New session for ${patient.code}`),
    h("div", { class: "grid fit-content" },
      labelled("Routine", routineSel), labelled("Legs", legsSel), withHint(labelled("Controller", controllerSel), controllerHint),
      withHint(labelled("Device", deviceSel), deviceHint), labelled("Pace", paceSel),
      labelled("Repetitions", reps, "cycles; or give a duration"), labelled("Duration [s]", duration, "overrides repetitions")),
    params, gains.element, box, h("div", { class: "actions" }, previewBtn, startSim));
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
  // Any change of an input (the device, the legs, a number, a gain) clears the preview's
  // verdict: it was for another configuration. The hardware start then waits for a new
  // preview, and a preview still running when it changed is not taken for this one.
  let previewShown = false;
  let edits = 0;
  const configurationChanged = () => {
    edits += 1;
    if (passedHash !== null || previewShown) {
      passedHash = null;
      previewShown = false;
      showPreviewStale(previewOut);
    }
    syncStart();
  };
  form.addEventListener("input", configurationChanged);
  form.addEventListener("change", configurationChanged);
  previewBtn.addEventListener("click", async () => {
    box.hidden = true; clearFieldErrors(form);
    const sent = body();
    if (sent === null) return;
    // An earlier result does not stand for this configuration: cleared before it is sent.
    passedHash = null;
    previewShown = false;
    showPreviewRunning(previewOut);
    previewBtn.disabled = true; previewBtn.textContent = "Previewing…";
    const asked = edits;
    try {
      const res = await post("/sessions/preview", sent);
      if (asked !== edits) {
        showPreviewStale(previewOut);
        return;
      }
      passedHash = res.passed ? JSON.stringify(sent) : null;
      previewShown = true;
      renderPreview(previewOut, res);
    } catch (err) {
      if (err instanceof ApiError) showFieldErrors(form, err.fieldErrors());
      previewShown = true;
      showPreviewRefused(previewOut, err);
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
      // a moving leg is refused or trips the tracking limit. The live page takes the
      // heartbeat over (heartbeat.js), so this screen's cleanup leaves it running.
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
    configurationChanged();
  });
  show(root, form, previewOut, upload);
  return () => {};
}

/** A labelled field with a hint of its own under the input (its text set later). */
function withHint(field, hint) {
  field.querySelector(".field-error").before(hint);
  const input = field.querySelector("select, input");
  input.setAttribute("aria-describedby", `${hint.id} ${input.getAttribute("aria-describedby") || ""}`.trim());
  return field;
}

/** The legs a session on ``bridge`` may run (GET /devices' bridge; its ``legs`` when it
 * declares them): all three on the simulator, one leg on any other bridge (one leg's
 * device); one leg for a one-leg custom routine. */
export function legsOffered(bridge, custom) {
  const all = bridge && bridge.legs ? bridge.legs : (!bridge || bridge.kind === "simulator" ? ["right", "left", "both"] : ["right", "left"]);
  return custom && custom.legs !== "both" ? all.filter((l) => l !== "both") : all;
}

/** One leg for a one-leg device: the wanted one, else the patient's affected side, else right. */
const oneLeg = (affected, wanted) => ([wanted, affected].find((l) => l === "left" || l === "right") || "right");

/** The repetitions a routine runs by default for this patient (the server's rule: the
 * profile's ACL repetitions for the ACL routine; the routine's declared default else). */
export function defaultRepetitions(routine, profile) {
  if (routine.name === "acl" && profile.acl_repetitions) return profile.acl_repetitions;
  const p = (routine.parameters || []).find((x) => x.name === "repetitions");
  return p ? p.default : "";
}
