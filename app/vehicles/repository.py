"""Every vehicle query."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.vehicles.models import Vehicle


def get(session: Session, vehicle_id: int) -> Vehicle | None:
    return session.get(Vehicle, vehicle_id)


def get_for_update(session: Session, vehicle_id: int) -> Vehicle | None:
    """The vehicle, its row locked until the transaction ends (on PostgreSQL; a SQLite write
    transaction holds the whole database already): a concurrent change waits, then reads what
    this one wrote."""
    return session.get(Vehicle, vehicle_id, with_for_update=True, populate_existing=True)


def get_many(session: Session, vehicle_ids: Sequence[int]) -> list[Vehicle]:
    """The vehicles that exist among these, in the order asked."""
    found = {v.id: v for v in session.scalars(select(Vehicle).where(Vehicle.id.in_(vehicle_ids)))}
    return [found[i] for i in vehicle_ids if i in found]


def by_name(session: Session, name: str) -> Vehicle | None:
    """The vehicle of that name, ignoring case."""
    return session.scalars(
        select(Vehicle).where(func.lower(Vehicle.name) == func.lower(name)).limit(1)
    ).first()


def list_all(
    session: Session,
    *,
    limit: int | None = None,
    offset: int = 0,
    ids: Sequence[int] | None = None,
) -> tuple[Sequence[Vehicle], int]:
    """A page of vehicles (of those `ids`, when given), oldest first, and how many there are
    in all."""
    where = [Vehicle.id.in_(ids)] if ids is not None else []
    total = session.scalar(select(func.count()).select_from(Vehicle).where(*where)) or 0
    query = select(Vehicle).where(*where).order_by(Vehicle.id).offset(offset).limit(limit)
    return session.scalars(query).all(), total


def add(session: Session, vehicle: Vehicle) -> Vehicle:
    session.add(vehicle)
    session.flush()
    return vehicle


def delete(session: Session, vehicle: Vehicle) -> None:
    session.delete(vehicle)
    session.flush()


def others(session: Session, vehicle_id: int) -> Sequence[Vehicle]:
    """Every vehicle but this one, oldest first."""
    return session.scalars(
        select(Vehicle).where(Vehicle.id != vehicle_id).order_by(Vehicle.id)
    ).all()
