"""Where a browser is sent after it signs in: a path on this site, never another origin.

A browser's URL parser drops tabs and newlines anywhere in a URL, trims leading and trailing
controls and spaces, and reads a backslash as a slash; so ``/\\t/evil.example/`` and
``/\\\\evil.example`` are ``//evil.example/``, another site. The same reading is applied
here before anything is accepted (the login page's script does it with the browser's own
parser: static/js/next.js).
"""

from __future__ import annotations

from urllib.parse import quote, urlsplit

HOME = "/"
_DROPPED = str.maketrans("", "", "\t\n\r")
_TRIMMED = "".join(chr(c) for c in range(0x21))  # C0 controls and the space


def safe_next(value: str | None) -> str:
    """`value` as the path on this site a browser would go to, or "/" when it would leave
    the site (or is empty)."""
    if not value:
        return HOME
    path = value.translate(_DROPPED).strip(_TRIMMED).replace("\\", "/")
    if not path.startswith("/") or path.startswith("//"):
        return HOME
    parts = urlsplit(path)
    if parts.scheme or parts.netloc:
        return HOME
    return path


def login_url(target: str | None) -> str:
    """The login page that sends the browser on to `target` (when it is a safe one)."""
    safe = safe_next(target)
    return "/login" if safe == HOME else f"/login?next={quote(safe, safe='')}"
