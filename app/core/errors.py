"""Domain errors carry their HTTP status; one handler renders them as ``{"detail": ...}``."""

from __future__ import annotations


class DomainError(Exception):
    status_code = 400

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class NotFoundError(DomainError):
    status_code = 404


class BadInputError(DomainError):
    status_code = 422


class TooLargeError(DomainError):
    status_code = 413


class ConflictError(DomainError):
    status_code = 409
