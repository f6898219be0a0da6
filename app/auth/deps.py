"""What a route requires of its caller, declared once per route as a dependency.

    def delete_drive(drive_id: Id, ctx: Context, actor: Admin) -> Response

Each of `Viewer`, `Engineer`, `Admin` authenticates the request (an API token in
``Authorization: Bearer``, else the browser's session cookie), refuses a cookie's change without
its CSRF token, spends one request of the credential's rate limit, and checks the role; the
route then gets the `Actor` to record its changes with. `Public` declares a route that needs no
credential (the health check, the login page): the route-table test allows only those.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import APIKeyCookie, HTTPBearer

from app.auth import service
from app.auth.roles import Actor, Role, Via
from app.core.deps import get_context
from app.core.errors import (
    ForbiddenError,
    NotAuthenticatedError,
    TooManyRequestsError,
)

SESSION_COOKIE = "tpms_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

# For the schema only (they add its `securitySchemes`); the credential is read below, so a
# malformed header gets a message instead of being ignored.
_bearer = HTTPBearer(
    auto_error=False,
    scheme_name="token",
    description="an API token: `python -m app users create`, or POST /api/tokens",
)
_cookie = APIKeyCookie(
    name=SESSION_COOKIE,
    auto_error=False,
    scheme_name="session",
    description=f"the browser's login (POST /api/auth/login); changes also need {CSRF_HEADER}",
)


def client_address(request: Request) -> str | None:
    return request.client.host if request.client else None


class SignInRequiredError(Exception):
    """A page asked for without a session: the browser is sent to the login page."""


def authenticate(request: Request) -> Actor:
    """The request's actor, or NotAuthenticatedError (no credential, or a bad one)."""
    ctx = get_context(request)
    address = client_address(request)
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, secret = header.partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            raise NotAuthenticatedError("Authorization must be 'Bearer <API token>'")
        return service.authenticate_token(
            db=ctx.db, settings=ctx.settings, secret=secret.strip(), address=address
        )
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        raise NotAuthenticatedError(
            "sign in, or send an API token as 'Authorization: Bearer <token>'"
        )
    signed_in = service.authenticate_session(db=ctx.db, secret=cookie, address=address)
    if request.method not in SAFE_METHODS:
        # A cookie goes with any request the browser makes, a forged one from another site
        # included; only our own pages know the session's CSRF token.
        sent = request.headers.get(CSRF_HEADER, "")
        if not hmac.compare_digest(sent.encode(), signed_in.csrf_token.encode()):
            raise ForbiddenError(f"missing or wrong {CSRF_HEADER} header (sign in again)")
    request.state.csrf_token = signed_in.csrf_token
    return signed_in.actor


def rate_key(actor: Actor) -> str:
    """Whose allowance a request spends (and whose uploads' places it takes)."""
    # One allowance per user, however many tokens and sessions they hold (a viewer with 100
    # tokens had 100 allowances).
    if actor.user_id is not None:
        return f"user:{actor.user_id}"
    if actor.via == Via.token:
        return f"token:{actor.token_id}"
    if actor.via == Via.session:
        return f"session:{actor.session_id}"
    return str(actor.via)


class RequireRole:
    """The dependency behind `Viewer`, `Engineer` and `Admin` (`page`: a browser page, which
    sends the signed-out to the login page instead of answering 401)."""

    def __init__(self, role: Role, *, page: bool = False) -> None:
        self.role, self.page = role, page

    def __call__(
        self,
        request: Request,
        _token: Annotated[object, Depends(_bearer)] = None,
        _session: Annotated[object, Depends(_cookie)] = None,
    ) -> Actor:
        try:
            actor = authenticate(request)
        except NotAuthenticatedError:
            if self.page:
                raise SignInRequiredError() from None
            raise
        wait_s = get_context(request).rate_limiter.take(rate_key(actor))
        if wait_s > 0:
            raise TooManyRequestsError("too many requests with this credential; slow down", wait_s)
        if not actor.role.covers(self.role):
            raise ForbiddenError(f"this needs the {self.role} role; {actor.name} is {actor.role}")
        return actor


def allow_anonymous() -> None:
    """Declares a route open to anyone (see the module's docstring)."""


Viewer = Annotated[Actor, Depends(RequireRole(Role.viewer))]
Engineer = Annotated[Actor, Depends(RequireRole(Role.engineer))]
Admin = Annotated[Actor, Depends(RequireRole(Role.admin))]
PageViewer = Annotated[Actor, Depends(RequireRole(Role.viewer, page=True))]
PageAdmin = Annotated[Actor, Depends(RequireRole(Role.admin, page=True))]
Public = Annotated[None, Depends(allow_anonymous)]


def declared_access(route: object) -> Role | str | None:
    """What a route declares: its role, "public", or None when it declares nothing (which the
    route-table test refuses)."""
    dependant = getattr(route, "dependant", None)
    stack = list(dependant.dependencies) if dependant is not None else []
    while stack:
        dep = stack.pop()
        if isinstance(dep.call, RequireRole):
            return dep.call.role
        if dep.call is allow_anonymous:
            return "public"
        stack.extend(dep.dependencies)
    return None


def route_table(app: object) -> list[tuple[str, str, Role | str | None]]:
    """(path template, method, declared access) of every route the app answers, included
    routers' and those left out of the schema (pages, static files) alike."""
    from fastapi.routing import iter_route_contexts

    return [
        (route.path_format, method, declared_access(route))
        for route in iter_route_contexts(app.routes)  # type: ignore[attr-defined]
        if route.path_format is not None
        for method in sorted(route.methods or ())
    ]
