"""The OpenAPI schema as the API really answers: test engineers generate clients from it.

FastAPI documents a validation error as a list of pydantic errors and leaves out the status
codes our handlers give; both are corrected here, once for every operation:

* every error body is ``{"detail": "<one readable sentence>"}`` (`app.main`'s handlers);
* 404 wherever a path names a resource, 400 wherever there is a body that may not parse, 409
  wherever the resource's state or another resource can conflict (results of a drive that is
  not done; a name in use), 405 with the `Allow` header for a method the path does not have.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

# (path template, method, the role it needs: a name, "public" or None)
RouteRoles = Iterable[tuple[str, str, object]]


ERROR_SCHEMA = {
    "title": "Error",
    "type": "object",
    "required": ["detail"],
    "properties": {"detail": {"type": "string", "description": "what is wrong, in one sentence"}},
}
ERROR_REF = {"$ref": "#/components/schemas/Error"}


def _error(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": ERROR_REF}}}


def truthful_openapi(app: FastAPI, roles: Callable[[FastAPI], RouteRoles]) -> dict[str, Any]:
    """The app's schema as it behaves: our error body, and each operation's required role
    (`roles`: (path, method, role) of every route, `app.auth.deps.route_table`) with the 401
    and 403 it can answer."""
    if app.openapi_schema:
        return app.openapi_schema
    schema = get_openapi(title=app.title, version=app.version, routes=app.routes)
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.pop("HTTPValidationError", None)
    components.pop("ValidationError", None)
    components["Error"] = ERROR_SCHEMA
    access = {(path, method.lower()): role for path, method, role in roles(app)}
    for path, operations in schema.get("paths", {}).items():
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            role = access.get((path, method))
            if role not in (None, "public"):
                # The role each operation needs, for clients and the route-table test.
                operation["x-required-role"] = str(role)
                responses.setdefault(
                    "401", _error("no credential, or a wrong, revoked or expired one")
                )
                responses.setdefault("403", _error(f"needs the {role} role (or a CSRF token)"))
                responses.setdefault(
                    "429",
                    {
                        **_error("too many requests with this credential"),
                        "headers": {"Retry-After": {"schema": {"type": "integer"}}},
                    },
                )
            elif role == "public":
                operation["security"] = []
                operation["x-required-role"] = "public"
            responses["422"] = _error("a parameter or a field is invalid; `detail` names it")
            if "{" in path:
                responses.setdefault("404", _error("no such resource"))
            if "requestBody" in operation:
                responses.setdefault("400", _error("the body could not be parsed"))
            if method in ("post", "patch", "put") or "{" in path:
                responses.setdefault(
                    "409",
                    _error("conflicts with the resource's state (e.g. a drive not done yet)"),
                )
            for code, response in responses.items():
                if code[0] in "45" and "content" in response:
                    response["content"] = {"application/json": {"schema": ERROR_REF}}
            responses.setdefault(
                "405",
                {
                    "description": "the path has no such method; `Allow` lists those it has",
                    "headers": {"Allow": {"schema": {"type": "string"}}},
                    "content": {"application/json": {"schema": ERROR_REF}},
                },
            )
    app.openapi_schema = schema
    return schema


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """The methods the schema documents for a concrete path (for a 405's `Allow`)."""
    patterns = getattr(app.state, "path_methods", None)
    if patterns is None:  # built once from the schema, which does not change after start
        patterns = [
            (
                re.compile(re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template))),
                sorted(method.upper() for method in operations),
            )
            for template, operations in app.openapi().get("paths", {}).items()
        ]
        app.state.path_methods = patterns
    return next((methods for pattern, methods in patterns if pattern.fullmatch(path)), [])
