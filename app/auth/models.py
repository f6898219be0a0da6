from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, CheckConstraint, DateTime, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.auth.roles import ROLES
from app.core.db import Base, utcnow

ROLE_CHECK = "role IN ({})".format(", ".join(f"'{r}'" for r in ROLES))


class User(Base):
    """A person (or a script's service account) who may sign in. Never deleted, only disabled:
    the audit trail names users by id."""

    __tablename__ = "app_user"  # "user" is reserved in PostgreSQL
    __table_args__ = (
        CheckConstraint(ROLE_CHECK, name="role_known"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)  # lower case (auth.service)
    role: Mapped[str] = mapped_column(String(16))
    # argon2id (auth.passwords); None: no password yet, only tokens can act as the user.
    password_hash: Mapped[str | None] = mapped_column(String(200), nullable=True)
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    password_changed_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class ApiToken(Base):
    """A named API token (GitLab's personal access tokens): only its SHA-256 is stored; its role
    is at most its owner's, and is lowered with the owner's."""

    __tablename__ = "api_token"
    __table_args__ = (
        CheckConstraint(ROLE_CHECK, name="role_known"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("app_user.id"), index=True)
    name: Mapped[str] = mapped_column(String(100))
    # 256 random bits: a fast hash is enough (no dictionary to try), unlike passwords.
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))  # shown in lists to tell tokens apart
    role: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    expires_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    last_used_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class LoginSession(Base):
    """A browser's signed-in session: the cookie holds a random secret, the table its SHA-256,
    so a copy of the database signs nobody in. Its CSRF token is derived from the secret
    (`app.auth.service.csrf_token_for`), so the table holds none either. Ends at `expires_at`,
    at logout, or when the user is disabled, gets a new password or another role."""

    __tablename__ = "login_session"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("app_user.id"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(DateTime)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    address: Mapped[str | None] = mapped_column(String(64), nullable=True)


class LoginAttempt(Base):
    """A sign-in with a password, counted against the account's and the address's allowance
    before its password is checked (`app.auth.service.login`): parallel guesses queue for the
    count one by one, so no more than the allowance are ever checked. A failed attempt stays
    until it leaves the window; a successful one is removed. One still `pending` (its process
    died mid-check) counts as failed until it leaves the window."""

    __tablename__ = "login_attempt"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    account: Mapped[str] = mapped_column(String(64), index=True)
    address: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    at: Mapped[datetime] = mapped_column(DateTime, index=True)
    failed: Mapped[bool] = mapped_column(Boolean, default=False)  # False: still being checked
