"""Password hashing: argon2id (RFC 9106's second recommended setting: 64 MiB, 3 passes, 4 lanes),
as argon2-cffi sets it by default. A hash takes ~0.15 s and 64 MiB: cheap for one login, dear
for a guesser with a stolen table."""

from __future__ import annotations

import secrets
from functools import cache

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from app.core.errors import BadInputError

MIN_PASSWORD_CHARS = 8  # NIST SP 800-63B
MAX_PASSWORD_CHARS = 1024  # long enough for any pass phrase, short of a denial of service


@cache
def _hasher() -> PasswordHasher:
    return PasswordHasher()


def check_password(password: str) -> str:
    if (
        not isinstance(password, str)
        or not MIN_PASSWORD_CHARS <= len(password) <= MAX_PASSWORD_CHARS
    ):
        raise BadInputError(
            f"password: must be {MIN_PASSWORD_CHARS}-{MAX_PASSWORD_CHARS} characters"
        )
    if "\x00" in password:
        raise BadInputError("password: must not contain NUL characters")
    return password


def hash_password(password: str) -> str:
    return _hasher().hash(check_password(password))


def verify(password_hash: str | None, password: str) -> bool:
    """Whether `password` matches; with no hash (no such user, no password set) a dummy hash is
    verified anyway, so the answer takes as long and a timer cannot tell names apart."""
    try:
        return _hasher().verify(password_hash or _dummy_hash(), password) and bool(password_hash)
    except (VerificationError, InvalidHashError):
        return False


def needs_rehash(password_hash: str) -> bool:
    return _hasher().check_needs_rehash(password_hash)


@cache
def _dummy_hash() -> str:
    return _hasher().hash(secrets.token_urlsafe(16))


def generate_password() -> str:
    """A password for a new user or a reset: 96 random bits, 16 characters."""
    return secrets.token_urlsafe(12)
