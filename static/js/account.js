// Your API tokens: create (the secret is shown once), list, revoke.
import { api, el, setMain, when } from "./util.js";
import { me } from "./session.js";

export async function accountPage() {
  const user = await me();
  const list = el("div", { id: "tokens" });
  const name = el("input", { id: "token-name", placeholder: "e.g. nightly export", maxlength: 100, required: true,
                              "aria-label": "token name" });
  const role = el("select", { id: "token-role", "aria-label": "token role" },
    ["viewer", "engineer", "admin"].slice(0, ["viewer", "engineer", "admin"].indexOf(user.role) + 1)
      .reverse().map((r) => el("option", { value: r }, r)));
  const days = el("input", { id: "token-days", type: "number", min: 1, max: 3660, placeholder: "never",
                              "aria-label": "expires in days" });
  const shown = el("div", { id: "new-token", role: "status" });
  const form = el("form", { class: "inline card", id: "token-create" },
    el("label", {}, "Name", name), el("label", {}, "Role", role), el("label", {}, "Expires in (days)", days),
    el("button", { type: "submit" }, "Create token"));
  async function load() {
    const tokens = await api("/api/tokens");
    list.replaceChildren(tokens.length ? el("table", {},
      el("thead", {}, el("tr", {}, ["Name", "Starts with", "Role", "Created", "Expires", "Last used", ""]
        .map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, tokens.map((t) => el("tr", { "data-token": t.id },
        el("td", {}, t.name), el("td", {}, el("code", {}, `${t.prefix}…`)), el("td", {}, t.role),
        el("td", {}, when(t.created_at)), el("td", {}, t.expires_at ? when(t.expires_at) : "never"),
        el("td", {}, when(t.last_used_at)),
        el("td", {}, t.revoked_at ? `revoked ${when(t.revoked_at)}`
          : el("button", { type: "button", class: "secondary", onclick: () => revoke(t) }, "Revoke"))))))
      : el("p", { class: "empty" }, "No tokens yet."));
  }
  let shownTokenId = null;  // the token whose secret is on screen
  async function revoke(token) {
    if (!window.confirm(`Revoke "${token.name}"? Scripts using it stop working at once.`)) return;
    await api(`/api/tokens/${token.id}`, { method: "DELETE" });
    // A revoked token's secret is worth nothing to copy: it leaves the screen with the token.
    if (token.id === shownTokenId) { shown.replaceChildren(); shownTokenId = null; }
    await load();
  }
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    try {
      const created = await api("/api/tokens", { method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ name: name.value, role: role.value, expires_in_days: days.value ? Number(days.value) : null }) });
      shown.replaceChildren(el("p", {}, "Copy the token now; it is not shown again:"),
        el("div", { class: "secret" }, created.token));
      shownTokenId = created.id;
      name.value = "";
      await load();
    } catch (error) {
      shown.replaceChildren(el("p", { class: "error" }, error.message));
    }
  });
  setMain(el("h1", {}, "API tokens"),
    el("p", { class: "muted" }, `Signed in as ${user.name} (${user.role}). Scripts send a token as `,
      el("code", {}, "Authorization: Bearer <token>"), "; it acts with its role, never above yours."),
    form, shown, list);
  await load();
}
