"""Every query of the audit trail."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.audit.models import AuditEvent


def count_since(
    session: Session,
    *,
    action: str,
    since: datetime,
    actor_name: str | None = None,
    address: str | None = None,
) -> tuple[int, datetime | None]:
    """How many `action` events since `since` (by one name, or from one address), and the
    time of the oldest of them."""
    query = select(func.count(AuditEvent.id), func.min(AuditEvent.at)).where(
        AuditEvent.action == action, AuditEvent.at >= since
    )
    if actor_name is not None:
        query = query.where(AuditEvent.actor_name == actor_name)
    if address is not None:
        query = query.where(AuditEvent.address == address)
    count, oldest = session.execute(query).one()
    return int(count), oldest


def search(
    session: Session,
    *,
    actor: str | None,
    object_type: str | None,
    object_id: int | None,
    vehicle_id: int | None,
    action: str | None,
    since: datetime | None,
    until: datetime | None,
    limit: int | None,
    offset: int,
) -> tuple[Sequence[AuditEvent], int]:
    query = select(AuditEvent)
    if actor is not None:
        query = query.where(
            AuditEvent.actor_user_id == int(actor)
            if actor.isdigit()
            else AuditEvent.actor_name == actor.strip().lower()
        )
    if object_type is not None:
        query = query.where(AuditEvent.object_type == object_type)
    if object_id is not None:
        query = query.where(AuditEvent.object_id == object_id)
    if vehicle_id is not None:
        query = query.where(AuditEvent.vehicle_id == vehicle_id)
    if action is not None:
        # "drive" matches every drive action, "drive.upload" only that one; "%" and "_" are
        # characters of the name, not wildcards.
        prefix = action.rstrip(".") + "."
        query = query.where(
            (AuditEvent.action == action) | AuditEvent.action.startswith(prefix, autoescape=True)
        )
    if since is not None:
        query = query.where(AuditEvent.at >= since)
    if until is not None:
        query = query.where(AuditEvent.at <= until)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    query = query.order_by(AuditEvent.id.desc()).offset(offset)
    if limit is not None:
        query = query.limit(limit)
    return session.scalars(query).all(), int(total)
