"""Every query of users, tokens, login sessions and login attempts."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.auth.models import ApiToken, LoginAttempt, LoginSession, User
from app.auth.roles import Role
from app.core.db import rows_changed


def user(session: Session, user_id: int) -> User | None:
    return session.get(User, user_id)


def lock_active_admins(session: Session) -> list[int]:
    """The ids of the enabled admins, their rows locked (in id order, so that two changes
    never wait for each other) until the transaction ends; on SQLite the write transaction
    holds the database already. A change waiting here reads the rows as the one before it
    left them."""
    query = (
        select(User.id)
        .where(User.role == str(Role.admin), User.disabled.is_(False))
        .order_by(User.id)
        .with_for_update()
    )
    return list(session.scalars(query))


def user_for_update(session: Session, user_id: int) -> User | None:
    return session.get(User, user_id, with_for_update=True, populate_existing=True)


def user_by_name(session: Session, name: str) -> User | None:
    return session.scalar(select(User).where(User.name == name))


def users(
    session: Session, *, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[User], int]:
    """A page of users, oldest first, and how many there are."""
    total = session.scalar(select(func.count()).select_from(User)) or 0
    query = select(User).order_by(User.id).offset(offset).limit(limit)
    return session.scalars(query).all(), total


def token(session: Session, token_id: int) -> ApiToken | None:
    return session.get(ApiToken, token_id)


def token_with_owner(session: Session, token_hash: str) -> tuple[ApiToken, User] | None:
    row = session.execute(
        select(ApiToken, User)
        .join(User, User.id == ApiToken.user_id)
        .where(ApiToken.token_hash == token_hash)
    ).first()
    return None if row is None else (row[0], row[1])


def tokens(
    session: Session, user_id: int | None, *, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[ApiToken], int]:
    """A page of one user's tokens (None: everyone's), oldest first, and how many there are."""
    where = [] if user_id is None else [ApiToken.user_id == user_id]
    total = session.scalar(select(func.count()).select_from(ApiToken).where(*where)) or 0
    query = select(ApiToken).where(*where).order_by(ApiToken.id).offset(offset).limit(limit)
    return session.scalars(query).all(), total


def touch_token(session: Session, token_id: int, at: datetime) -> None:
    session.execute(update(ApiToken).where(ApiToken.id == token_id).values(last_used_at=at))


def session_with_user(session: Session, token_hash: str) -> tuple[LoginSession, User] | None:
    row = session.execute(
        select(LoginSession, User)
        .join(User, User.id == LoginSession.user_id)
        .where(LoginSession.token_hash == token_hash)
    ).first()
    return None if row is None else (row[0], row[1])


def login_session(session: Session, session_id: int) -> LoginSession | None:
    return session.get(LoginSession, session_id)


def end_sessions(session: Session, user_id: int, at: datetime) -> int:
    """Revoke every open session of the user; how many there were."""
    return rows_changed(
        session,
        update(LoginSession)
        .where(LoginSession.user_id == user_id, LoginSession.revoked_at.is_(None))
        .values(revoked_at=at),
    )


def live_tokens(session: Session, user_id: int, now: datetime) -> int:
    """How many of the user's tokens are neither revoked nor expired."""
    query = select(func.count(ApiToken.id)).where(
        ApiToken.user_id == user_id,
        ApiToken.revoked_at.is_(None),
        (ApiToken.expires_at.is_(None)) | (ApiToken.expires_at > now),
    )
    return int(session.scalar(query) or 0)


def queue_for_login_count(session: Session, keys: Sequence[str]) -> None:
    """Make other sign-ins of these accounts or addresses wait until this transaction ends
    (PostgreSQL: transaction-level advisory locks, taken in one order; a SQLite write
    transaction holds the whole database already)."""
    if session.get_bind().dialect.name != "postgresql":
        return
    for key in sorted(set(keys)):
        session.execute(select(func.pg_advisory_xact_lock(func.hashtext(key))))


def login_attempts_since(
    session: Session, since: datetime, *, account: str | None = None, address: str | None = None
) -> tuple[int, datetime | None]:
    """How many attempts (failed, or still being checked) of the account or from the address
    since `since`, and the time of the oldest."""
    query = select(func.count(LoginAttempt.id), func.min(LoginAttempt.at)).where(
        LoginAttempt.at >= since
    )
    if account is not None:
        query = query.where(LoginAttempt.account == account)
    if address is not None:
        query = query.where(LoginAttempt.address == address)
    count, oldest = session.execute(query).one()
    return int(count), oldest


def forget_login_attempts(session: Session, before: datetime) -> None:
    session.execute(delete(LoginAttempt).where(LoginAttempt.at < before))


def settle_login_attempt(session: Session, attempt_id: int, *, failed: bool) -> None:
    if failed:
        session.execute(
            update(LoginAttempt).where(LoginAttempt.id == attempt_id).values(failed=True)
        )
    else:
        session.execute(delete(LoginAttempt).where(LoginAttempt.id == attempt_id))
