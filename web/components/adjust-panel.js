// Changing the routine during a session (screens/live.js): the gait period and amplitude, or
// the ACL repetition's duration and excursion, from the next cycle on. The form shows the
// settings as they run now; "Apply from next cycle" sends only what changed; the server
// checks, previews and answers with the cycle it applies from, or names the field refused.
import { ApiError, post } from "../api.js";
import { adjustFields, adjustRequest, adjustedText, formField } from "../adjust-text.js";
import { h } from "../dom.js";
import { PAGE_ID } from "../heartbeat.js";

/** The panel for session ``id``: ``update(snapshot)`` with each state message (its
 * ``settings``, whether this page controls it and why ``adjust`` would be refused now),
 * ``adjusted(msg)`` with the live socket's ``adjusted`` message. */
export function adjustPanel(id) {
  const form = h("form", { id: "adjust", class: "adjust", novalidate: true });
  const fieldset = h("fieldset", {}, h("legend", {}, "Adjust from the next cycle"));
  const rows = h("div", { class: "adjust-fields" });
  const apply = h("button", { type: "submit", id: "adjust-apply" }, "Apply from next cycle");
  const why = h("span", { id: "adjust-why", class: "hint" });
  const said = h("p", { id: "adjust-said", role: "status" });
  fieldset.append(rows, apply, " ", why);
  form.append(fieldset, said);
  form.hidden = true;
  let settings = null;
  let shownFor = "";
  let busy = false;

  function build(now) {
    rows.replaceChildren();
    for (const f of adjustFields(now)) {
      const input = h("input", { type: "number", id: `adjust-${f.name}`, name: f.name,
        min: String(f.min), max: String(f.max), step: String(f.step), value: String(f.value),
        "aria-describedby": `adjust-${f.name}-error` });
      rows.append(h("label", { for: input.id }, `${f.label} (${f.unit}) `, input,
        h("span", { class: "hint" }, ` ${f.min}–${f.max} ${f.unit}`),
        h("span", { class: "field-error", id: `adjust-${f.name}-error`, role: "alert" })));
    }
  }

  function showErrors(errors) {
    for (const el of rows.querySelectorAll(".field-error")) el.textContent = "";
    for (const [name, words] of Object.entries(errors)) {
      const el = rows.querySelector(`#adjust-${formField(name)}-error`);
      if (el) el.textContent = words;
      else said.textContent = words;
    }
  }

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    if (busy || !settings) return;
    const values = Object.fromEntries(new FormData(form).entries());
    const ask = adjustRequest(settings, values);
    if (ask.error) { showErrors(ask.error); return; }
    if (!Object.keys(ask.body).length) { said.textContent = "Nothing changed."; return; }
    busy = true;
    apply.disabled = true;
    said.textContent = "Checking the change (a quick preview)…";
    showErrors({});
    try {
      const out = await post(`/sessions/${id}/adjust`, { ...ask.body, page_id: PAGE_ID });
      said.textContent = adjustedText(out);
    } catch (err) {
      if (err instanceof ApiError && err.status === 422) {
        showErrors(err.fieldErrors());
        said.textContent = "Not changed: see the field.";
      } else {
        said.textContent = `Not changed: ${err.message}`;
      }
    } finally {
      busy = false;
      apply.disabled = false;
    }
  });

  return {
    element: form,
    update(snapshot) {
      settings = snapshot.settings || null;
      form.hidden = !settings;
      if (!settings) return;
      const key = JSON.stringify(settings);
      if (key !== shownFor && !busy && !form.contains(document.activeElement)) {
        build(settings);
        shownFor = key;
      }
      const refusal = (snapshot.refusals || {}).adjust || "";
      apply.disabled = busy || Boolean(refusal);
      why.textContent = refusal ? `${refusal[0].toUpperCase()}${refusal.slice(1)}.` : "";
    },
    adjusted(msg) {
      said.textContent = adjustedText(msg);
    },
  };
}
