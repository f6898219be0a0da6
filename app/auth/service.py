"""Users, API tokens, login sessions, and telling who a credential belongs to.

Every change here is recorded in the audit trail in its own transaction (`app.audit`). Secrets
(passwords, tokens, session cookies) are never stored: passwords as argon2id, tokens and
cookies - 256 random bits each - as SHA-256.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import logging
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timedelta

from sqlalchemy.exc import DBAPIError

from app.audit import service as audit
from app.auth import passwords, repository
from app.auth.models import ApiToken, LoginAttempt, LoginSession, User
from app.auth.roles import Actor, Role, Via
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.core.errors import (
    BadInputError,
    ConflictError,
    ForbiddenError,
    NotAuthenticatedError,
    NotFoundError,
    TooManyRequestsError,
    found,
)

# Lower case letters, digits and . _ @ -: a login name, or an e-mail address's local part.
NAME_PATTERN = r"^[a-z0-9][a-z0-9._@-]{0,63}$"
TOKEN_PREFIX = "tpms_"  # lets secret scanners (and people) recognise a leaked token
log = logging.getLogger(__name__)
MAX_TOKEN_DAYS = 3660
# Live (unrevoked, unexpired) tokens a user may hold: a script or two per purpose, with room;
# not a way around the per-user rate allowance or an audit trail of thousands.
MAX_TOKENS_PER_USER = 50
# last_used_at is written at most this often per token: a script's every request would
# otherwise be a write, and on SQLite writes queue.
LAST_USED_RESOLUTION = timedelta(seconds=60)
BOOTSTRAP_NAME = "bootstrap"


def normalise_name(name: str) -> str:
    """A user name as stored: trimmed, lower case; BadInputError naming the rule otherwise."""
    value = (name or "").strip().lower()
    if not re.fullmatch(NAME_PATTERN, value):
        raise BadInputError(
            "name: 1-64 letters, digits, '.', '_', '@' or '-', starting with a letter or digit"
        )
    return value


def _digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def _user_details(user: User) -> dict[str, object]:
    return {"name": user.name, "role": user.role, "disabled": user.disabled}


# --- users ---------------------------------------------------------------------------------


def create_user(
    *, db: Database, actor: Actor, name: str, role: Role, password: str | None = None
) -> User:
    """A new user; with a password they can sign in, without one only their tokens act."""
    name = normalise_name(name)
    password_hash = passwords.hash_password(password) if password is not None else None
    with db.write_session() as session:
        if repository.user_by_name(session, name) is not None:
            raise ConflictError(f"a user named {name!r} already exists")
        user = User(
            name=name,
            role=str(role),
            password_hash=password_hash,
            disabled=False,
            created_at=utcnow(),
            password_changed_at=utcnow() if password_hash else None,
        )
        session.add(user)
        session.flush()
        audit.record(
            session,
            actor,
            "user.create",
            object_type="user",
            object_id=user.id,
            details=_user_details(user),
        )
    return user


def list_users(
    *, db: Database, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[User], int]:
    """A page of users (all without `limit`: the CLI's list), and how many there are."""
    with db.read_session() as session:
        return repository.users(session, limit=limit, offset=offset)


def get_user(*, db: Database, user_id: int) -> User:
    with db.read_session() as session:
        return found(repository.user(session, user_id), "user", user_id)


def user_named(*, db: Database, name: str) -> User:
    with db.read_session() as session:
        user = repository.user_by_name(session, name.strip().lower())
    if user is None:
        raise NotFoundError(f"no user is named {name.strip().lower()!r}")
    return user


def update_user(
    *,
    db: Database,
    actor: Actor,
    user_id: int,
    role: Role | None = None,
    disabled: bool | None = None,
    password: str | None = None,
) -> User:
    """Change a user's role, disable or enable them, or set their password. Any of these ends
    their open sessions (a lowered role must not live on in a browser); a disabled user's
    tokens are refused until they are enabled again."""
    password_hash = passwords.hash_password(password) if password is not None else None
    if actor.user_id == user_id and (disabled or (role is not None and role != actor.role)):
        # Nobody locks themselves out; another admin (or the command line) can.
        raise ConflictError("you cannot disable yourself or change your own role")
    now = utcnow()
    with db.write_session() as session:
        admins: list[int] = []
        if role is not None or disabled:
            # Two admins demoting each other at once must not leave none: the second waits for
            # the first, then counts the admins it left.
            admins = repository.lock_active_admins(session)
        user = found(repository.user_for_update(session, user_id), "user", user_id)
        before = _user_details(user)
        demoted = (role is not None and role != Role.admin) or bool(disabled)
        if demoted and admins == [user.id]:
            raise ConflictError(
                f"{user.name} is the last enabled admin: make another user admin first"
            )
        if role is not None:
            user.role = str(role)
        if disabled is not None:
            user.disabled = disabled
        if password_hash is not None:
            user.password_hash = password_hash
            user.password_changed_at = now
        changed = audit.changes(before, _user_details(user))
        if changed or password_hash is not None:
            ended = repository.end_sessions(session, user_id, now)
            if "role" in changed:
                audit.record(
                    session,
                    actor,
                    "user.set_role",
                    object_type="user",
                    object_id=user_id,
                    details={"role": changed["role"]},
                )
            if "disabled" in changed:
                action = "user.disable" if user.disabled else "user.enable"
                audit.record(session, actor, action, object_type="user", object_id=user_id)
            if password_hash is not None:
                audit.record(
                    session, actor, "user.set_password", object_type="user", object_id=user_id
                )
            if ended:
                audit.record(
                    session,
                    actor,
                    "session.end_all",
                    object_type="user",
                    object_id=user_id,
                    details={"sessions": ended},
                )
    return user


# --- API tokens ----------------------------------------------------------------------------


@dataclass(frozen=True)
class NewToken:
    token: ApiToken
    secret: str  # shown once, never stored


def create_token(
    *,
    db: Database,
    actor: Actor,
    name: str,
    role: Role | None = None,
    expires_in_days: int | None = None,
    user_id: int | None = None,
) -> NewToken:
    """A new token for the actor (or, by an admin, for `user_id`), with the owner's role or a
    lower one; it is returned with its secret, which only this answer ever holds."""
    owner_id = user_id if user_id is not None else actor.user_id
    if owner_id is None:  # the caller's state, not the request, is what stands in the way
        raise ConflictError(
            "the bootstrap token belongs to no user: create a user (POST /api/users) and give "
            "them a token (user_id)"
        )
    if owner_id != actor.user_id and not actor.role.covers(Role.admin):
        raise ForbiddenError("only an admin may create tokens for another user")
    name = (name or "").strip()
    if not 1 <= len(name) <= 100 or "\x00" in name:
        raise BadInputError("name: 1-100 characters, e.g. 'nightly export'")
    if expires_in_days is not None and not 1 <= expires_in_days <= MAX_TOKEN_DAYS:
        raise BadInputError(f"expires_in_days: 1-{MAX_TOKEN_DAYS}")
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    now = utcnow()
    with db.write_session() as session:
        # Locked, so that tokens created at once are counted one after the other.
        owner = found(repository.user_for_update(session, owner_id), "user", owner_id)
        if repository.live_tokens(session, owner_id, now) >= MAX_TOKENS_PER_USER:
            raise ConflictError(
                f"{owner.name} holds {MAX_TOKENS_PER_USER} live tokens, the most a user may: "
                "revoke one first (DELETE /api/tokens/{id})"
            )
        owner_role = Role(owner.role)
        granted = role or owner_role
        if not owner_role.covers(granted) or not actor.role.covers(granted):
            raise ForbiddenError(
                f"role: a token may not exceed its owner's role ({owner_role}) or yours "
                f"({actor.role})"
            )
        token = ApiToken(
            user_id=owner_id,
            name=name,
            token_hash=_digest(secret),
            prefix=secret[: len(TOKEN_PREFIX) + 6],
            role=str(granted),
            created_at=now,
            expires_at=now + timedelta(days=expires_in_days) if expires_in_days else None,
        )
        session.add(token)
        session.flush()
        audit.record(
            session,
            actor,
            "token.create",
            object_type="token",
            object_id=token.id,
            details={
                "owner": owner.name,
                "name": name,
                "role": str(granted),
                "expires_at": token.expires_at,
            },
        )
    return NewToken(token, secret)


def list_tokens(
    *,
    db: Database,
    actor: Actor,
    user_id: int | None = None,
    limit: int | None = None,
    offset: int = 0,
) -> tuple[Sequence[ApiToken], int]:
    """A page of the actor's own tokens; an admin may ask for one user's (`user_id`) or, with
    0, all; and how many there are."""
    if user_id is not None and user_id != actor.user_id and not actor.role.covers(Role.admin):
        raise ForbiddenError("only an admin may list another user's tokens")
    if user_id is None and actor.user_id is None:
        return [], 0  # the bootstrap token has no tokens of its own
    owner = actor.user_id if user_id is None else (user_id or None)  # 0: everyone's
    with db.read_session() as session:
        return repository.tokens(session, owner, limit=limit, offset=offset)


def revoke_token(*, db: Database, actor: Actor, token_id: int) -> ApiToken:
    """Revoke one of the actor's tokens, or (an admin) anyone's. Another user's token is "not
    found" to a non-admin: its id tells them nothing."""
    with db.write_session() as session:
        token = repository.token(session, token_id)
        if token is not None and token.user_id != actor.user_id:
            token = token if actor.role.covers(Role.admin) else None
        token = found(token, "token", token_id)
        if token.revoked_at is None:
            token.revoked_at = utcnow()
            audit.record(
                session,
                actor,
                "token.revoke",
                object_type="token",
                object_id=token.id,
                details={"name": token.name},
            )
    return token


# --- who is asking -------------------------------------------------------------------------


def authenticate_token(
    *, db: Database, settings: Settings, secret: str, address: str | None
) -> Actor:
    """The actor an API token acts as; NotAuthenticatedError if it is unknown, revoked,
    expired, or its user is disabled."""
    if settings.bootstrap_token and hmac.compare_digest(
        secret.encode(), settings.bootstrap_token.encode()
    ):
        return Actor(name=BOOTSTRAP_NAME, role=Role.admin, via=Via.bootstrap, address=address)
    with db.read_session() as session:
        found = repository.token_with_owner(session, _digest(secret))
    if found is None:
        raise NotAuthenticatedError("unknown API token")
    token, owner = found
    now = utcnow()
    if token.revoked_at is not None:
        raise NotAuthenticatedError("this API token was revoked")
    if token.expires_at is not None and token.expires_at <= now:
        raise NotAuthenticatedError("this API token has expired")
    if owner.disabled:
        raise NotAuthenticatedError("this API token's user is disabled")
    if token.last_used_at is None or now - token.last_used_at >= LAST_USED_RESOLUTION:
        # Best effort: a read must not fail because the database cannot take a write now (a
        # full disk, a read-only file); the time is written at the next request that can.
        try:
            with db.write_session() as session:
                repository.touch_token(session, token.id, now)
        except (DBAPIError, OSError) as exc:
            log.warning("could not note token %d's last use (%s); going on", token.id, exc)
    # A token never acts above its owner's role of today (a demoted user's tokens follow).
    role = min(Role(token.role), Role(owner.role), key=lambda r: r.rank)
    return Actor(
        name=owner.name,
        role=role,
        via=Via.token,
        user_id=owner.id,
        token_id=token.id,
        address=address,
    )


@dataclass(frozen=True)
class SignedIn:
    actor: Actor
    csrf_token: str
    expires_at: datetime


def authenticate_session(*, db: Database, secret: str, address: str | None) -> SignedIn:
    """The actor a session cookie acts as; NotAuthenticatedError once it has ended."""
    with db.read_session() as session:
        found = repository.session_with_user(session, _digest(secret))
    if found is None or found[0].revoked_at is not None:
        raise NotAuthenticatedError("not signed in (the session has ended); sign in again")
    login, user = found
    if login.expires_at <= utcnow():
        raise NotAuthenticatedError("the session has expired; sign in again")
    if user.disabled:
        raise NotAuthenticatedError("this user is disabled")
    actor = Actor(
        name=user.name,
        role=Role(user.role),
        via=Via.session,
        user_id=user.id,
        session_id=login.id,
        address=address,
    )
    return SignedIn(actor, csrf_token_for(secret), login.expires_at)


def csrf_token_for(secret: str) -> str:
    """The CSRF token of the session whose cookie holds `secret` (synchronizer token): sent
    back by the page in X-CSRF-Token on every change. Derived, not stored: the database keeps
    only the secret's hash, so it holds neither."""
    mac = hmac.new(secret.encode(), b"tpms csrf token", hashlib.sha256).digest()
    return base64.urlsafe_b64encode(mac).rstrip(b"=").decode()


@dataclass(frozen=True)
class NewSession:
    user: User
    secret: str  # the cookie's value
    csrf_token: str
    expires_at: datetime


def login(
    *, db: Database, settings: Settings, name: str, password: str, address: str | None
) -> NewSession:
    """Sign in with a name and password. Refused with 429 while the account or the address has
    too many recent failures (right password or not), else 401 on any mismatch, saying the same
    whatever was wrong. Every attempt is in the audit trail."""
    tried = (name or "").strip().lower()[:64]
    attempt = Actor(name=tried or "-", role=Role.viewer, via=Via.password, address=address)
    attempt_id = _admit(db, settings, attempt)
    try:
        user = None
        if re.fullmatch(NAME_PATTERN, tried):
            with db.read_session() as session:
                user = repository.user_by_name(session, tried)
        matches = passwords.verify(user.password_hash if user else None, password or "")
    except BaseException:
        with db.write_session() as session:
            repository.settle_login_attempt(session, attempt_id, failed=True)
        raise
    if user is None or not matches or user.disabled:
        reason = (
            "no such user" if user is None else "wrong password" if not matches else "user disabled"
        )
        with db.write_session() as session:
            repository.settle_login_attempt(session, attempt_id, failed=True)
            audit.record(
                session,
                replace(attempt, user_id=user.id if user else None),
                "auth.login_failed",
                object_type="user",
                object_id=user.id if user else None,
                details={"reason": reason},
            )
        raise NotAuthenticatedError("wrong name or password")
    secret = secrets.token_urlsafe(32)
    csrf = csrf_token_for(secret)
    now = utcnow()
    expires_at = now + timedelta(seconds=settings.session_ttl_s)
    with db.write_session() as session:
        repository.settle_login_attempt(session, attempt_id, failed=False)
        if user.password_hash and passwords.needs_rehash(user.password_hash):
            fresh = repository.user(session, user.id)
            if fresh is not None:
                fresh.password_hash = passwords.hash_password(password)
        login_session = LoginSession(
            user_id=user.id,
            token_hash=_digest(secret),
            created_at=now,
            expires_at=expires_at,
            address=address,
        )
        session.add(login_session)
        session.flush()
        actor = Actor(
            name=user.name,
            role=Role(user.role),
            via=Via.password,
            user_id=user.id,
            session_id=login_session.id,
            address=address,
        )
        audit.record(session, actor, "auth.login", object_type="user", object_id=user.id)
    return NewSession(user, secret, csrf, expires_at)


def _admit(db: Database, settings: Settings, attempt: Actor) -> int:
    """Count the attempt against the account's and the address's allowance and admit it (the
    id of its row, to settle once the password is checked), or refuse it with 429. The count
    and the row are one transaction that attempts of the same account or address take one at
    a time (`repository.queue_for_login_count`), so parallel guesses cannot all pass a count
    that none of them has added to yet; attempts still being checked count as failures."""
    now = utcnow()
    since = now - timedelta(seconds=settings.login_window_s)
    checks: list[tuple[str, int, dict[str, str]]] = [
        ("account", settings.login_max_failures_per_account, {"account": attempt.name}),
    ]
    if attempt.address:
        checks.append(
            ("address", settings.login_max_failures_per_address, {"address": attempt.address})
        )
    refused: tuple[str, float] | None = None
    with db.write_session() as session:
        keys = [f"{what}:{value}" for what, _, where in checks for value in where.values()]
        repository.queue_for_login_count(session, keys)
        repository.forget_login_attempts(session, since)
        for what, limit, where in checks:
            count, oldest = repository.login_attempts_since(session, since, **where)
            if count >= limit and oldest is not None:
                refused = (what, (oldest - since).total_seconds())
                audit.record(session, attempt, "auth.login_throttled", details={"by": what})
                break
        else:
            row = LoginAttempt(account=attempt.name, address=attempt.address, at=now)
            session.add(row)
            session.flush()
            return row.id
    assert refused is not None  # admitted attempts returned above
    what, retry_s = refused
    raise TooManyRequestsError(
        f"too many failed logins for this {what}; try again in {int(retry_s) + 1} s", retry_s
    )


def logout(*, db: Database, actor: Actor) -> None:
    """End the actor's session (a no-op for a token: revoke it instead)."""
    if actor.session_id is None:
        return
    with db.write_session() as session:
        login_session = repository.login_session(session, actor.session_id)
        if login_session is not None and login_session.revoked_at is None:
            login_session.revoked_at = utcnow()
            audit.record(session, actor, "auth.logout", object_type="user", object_id=actor.user_id)
