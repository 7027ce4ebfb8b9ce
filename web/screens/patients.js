// The clinic's patients, searchable by code or name.
import { get } from "../api.js";
import { h } from "../dom.js";
import { labelled, show, title } from "../components/page.js";

const SEARCH_DELAY_MS = 200;

export async function render(root) {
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
    const page = await get(`/patients?limit=100${q ? `&search=${encodeURIComponent(q)}` : ""}`);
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
  search.addEventListener("input", () => { clearTimeout(timer); timer = setTimeout(load, SEARCH_DELAY_MS); });
  show(root, title("Patients"),
    h("div", { class: "toolbar" }, labelled("Search", search),
      h("a", { class: "button primary", href: "#/patients/new" }, "New patient")),
    table);
  await load();
  // A search typed just before leaving would otherwise load into the next screen's table.
  return () => clearTimeout(timer);
}
