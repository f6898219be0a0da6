"""The browser app: one HTML shell for every page URL, its scripts, and plotly.js served locally
(no CDN: labs are often offline). The pages talk only to the public REST API.

Everything here needs a signed-in user except the login page and the three files it loads; a
signed-out browser asking for a page is sent to the login page, and back after it."""

from __future__ import annotations

import posixpath
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from app.auth.deps import PageAdmin, PageViewer, Public, Viewer
from app.auth.redirects import login_url, safe_next
from app.core.openapi import allowed_methods

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
# Only the traces the pages draw (static/vendor/README.md): a third of the evaluation time of
# the cartesian partial bundle, the largest cost of a cold page load.
PLOTLY_JS = STATIC_DIR / "vendor" / "plotly-tpms-4.1.1.min.js"
# Compressed by `make vendor` beside it: the middleware would spend ~100 ms on every cold load.
PLOTLY_JS_GZ = PLOTLY_JS.with_name(PLOTLY_JS.name + ".gz")
# StaticFiles only as a file server (ETag, 304, paths kept inside the directory); the routes
# below decide who may ask.
_static = StaticFiles(directory=STATIC_DIR)

router = APIRouter(include_in_schema=False)


def shell(status_code: int = 200) -> FileResponse:
    return _html("index.html", status_code)


def _html(name: str, status_code: int = 200) -> FileResponse:
    return FileResponse(
        STATIC_DIR / name,
        status_code=status_code,
        media_type="text/html",
        headers={"Cache-Control": "no-cache"},
    )


@router.get("/login", response_model=None)
def login_page(_: Public, next: str | None = None) -> FileResponse | RedirectResponse:
    # A `next` that would leave the site is dropped before the page loads; the page's script
    # checks again with the browser's own URL parser.
    if next is not None and safe_next(next) != next:
        return RedirectResponse(login_url(next), status_code=303)
    return _html("login.html")


@router.get("/static/style.css")
async def login_style(request: Request, _: Public) -> Response:
    return await _static.get_response("style.css", request.scope)


@router.get("/static/js/login.js")
async def login_script(request: Request, _: Public) -> Response:
    return await _static.get_response("js/login.js", request.scope)


@router.get("/static/js/next.js")
async def login_next_script(request: Request, _: Public) -> Response:
    return await _static.get_response("js/next.js", request.scope)


@router.get("/static/{path:path}")
async def static_file(path: str, request: Request, _: Viewer) -> Response:
    return await _static.get_response(posixpath.normpath(path or "."), request.scope)


@router.get("/")
def fleet_page(_: PageViewer) -> FileResponse:
    return shell()


@router.get("/vehicles/{vehicle_id}")
def vehicle_page(vehicle_id: int, _: PageViewer) -> FileResponse:
    return shell()


@router.get("/drives/{drive_id}")
def drive_page(drive_id: int, _: PageViewer) -> FileResponse:
    return shell()


@router.get("/compare")
def compare_page(_: PageViewer) -> FileResponse:
    return shell()


@router.get("/campaigns")
def campaigns_page(_: PageViewer) -> FileResponse:
    return shell()


@router.get("/campaigns/{campaign_id}")
def campaign_page(campaign_id: int, _: PageViewer) -> FileResponse:
    return shell()


@router.get("/account")
def account_page(_: PageViewer) -> FileResponse:
    return shell()


@router.get("/audit")
def audit_page(_: PageAdmin) -> FileResponse:
    return shell()


@router.get("/vendor/plotly.min.js")
def plotly_js(request: Request, _: Viewer) -> FileResponse:
    # Versioned by its file name; a day of caching spares reloads the 1.2 MB.
    headers = {"Cache-Control": "private, max-age=86400", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        return FileResponse(PLOTLY_JS_GZ, media_type="text/javascript", headers=headers)
    return FileResponse(PLOTLY_JS, media_type="text/javascript", headers=headers)


@router.get("/{path:path}")
def unknown_page(path: str, request: Request, _: PageViewer) -> Response:
    # API clients get JSON; people get the app, which says the page does not exist.
    if path.startswith("api/"):
        # A GET on a path that has only other methods (POST /api/auth/logout) lands here:
        # it is a 405 naming them, not a 404.
        if methods := allowed_methods(request.app, "/" + path):
            return JSONResponse(
                {"detail": "Method Not Allowed"},
                status_code=405,
                headers={"Allow": ", ".join(methods)},
            )
        return JSONResponse({"detail": "Not Found"}, status_code=404)
    return shell(status_code=404)
