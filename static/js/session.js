// Who is signed in, asked once per page. Every change the page makes sends the session's CSRF
// token (util.api, the upload form); elements marked .needs-engineer / .needs-admin are hidden
// from lower roles (the server refuses them anyway).
import { el } from "./dom.js";

const ROLES = ["viewer", "engineer", "admin"];
let current = null;

export function me() {
  current ??= fetch("/api/auth/me").then(async (response) => {
    if (response.status === 401) { signIn(); return new Promise(() => {}); }
    if (!response.ok) throw new Error(`who am I: ${response.status}`);
    return response.json();
  });
  return current;
}

export function signIn() {
  const here = window.location.pathname + window.location.search;
  window.location.assign(`/login?next=${encodeURIComponent(here)}`);
}

export function can(user, role) {
  return ROLES.indexOf(user.role) >= ROLES.indexOf(role);
}

export async function showUser() {
  const user = await me();
  document.body.classList.add(`role-${user.role}`);
  const logout = el("button", { class: "secondary", type: "button", onclick: async () => {
    const csrf = (await me()).csrf_token;
    await fetch("/api/auth/logout", { method: "POST", headers: csrf ? { "X-CSRF-Token": csrf } : {} });
    window.location.assign("/login");
  } }, "Sign out");
  document.getElementById("who")?.replaceChildren(
    el("span", { class: "muted" }, `${user.name} · ${user.role}`), " ", logout);
  return user;
}
