// Log in.
import { login } from "../auth.js";
import { h } from "../dom.js";
import { errorBox, labelled, show, showError } from "../components/page.js";

export async function render(root) {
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
  show(root, form);
  return () => {};
}
