// The login page: the only script that runs signed out (with next.js). It posts JSON (a form from another site
// cannot), then goes where the signed-out browser was sent from - a path on this site only.

import { nextPath } from "./next.js";

const form = document.getElementById("login");
const error = document.getElementById("login-error");

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.textContent = "";
  const button = form.querySelector("button");
  button.disabled = true;
  try {
    const response = await fetch("/api/auth/login", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ name: form.elements.name.value, password: form.elements.password.value }),
    });
    if (response.ok) {
      window.location.assign(nextPath(window.location.search, window.location.origin));
      return;
    }
    const body = await response.json().catch(() => ({}));
    error.textContent = body.detail || `sign-in failed (${response.status})`;
  } catch {
    error.textContent = "the server cannot be reached";
  } finally {
    button.disabled = false;
  }
});
document.body.dataset.ready = "true";
