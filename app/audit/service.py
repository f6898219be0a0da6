"""Recording and reading the audit trail.

A change and its event are written in one transaction (the service that changes something
records it in the same session), so there is never a change without its event, nor an event of
a change that was rolled back. Failed logins change nothing and are recorded on their own.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import date, datetime
from typing import Any

from sqlalchemy.orm import Session

from app.audit import repository
from app.audit.models import AuditEvent
from app.auth.roles import Actor
from app.core.db import Database, utcnow


def record(
    session: Session,
    actor: Actor,
    action: str,
    *,
    object_type: str | None = None,
    object_id: int | None = None,
    vehicle_id: int | None = None,
    details: dict[str, Any] | None = None,
) -> AuditEvent:
    """Append one event to the session's transaction."""
    event = AuditEvent(
        at=utcnow(),
        actor_name=actor.name[:64],
        actor_user_id=actor.user_id,
        actor_role=str(actor.role),
        via=str(actor.via),
        token_id=actor.token_id,
        address=actor.address[:64] if actor.address else None,
        action=action,
        object_type=object_type,
        object_id=object_id,
        vehicle_id=vehicle_id,
        details=_jsonable(details) if details else None,
    )
    session.add(event)
    session.flush()
    return event


def changes(before: dict[str, Any], after: dict[str, Any]) -> dict[str, list[Any]]:
    """``{field: [old, new]}`` for the fields whose value changed."""
    return {k: [before.get(k), v] for k, v in after.items() if before.get(k) != v}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, datetime | date):
        return value.isoformat()
    return value


def count_since(
    *,
    db: Database,
    action: str,
    since: datetime,
    actor_name: str | None = None,
    address: str | None = None,
) -> tuple[int, datetime | None]:
    """How many `action` events since `since` (by one name, or from one address), and the
    time of the oldest of them."""
    with db.read_session() as session:
        return repository.count_since(
            session, action=action, since=since, actor_name=actor_name, address=address
        )


def search(
    *,
    db: Database,
    actor: str | None = None,
    object_type: str | None = None,
    object_id: int | None = None,
    vehicle_id: int | None = None,
    action: str | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: int | None = None,
    offset: int = 0,
) -> tuple[Sequence[AuditEvent], int]:
    """Events, newest first, filtered; and how many match. `actor`: a user name or id;
    `action`: one action ("drive.upload") or all of a kind ("drive")."""
    with db.read_session() as session:
        return repository.search(
            session,
            actor=actor,
            object_type=object_type,
            object_id=object_id,
            vehicle_id=vehicle_id,
            action=action,
            since=since,
            until=until,
            limit=limit,
            offset=offset,
        )
