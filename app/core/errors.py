"""Domain errors carry their HTTP status; one handler renders them as ``{"detail": ...}``."""

from __future__ import annotations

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
