"""Domain errors carry their HTTP status; one handler renders them as ``{"detail": ...}``."""

from __future__ import annotations

import errno
from typing import TypeVar

T = TypeVar("T")


class DomainError(Exception):
    status_code = 400

    def __init__(self, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers or {}


class NotFoundError(DomainError):
    status_code = 404


def found(row: T | None, kind: str, row_id: int) -> T:
    """`row`, or the 404 every lookup by id answers: "<kind> <id> does not exist"."""
    if row is None:
        raise NotFoundError(f"{kind} {row_id} does not exist")
    return row


class BadInputError(DomainError):
    status_code = 422


class TooLargeError(DomainError):
    status_code = 413


class ConflictError(DomainError):
    status_code = 409


class NotAuthenticatedError(DomainError):
    """No credential, or one that is wrong, revoked or expired."""

    status_code = 401

    def __init__(self, detail: str) -> None:
        super().__init__(detail, {"WWW-Authenticate": "Bearer"})


class ForbiddenError(DomainError):
    """A valid credential whose role is below the one the route needs."""

    status_code = 403


class TooManyRequestsError(DomainError):
    status_code = 429

    def __init__(self, detail: str, retry_after_s: float) -> None:
        # Whole seconds, at least 1 (RFC 9110: delay-seconds).
        super().__init__(detail, {"Retry-After": str(max(1, int(retry_after_s + 0.999)))})


class UploadStalledError(DomainError):
    status_code = 408  # Request Timeout


class ServiceUnavailableError(DomainError):
    """The database (or the disk under it) cannot serve the request now; worth a retry."""

    status_code = 503

    def __init__(self, detail: str, retry_after_s: float = 5.0) -> None:
        super().__init__(detail, {"Retry-After": str(max(1, int(retry_after_s + 0.999)))})


class StorageFullError(DomainError):
    status_code = 507  # Insufficient Storage (RFC 4918)


_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT}
# PostgreSQL's "insufficient resources" (53100 disk full, 53200 out of memory, ...) and
# "connection exception" classes; SQLite says it in words.
_PG_FULL = "53100"


def as_unavailable(exc: BaseException) -> DomainError | None:
    """What a failure of the storage under the service means to a client: the disk is full
    (507), or the database cannot be reached or written now (503 with Retry-After); None for
    anything else (a fault of ours: 500)."""
    from sqlalchemy.exc import DBAPIError, DisconnectionError  # only when something failed

    if isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS:
        return StorageFullError("the server's storage is full; an administrator must free space")
    if isinstance(exc, OSError) and exc.errno == errno.EROFS:
        return ServiceUnavailableError("the server's storage is read-only; try again later")
    if isinstance(exc, DisconnectionError):
        return ServiceUnavailableError("the database cannot be reached; try again shortly")
    if isinstance(exc, DBAPIError):
        text = str(exc.orig if exc.orig is not None else exc).lower()
        code = getattr(exc.orig, "sqlstate", None) or getattr(exc.orig, "pgcode", None)
        if "database or disk is full" in text or code == _PG_FULL:
            return StorageFullError(
                "the server's storage is full; an administrator must free space"
            )
        if "readonly database" in text or "read-only" in text:
            return ServiceUnavailableError("the database is read-only on the server; try later")
        if exc.connection_invalidated or _is_connection_failure(exc):
            return ServiceUnavailableError("the database cannot be reached; try again shortly")
    return None


def _is_connection_failure(exc: BaseException) -> bool:
    from sqlalchemy.exc import InterfaceError, OperationalError

    if isinstance(exc, InterfaceError):
        return True
    if not isinstance(exc, OperationalError):
        return False
    code = getattr(exc.orig, "sqlstate", None) or ""
    if code:  # PostgreSQL: class 08 (connection), 57P (operator intervention: a shutdown)
        return code.startswith(("08", "57P"))
    # No code: the driver never reached a server; SQLite: locked past its busy timeout.
    text = str(exc.orig).lower()
    return any(
        sign in text for sign in ("connect", "server closed", "terminat", "database is locked")
    )
