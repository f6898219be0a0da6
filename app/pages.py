"""The browser app: one HTML shell for every page URL, its scripts, and plotly.js served locally
(no CDN: labs are often offline). The pages talk only to the public REST API."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, JSONResponse, Response

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
# Only the traces the pages draw (static/vendor/README.md): a third of the evaluation time of
# the cartesian partial bundle, the largest cost of a cold page load.
PLOTLY_JS = STATIC_DIR / "vendor" / "plotly-tpms-4.1.1.min.js"
# Compressed by `make vendor` beside it: the middleware would spend ~100 ms on every cold load.
PLOTLY_JS_GZ = PLOTLY_JS.with_name(PLOTLY_JS.name + ".gz")

router = APIRouter(include_in_schema=False)


def shell(status_code: int = 200) -> FileResponse:
    return FileResponse(
        STATIC_DIR / "index.html",
        status_code=status_code,
        media_type="text/html",
        headers={"Cache-Control": "no-cache"},
    )


@router.get("/")
def fleet_page() -> FileResponse:
    return shell()


@router.get("/vehicles/{vehicle_id}")
def vehicle_page(vehicle_id: int) -> FileResponse:
    return shell()


@router.get("/drives/{drive_id}")
def drive_page(drive_id: int) -> FileResponse:
    return shell()


@router.get("/compare")
def compare_page() -> FileResponse:
    return shell()


@router.get("/vendor/plotly.min.js")
def plotly_js(request: Request) -> FileResponse:
    # Versioned by its file name; a day of caching spares reloads the 1.2 MB.
    headers = {"Cache-Control": "public, max-age=86400", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        return FileResponse(PLOTLY_JS_GZ, media_type="text/javascript", headers=headers)
    return FileResponse(PLOTLY_JS, media_type="text/javascript", headers=headers)


@router.get("/{path:path}")
def unknown_page(path: str) -> Response:
    # API clients get JSON; people get the app, which says the page does not exist.
    if path.startswith("api/"):
        return JSONResponse({"detail": "Not Found"}, status_code=404)
    return shell(status_code=404)
