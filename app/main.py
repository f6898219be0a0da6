"""The FastAPI application factory."""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.gzip import GZipMiddleware
from fastapi.responses import JSONResponse, RedirectResponse, Response
from sqlalchemy.exc import DBAPIError, DisconnectionError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.audit.router import router as audit_router
from app.auth.deps import Public, SignInRequiredError, Viewer, route_table
from app.auth.redirects import login_url
from app.auth.router import router as auth_router
from app.calibrations.router import router as calibrations_router
from app.campaigns.router import router as campaigns_router
from app.core.config import Settings
from app.core.db import Database
from app.core.deps import AppContext
from app.core.errors import DomainError, as_unavailable
from app.core.lingering import DrainBeforeRefusal
from app.core.openapi import allowed_methods, truthful_openapi
from app.core.ratelimit import ConcurrencyLimit, RateLimiter
from app.core.security import SecurityHeaders
from app.drives import storage
from app.drives.router import router as drives_router
from app.fleet.router import router as fleet_router
from app.judgements.router import router as detection_settings_router
from app.markers.router import router as markers_router
from app.pages import router as pages_router
from app.pages import shell
from app.pipeline import PIPELINE_VERSION
from app.reprocessing.router import router as reprocessing_router
from app.vehicles.router import router as vehicles_router
from app.worker import health as worker_health
from app.worker.queue import JobQueue
from app.worker.supervisor import exit_with_parent
from app.worker.upkeep import Upkeep

# Set by `serve` for the web processes it runs (TPMS_WEB_PROCESSES > 1): its pid.
SERVE_PID_ENV = "TPMS_SERVE_PID"
log = logging.getLogger(__name__)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    if serve_pid := os.environ.get(SERVE_PID_ENV):
        exit_with_parent(int(serve_pid))  # one of serve's web processes: never left alone

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database.from_settings(settings)
        queue = JobQueue(settings)
        limiter = RateLimiter(settings.rate_limit_per_s, settings.rate_limit_burst)
        app.state.context = AppContext(
            settings=settings,
            db=db,
            queue=queue,
            rate_limiter=limiter,
            upload_slots=ConcurrencyLimit(settings.max_uploads_per_user),
        )
        app.state.job_queue = queue  # the concrete queue, for /healthz's reachability check
        storage.remove_abandoned_uploads(settings)
        # The reaper runs here too: drives are recovered while no worker runs.
        upkeep = Upkeep(db, settings, queue)
        upkeep.start()
        yield
        upkeep.stop()
        db.dispose()

    # No /docs or /redoc: their pages load scripts from a CDN (labs are offline) and run inline
    # script, which the Content-Security-Policy refuses. The schema is served to signed-in users.
    app = FastAPI(
        title="TPMS test drives",
        version=PIPELINE_VERSION,
        lifespan=lifespan,
        openapi_url=None,
        docs_url=None,
        redoc_url=None,
    )

    app.openapi = lambda: truthful_openapi(app, route_table)  # type: ignore[method-assign]  # FastAPI's documented hook
    _add_error_handlers(app)
    _add_meta_routes(app)
    app.include_router(auth_router)
    app.include_router(audit_router)
    app.include_router(vehicles_router)
    app.include_router(drives_router)
    app.include_router(markers_router)
    app.include_router(campaigns_router)
    app.include_router(detection_settings_router)
    app.include_router(calibrations_router)
    app.include_router(fleet_router)
    app.include_router(reprocessing_router)
    app.include_router(pages_router)  # last: it ends with the catch-all "page not found"
    _add_middleware(app, settings)
    return app


def _add_error_handlers(app: FastAPI) -> None:
    """Every error as ``{"detail": "<one sentence>"}`` with its status (a page's 403 as the
    page, a page that needs a sign-in as the way to it)."""

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Starlette lists only the methods of the first route that matched the path; the
            # methods the schema documents for the path are what it supports.
            headers["Allow"] = ", ".join(allowed_methods(app, request.url.path))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(DomainError)
    async def domain_error(request: Request, exc: DomainError) -> Response:
        if exc.status_code == 403 and is_page_request(request):
            return shell(status_code=403)  # the page says what is missing (/api/auth/me)
        return JSONResponse(
            {"detail": exc.detail}, status_code=exc.status_code, headers=exc.headers
        )

    @app.exception_handler(SignInRequiredError)
    async def sign_in(request: Request, _exc: SignInRequiredError) -> RedirectResponse:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(login_url(target), status_code=303)

    async def storage_failure(request: Request, exc: Exception) -> JSONResponse:
        # A failure of the storage under the service, not of the request or our code: say so,
        # and when to try again. (Its own handler, not the catch-all's: that one answers from
        # outside every middleware, past the unread body's drain.)
        outage = as_unavailable(exc)
        if outage is None:
            return await internal_error(request, exc)
        log.warning("%s %s: %s (%s)", request.method, request.url.path, outage.detail, exc)
        # (A SQLite file that was read-only: its session has set the pools to be replaced.)
        return JSONResponse(
            {"detail": outage.detail}, status_code=outage.status_code, headers=outage.headers
        )

    for failure in (DBAPIError, DisconnectionError, OSError):
        app.add_exception_handler(failure, storage_failure)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        # The trace goes to the log only: it names files and settings no client should see.
        log.exception("unhandled error in %s %s", request.method, request.url.path)
        return JSONResponse(
            {"detail": "internal error; the server's log has the details"}, status_code=500
        )

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # One readable sentence per problem, naming the field, instead of pydantic's raw list;
        # and the same by field, so a form can name its own field (its label, its units).
        problems, by_field = [], []
        for err in exc.errors():
            where = ".".join(str(p) for p in err.get("loc", ()) if p not in ("body", "query"))
            where = where or str((err.get("ctx") or {}).get("field", ""))
            # pydantic says "Value error, teeth must be ..." for our own checks' messages.
            said = str(err.get("msg")).removeprefix("Value error, ")
            problems.append(f"{where}: {said}" if where and not said.startswith(where) else said)
            by_field.append({"field": where, "message": said})
        return JSONResponse({"detail": "; ".join(problems), "errors": by_field}, status_code=422)


def _add_meta_routes(app: FastAPI) -> None:
    """The schema (for signed-in users) and the health checks."""

    @app.get("/openapi.json", include_in_schema=False)
    def openapi_schema(_: Viewer) -> JSONResponse:
        return JSONResponse(app.openapi())

    @app.get("/api/health", tags=["meta"])
    def health(_: Viewer) -> dict[str, str]:
        return {"status": "ok", "pipeline_version": PIPELINE_VERSION}

    @app.get(
        "/healthz",
        tags=["meta"],
        responses={503: {"description": "the database or the queue cannot be reached"}},
    )
    def healthz(request: Request, _: Public) -> JSONResponse:
        """Database, queue and the newest worker heartbeat; 503 when this process cannot serve
        (for a load balancer or `docker compose` health check)."""
        ctx: AppContext = request.app.state.context
        body = worker_health.report(ctx.db, request.app.state.job_queue, ctx.settings)
        return JSONResponse(body, status_code=200 if body["status"] == "ok" else 503)


def _add_middleware(app: FastAPI, settings: Settings) -> None:
    # JSON series and plotly.js shrink 3-5x; labs often sit behind slow links.
    # Level 5, not Starlette's 9: on long JSON series of numbers level 9 cost 395 ms against
    # 12 ms for a 20 % larger body (a spectrogram of 0.5 MB).
    app.add_middleware(GZipMiddleware, minimum_size=1024, compresslevel=5)
    if settings.cors_origin_list:  # off unless asked for: no other site's page may call us
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origin_list,
            allow_credentials=False,  # tokens only; the session cookie stays same-origin
            allow_methods=["GET", "POST", "PATCH", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
            expose_headers=["X-Total-Count", "Retry-After"],
        )
    app.add_middleware(SecurityHeaders)
    # Outermost: whatever answers early (a handler, a dependency, the error handlers) has the
    # request's unread body drained first.
    app.add_middleware(DrainBeforeRefusal)


def is_page_request(request: Request) -> bool:
    return not request.url.path.startswith("/api/") and "text/html" in request.headers.get(
        "accept", ""
    )
