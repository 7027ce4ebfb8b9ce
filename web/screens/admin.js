// The administrator's screen (#/admin): the users within the administrator's reach (create,
// deactivate and reactivate, change role), their API tokens (list, revoke) and the audit
// trail (filter by object type, page through). A clinic admin sees their own clinic's, the
// system administrator every clinic's; the server checks every request again.
import { ApiError, api, get, patch, post } from "../api.js";
import { currentUser, forget } from "../auth.js";
import { clearFieldErrors, h, setFieldError, showFieldErrors } from "../dom.js";
import {
  AUDIT_OBJECT_TYPES, AUDIT_PAGE_SIZES, activeText, auditDetailText, auditObjectText, auditQuery, auditUserText,
  createUserErrorField, isAdmin, isoLikeTime, lockedReason, nextOffset, ownReadShift, pageRangeText, previousOffset,
  roleChoices, roleText, tokenStateText, withoutShown,
} from "../admin-text.js";
import { errorBox, labelled, show, showError, title } from "../components/page.js";

export async function render(root) {
  const me = currentUser();
  if (!isAdmin(me)) {
    show(root, title("Administration"),
      h("p", { class: "error", role: "alert", id: "admin-refused" },
        "Administrators only: this screen manages the clinic's users, their API tokens and the audit log. "
        + "Ask your clinic's administrator."));
    return () => {};
  }
  const screen = new AdminScreen(me);
  await screen.load();
  show(root, title("Administration"), screen.usersSection, screen.tokensSection, screen.newUserForm, screen.auditSection);
  return () => { screen.left = true; };
}

/** A refusal from an action: a lost login goes to the login screen, the rest to ``box``. */
function refused(box, err) {
  if (err instanceof ApiError && err.status === 401) { forget(); location.hash = "#/login"; return; }
  showError(box, err);
}

const th = (text) => h("th", { scope: "col" }, text);

class AdminScreen {
  constructor(me) {
    this.me = me;
    this.left = false;
    this.users = [];
    this.names = new Map();
    this.clinics = new Map();
    this.audit = { offset: 0, limit: AUDIT_PAGE_SIZES[0], objectType: "", total: 0 };
    this.shownAudit = new Set();
    this.buildUsers();
    this.buildTokens();
    this.buildNewUser();
    this.buildAudit();
  }

  async load() {
    const [users, clinics] = await Promise.all([get("/users"), get("/clinics")]);
    this.clinics = new Map(clinics.map((c) => [c.id, c.name]));
    this.showUsers(users);
    this.fillClinics();
    await this.loadAudit();
  }

  // -- users ------------------------------------------------------------------------------
  buildUsers() {
    this.usersBox = errorBox();
    this.usersBox.id = "users-error";
    this.usersDone = h("p", { class: "ok", id: "users-done", role: "status" });
    this.usersBody = h("tbody");
    this.usersSection = h("section", { class: "card", "aria-labelledby": "users-h" },
      h("h2", { id: "users-h" }, "Users"),
      h("p", { class: "hint" }, "Deactivating a user or changing their role ends their browser sessions and revokes "
        + "their API tokens at once. The console does not record a last sign-in per user; the audit log below lists "
        + "every sign-in."),
      this.usersBox, this.usersDone,
      h("table", { class: "list", id: "users" },
        h("caption", { class: "sr-only" }, "Users"),
        h("thead", {}, h("tr", {}, th("Username"), th("Role"), th("Clinic"), th("Status"), th("Created"), th("Actions"))),
        this.usersBody));
  }

  showUsers(users) {
    this.users = users;
    this.names = new Map(users.map((u) => [u.id, u.username]));
    this.usersBody.replaceChildren(...users.map((u) => this.userRow(u)));
    if (!users.length) this.usersBody.append(h("tr", {}, h("td", { colspan: 6 }, "No users.")));
  }

  userRow(user) {
    const locked = lockedReason(user, this.me);
    const choices = roleChoices(this.me);
    const role = h("select", { "aria-label": `Role of ${user.username}`, class: "role-choice", disabled: Boolean(locked), title: locked },
      ...[...new Set([...choices, user.role])].map((r) => h("option", { value: r, selected: r === user.role }, roleText(r))));
    const saveRole = h("button", { type: "button", class: "save-role", disabled: true, title: locked || "choose another role first" },
      "Change role");
    role.addEventListener("change", () => {
      saveRole.disabled = Boolean(locked) || role.value === user.role;
      saveRole.title = saveRole.disabled ? "choose another role first" : `make ${user.username} ${roleText(role.value)}`;
    });
    saveRole.addEventListener("click", () => this.changeUser(user, { role: role.value },
      `Change ${user.username}'s role to ${roleText(role.value)}? This ends their sessions and revokes their API tokens.`,
      `${user.username} is now ${roleText(role.value)}.`));
    const toggle = h("button", { type: "button", class: "toggle-active", disabled: Boolean(locked), title: locked },
      user.disabled ? "Reactivate" : "Deactivate");
    toggle.addEventListener("click", () => (user.disabled
      ? this.changeUser(user, { disabled: false }, null, `${user.username} is active again.`)
      : this.changeUser(user, { disabled: true },
        `Deactivate ${user.username}? They are signed out at once and their API tokens are revoked.`,
        `${user.username} is deactivated.`)));
    const tokens = h("button", { type: "button", class: "show-tokens", disabled: user.role === "system" && this.me.role !== "system" },
      "API tokens");
    tokens.addEventListener("click", () => this.showTokens(user));
    return h("tr", { "data-username": user.username, "data-user-id": user.id },
      h("td", {}, user.username),
      h("td", { class: "role" }, roleText(user.role)),
      h("td", { class: "clinic" }, this.clinics.get(user.clinic_id) || `clinic #${user.clinic_id}`),
      h("td", { class: "active" }, h("span", { class: `account ${activeText(user)}` }, activeText(user))),
      h("td", { class: "created" }, isoLikeTime(user.created_at)),
      h("td", { class: "row-actions" }, role, saveRole, toggle, tokens));
  }

  /** PATCH a user (after ``question`` is confirmed, when one), then show the lists anew. */
  async changeUser(user, change, question, done) {
    if (question && !window.confirm(question)) return;
    this.usersBox.hidden = true;
    this.usersDone.textContent = "";
    try {
      await patch(`/users/${user.id}`, change);
      this.usersDone.textContent = done;
      await this.reloadUsers();
      if (this.tokensOf && this.tokensOf.id === user.id) await this.showTokens(user);
    } catch (err) {
      refused(this.usersBox, err);
    }
  }

  async reloadUsers() {
    this.showUsers(await get("/users"));
    await this.loadAudit();
  }

  // -- API tokens -------------------------------------------------------------------------
  buildTokens() {
    this.tokensTitle = h("h2", { id: "tokens-h" }, "API tokens");
    this.tokensBox = errorBox();
    this.tokensBox.id = "tokens-error";
    this.tokensBody = h("tbody");
    this.tokensSection = h("section", { class: "card", id: "tokens", "aria-labelledby": "tokens-h", hidden: true },
      this.tokensTitle, this.tokensBox,
      h("table", { class: "list" },
        h("caption", { class: "sr-only" }, "API tokens"),
        h("thead", {}, h("tr", {}, th("Name"), th("Created"), th("Status"), th("Actions"))),
        this.tokensBody));
    this.tokensOf = null;
  }

  async showTokens(user) {
    this.tokensOf = user;
    this.tokensBox.hidden = true;
    this.tokensTitle.textContent = `API tokens of ${user.username}`;
    this.tokensSection.hidden = false;
    try {
      const tokens = await get(`/users/${user.id}/tokens`);
      this.tokensBody.replaceChildren(...tokens.map((t) => this.tokenRow(user, t)));
      if (!tokens.length) this.tokensBody.append(h("tr", {}, h("td", { colspan: 4 }, `${user.username} has no API tokens.`)));
    } catch (err) {
      this.tokensBody.replaceChildren();
      refused(this.tokensBox, err);
    }
  }

  tokenRow(user, token) {
    const active = token.revoked_at === null || token.revoked_at === undefined;
    const revoke = active ? h("button", { type: "button", class: "revoke" }, "Revoke") : null;
    if (revoke) {
      revoke.addEventListener("click", async () => {
        if (!window.confirm(`Revoke ${user.username}'s API token "${token.name}"? Scripts using it are refused at once.`)) return;
        try {
          await api("DELETE", `/users/${user.id}/tokens/${token.id}`);
          await this.showTokens(user);
          await this.loadAudit();
        } catch (err) {
          refused(this.tokensBox, err);
        }
      });
    }
    return h("tr", { "data-token-id": token.id },
      h("td", {}, token.name), h("td", { class: "at" }, isoLikeTime(token.created_at)),
      h("td", { class: "token-state" }, tokenStateText(token)), h("td", {}, revoke));
  }

  // -- a new user -------------------------------------------------------------------------
  buildNewUser() {
    this.newUserBox = errorBox();
    this.newUserBox.id = "new-user-error";
    this.newUserDone = h("p", { class: "ok", id: "new-user-done", role: "status" });
    this.clinicChoice = h("select", { id: "new-clinic", name: "clinic_id" });
    const clinicField = labelled("Clinic", this.clinicChoice);
    // A clinic admin creates users of their own clinic only: the server's default.
    clinicField.hidden = this.me.role !== "system";
    const form = h("form", { class: "card", id: "new-user", "aria-labelledby": "new-user-h", novalidate: true },
      h("h2", { id: "new-user-h" }, "New user"),
      h("div", { class: "grid" },
        labelled("Username", h("input", { id: "new-username", name: "username", required: true, autocomplete: "off", maxlength: 64 }),
          "letters, digits and . _ @ - (at most 64)"),
        labelled("Password", h("input", { id: "new-password", name: "password", type: "password", required: true, autocomplete: "new-password" }),
          "10 to 200 characters; tell it to the user, who may change it"),
        labelled("Role", h("select", { id: "new-role", name: "role" },
          ...roleChoices(this.me).map((r) => h("option", { value: r }, roleText(r))))),
        clinicField),
      this.newUserBox, this.newUserDone,
      h("div", { class: "actions" }, h("button", { type: "submit", class: "primary" }, "Create user")));
    form.addEventListener("submit", (ev) => { ev.preventDefault(); this.createUser(form); });
    this.newUserForm = form;
  }

  fillClinics() {
    this.clinicChoice.replaceChildren(...[...this.clinics].map(([id, name]) =>
      h("option", { value: id, selected: id === this.me.clinic_id }, name)));
  }

  async createUser(form) {
    clearFieldErrors(form);
    this.newUserBox.hidden = true;
    this.newUserDone.textContent = "";
    const data = Object.fromEntries(new FormData(form));
    const body = { username: data.username.trim(), password: data.password, role: data.role };
    if (this.me.role === "system" && data.clinic_id) body.clinic_id = Number(data.clinic_id);
    try {
      const made = await post("/users", body);
      form.reset();
      this.fillClinics();
      this.newUserDone.textContent = `Created ${made.username} (${roleText(made.role)}).`;
      await this.reloadUsers();
    } catch (err) {
      if (!(err instanceof ApiError) || err.status === 401) { refused(this.newUserBox, err); return; }
      if (err.status === 422) {
        if (showFieldErrors(form, err.fieldErrors()).length) showError(this.newUserBox, err);
        return;
      }
      const field = createUserErrorField(err.status, err.message);
      const input = field && form.querySelector(`[name="${field}"]`);
      if (input) { setFieldError(input, err.message); input.focus(); } else showError(this.newUserBox, err);
    }
  }

  // -- the audit log ----------------------------------------------------------------------
  buildAudit() {
    const typeChoice = h("select", { id: "audit-type", name: "object_type" },
      h("option", { value: "" }, "every object"), ...AUDIT_OBJECT_TYPES.map((t) => h("option", { value: t }, t)));
    const sizeChoice = h("select", { id: "audit-size", name: "limit" },
      ...AUDIT_PAGE_SIZES.map((n) => h("option", { value: n, selected: n === this.audit.limit }, String(n))));
    typeChoice.addEventListener("change", () => { this.audit.objectType = typeChoice.value; this.audit.offset = 0; this.loadAudit(); });
    sizeChoice.addEventListener("change", () => { this.audit.limit = Number(sizeChoice.value); this.audit.offset = 0; this.loadAudit(); });
    this.previous = h("button", { type: "button", id: "audit-previous" }, "Previous");
    this.next = h("button", { type: "button", id: "audit-next" }, "Next");
    const refresh = h("button", { type: "button", id: "audit-refresh" }, "Refresh");
    const shift = () => ownReadShift(this.audit.objectType);
    this.previous.addEventListener("click", () => this.turnTo(previousOffset(this.audit.offset, this.audit.limit, shift())));
    this.next.addEventListener("click", () => this.turnTo(nextOffset(this.audit.offset, this.audit.limit, this.audit.total, shift())));
    refresh.addEventListener("click", () => this.loadAudit());
    this.pageText = h("span", { id: "audit-range", "aria-live": "polite" });
    this.auditBox = errorBox();
    this.auditBody = h("tbody");
    this.auditSection = h("section", { class: "card", "aria-labelledby": "audit-h" },
      h("h2", { id: "audit-h" }, "Audit log"),
      h("p", { class: "hint" }, "Newest first, in this computer's local time. Every read of patient data and of this "
        + "log is itself recorded."),
      h("div", { class: "toolbar" }, labelled("Object", typeChoice), labelled("Rows per page", sizeChoice), refresh),
      this.auditBox,
      h("table", { class: "list", id: "audit" },
        h("caption", { class: "sr-only" }, "Audit log"),
        h("thead", {}, h("tr", {}, th("Time"), th("User"), th("Action"), th("Object"), th("Detail"))),
        this.auditBody),
      h("div", { class: "pager" }, this.previous, this.pageText, this.next));
  }

  turnTo(offset) {
    if (offset === null) return;
    this.audit.offset = offset;
    this.loadAudit(true);
  }

  /** The audit table's page; ``turned``: a page turned to, which shows no row of the page
   * it left (offsets move as the trail grows at its top). */
  async loadAudit(turned = false) {
    this.auditBox.hidden = true;
    let page;
    try {
      page = await get(auditQuery(this.audit));
    } catch (err) {
      refused(this.auditBox, err);
      return;
    }
    if (this.left) return;
    const { offset, limit } = this.audit;
    this.audit.total = page.total;
    const { items, before } = turned ? withoutShown(page.items, this.shownAudit) : { items: page.items, before: 0 };
    this.shownAudit = new Set(items.map((e) => e.id));
    this.auditBody.replaceChildren(...items.map((e) => h("tr", { "data-audit-id": e.id },
      h("td", { class: "at" }, isoLikeTime(e.at)), h("td", {}, auditUserText(e.user_id, this.names)),
      h("td", { class: "action" }, e.action), h("td", { class: "object" }, auditObjectText(e, this.names)),
      h("td", { class: "detail" }, auditDetailText(e.detail, this.names)))));
    if (!items.length) this.auditBody.append(h("tr", {}, h("td", { colspan: 5 }, "No entries.")));
    this.pageText.textContent = pageRangeText(offset + before, items.length, page.total);
    this.previous.disabled = previousOffset(offset, limit) === null;
    this.next.disabled = nextOffset(offset, limit, page.total) === null;
  }
}
