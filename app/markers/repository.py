"""Every marker query."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.markers.models import LOGGER, PRESSURE, Marker


def get(session: Session, marker_id: int) -> Marker | None:
    return session.get(Marker, marker_id)


def of_drive(
    session: Session, drive_id: int, *, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[Marker], int]:
    """A page of the drive's markers in time order, and how many it has in all."""
    query = select(Marker).where(Marker.drive_id == drive_id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    page = query.order_by(Marker.t_s, Marker.id).offset(offset).limit(limit)
    return session.scalars(page).all(), int(total)


def pressure_events_of(session: Session, drive_ids: Sequence[int]) -> Sequence[Marker]:
    """The pressure events of these drives, in drive and time order."""
    query = (
        select(Marker)
        .where(Marker.drive_id.in_(drive_ids), Marker.kind == PRESSURE)
        .order_by(Marker.drive_id, Marker.t_s)
    )
    return session.scalars(query).all()


def pressure_event_at(
    session: Session, drive_id: int, wheel: str, t_s: float, *, other_than: int | None = None
) -> Marker | None:
    query = select(Marker).where(
        Marker.drive_id == drive_id,
        Marker.kind == PRESSURE,
        Marker.wheel == wheel,
        Marker.t_s == t_s,
    )
    if other_than is not None:
        query = query.where(Marker.id != other_than)
    return session.scalars(query.limit(1)).first()


def add_from_file(session: Session, drive_id: int, notes: Sequence[Any]) -> None:
    """The logger's own markers of a new drive (`ingest.FileNote`s), in its upload's
    transaction, as kind "logger"."""
    session.add_all(
        Marker(drive_id=drive_id, t_s=n.t_s, end_s=n.end_s, kind=LOGGER, text=n.text or None)
        for n in notes
    )
