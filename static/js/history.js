// Who changed what, and when: a vehicle's or a drive's audit trail, and the admins' full log.
import { api, el, fromInput, setMain, when } from "./util.js";
import { can, me } from "./session.js";

// A change as a person reads it: "teeth 48 → 50; label —  → 'nominal'".
export function describe(event) {
  const details = event.details || {};
  const parts = Object.entries(details).map(([key, value]) => {
    if (Array.isArray(value) && value.length === 2 && key !== "drive_ids") {
      return `${key} ${show(value[0], key)} → ${show(value[1], key)}`;
    }
    return `${key} ${show(value, key)}`;
  });
  return parts.join("; ");
}

function show(value, key) {
  if (value === null || value === undefined || value === "") return "—";
  if (key === "sha256") return `${String(value).slice(0, 12)}…`;  // enough to tell files apart
  if (key === "pressures_kpa" && typeof value === "object") {
    // {"FL": {"before": 220, "after": 205}} -> "FL 220→205"
    return Object.entries(value).map(([wheel, kpa]) =>
      `${wheel} ${[kpa.before, kpa.after].filter((v) => v !== undefined).join("→")}`).join(", ");
  }
  if (typeof value === "object") return JSON.stringify(value);
  return String(value);
}

// Objects whose deletion the shown events record: named, not linked (their page is gone).
export function deletedObjects(events) {
  return new Set(events.filter((e) => e.action === `${e.object_type}.delete` && e.object_id)
    .map((e) => `${e.object_type} ${e.object_id}`));
}

function target(event, deleted) {
  const name = `${event.object_type} ${event.object_id ?? ""}`;
  if (deleted.has(name)) return el("span", { class: "muted" }, `${name} (deleted)`);
  if (event.object_type === "drive" && event.object_id) return el("a", { href: `/drives/${event.object_id}` }, name);
  if (event.object_type === "vehicle" && event.object_id) return el("a", { href: `/vehicles/${event.object_id}` }, name);
  return event.object_type ? name : "—";
}

function table(events, { withAddress }) {
  const deleted = deletedObjects(events);
  const heads = ["When", "Who", "What", "On", "Change", ...(withAddress ? ["From"] : [])];
  return el("div", { class: "scroll" }, el("table", { class: "history" },
    el("thead", {}, el("tr", {}, heads.map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, events.map((e) => el("tr", { "data-action": e.action },
      el("td", { class: "nowrap" }, when(e.at)),
      el("td", {}, e.actor_name, el("span", { class: "muted" }, ` (${e.via})`)),
      el("td", {}, e.action),
      el("td", {}, target(e, deleted)),
      el("td", {}, describe(e)),
      ...(withAddress ? [el("td", {}, e.address || "—")] : []))))));
}

// A vehicle's or drive's history; `node.refresh()` reads it again (the page changed it).
export function historyPanel(url, { now = true } = {}) {
  const node = el("div", { class: "card", id: "history" }, el("p", { class: "muted" }, "Loading…"));
  node.refresh = () => api(url).then((events) => {
    node.replaceChildren(
      events.length ? table(events, { withAddress: false }) : el("p", { class: "muted" }, "No changes recorded."));
  }).catch((error) => node.replaceChildren(el("p", { class: "error" }, `The history could not be loaded: ${error.message}`)));
  if (now) node.refresh();
  return node;
}

const PAGE = 100;

export async function auditPage() {
  document.title = "Audit log · TPMS";
  const user = await me();
  if (!can(user, "admin")) {
    // Not a form that can only fail: what the page is, and who can read it.
    setMain(el("h1", {}, "Audit log"), el("p", { class: "empty", id: "audit-denied" },
      `The audit log is for admins; you are signed in as ${user.name} (${user.role}). `,
      "A vehicle's and a drive's own history are on their pages."));
    return;
  }
  const fields = {
    actor: el("input", { id: "audit-actor", placeholder: "user name or id", "aria-label": "user" }),
    action: el("input", { id: "audit-action", placeholder: "e.g. drive, auth.login_failed", "aria-label": "action" }),
    object_type: el("select", { id: "audit-object", "aria-label": "object" },
      ["", "vehicle", "drive", "calibration", "user", "token"].map((v) => el("option", { value: v }, v || "any object"))),
    object_id: el("input", { id: "audit-object-id", type: "number", min: 1, placeholder: "id", "aria-label": "object id" }),
    since: el("input", { id: "audit-since", type: "datetime-local", "aria-label": "since" }),
    until: el("input", { id: "audit-until", type: "datetime-local", "aria-label": "until" }),
  };
  const holder = el("div", { id: "audit-log" });
  const count = el("p", { class: "muted", id: "audit-count" });
  const form = el("form", { class: "inline card", id: "audit-filter" },
    ...Object.values(fields), el("button", { type: "submit" }, "Filter"));
  // The filter lives in the URL, so a filtered log can be shared and survives a reload.
  const asked = new URLSearchParams(window.location.search);
  for (const [key, input] of Object.entries(fields)) if (asked.has(key)) input.value = asked.get(key);
  async function load() {
    const query = new URLSearchParams({ limit: PAGE });
    const shared = new URLSearchParams();
    for (const [key, input] of Object.entries(fields)) {
      if (!input.value) continue;
      // since/until are on the browser's clock; the API takes instants.
      query.set(key, input.type === "datetime-local" ? fromInput(input.value) : input.value);
      shared.set(key, input.value);
    }
    const url = new URL(window.location.href);
    url.search = shared.toString();
    window.history.replaceState(null, "", url);
    try {
      const response = await fetch(`/api/audit?${query}`);
      const body = await response.json();
      if (!response.ok) throw new Error(body.detail || response.status);
      const total = Number(response.headers.get("X-Total-Count"));
      count.textContent = `${total} event${total === 1 ? "" : "s"}${total > PAGE ? `, the newest ${PAGE} shown` : ""}`;
      holder.replaceChildren(body.length ? table(body, { withAddress: true }) : el("p", { class: "empty" }, "No events match."));
    } catch (error) {
      holder.replaceChildren(el("p", { class: "error" }, `The audit log could not be loaded: ${error.message}`));
    }
  }
  form.addEventListener("submit", (event) => { event.preventDefault(); load(); });
  setMain(el("h1", {}, "Audit log"),
    el("p", { class: "muted" }, "Every change, login and failed login, newest first. The log is append-only: ",
      "nothing here can be edited or deleted."), form, count, holder);
  await load();
}
