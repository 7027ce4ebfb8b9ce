// The one-time setup: the console's first administrator (#/setup?token=…).
import { ApiError, post } from "../api.js";
import { login } from "../auth.js";
import { clearFieldErrors, h, showFieldErrors } from "../dom.js";
import { setupToken } from "../router.js";
import { errorBox, labelled, show, showError } from "../components/page.js";

export async function render(root) {
  const box = errorBox();
  const form = h("form", { class: "card narrow", "aria-labelledby": "setup-title", novalidate: true },
    h("h1", { id: "setup-title" }, "Set up the first administrator"),
    h("p", {}, "This one-time link creates the console's first administrator."),
    labelled("Setup token", h("input", { name: "token", value: setupToken(location.hash), required: true, autocomplete: "off" })),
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
  show(root, form);
  return () => {};
}
