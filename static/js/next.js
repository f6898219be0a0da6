// Where the login page sends a signed-in browser: a path on this site only. The browser's own
// URL parser reads `next` (it drops tabs and newlines, reads "\" as "/"), so what is checked is
// what the browser would go to; the server checks the same (app/auth/redirects.py).

export function nextPath(search, origin) {
  const next = new URLSearchParams(search).get("next") || "/";
  let url;
  try {
    url = new URL(next, origin);
  } catch {
    return "/";
  }
  return url.origin === origin ? url.pathname + url.search + url.hash : "/";
}
