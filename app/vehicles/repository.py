"""Every vehicle query."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.vehicles.models import Vehicle


def get(session: Session, vehicle_id: int) -> Vehicle | None:
    return session.get(Vehicle, vehicle_id)


def by_name(session: Session, name: str) -> Vehicle | None:
    """The vehicle of that name, ignoring case."""
    return session.scalars(
        select(Vehicle).where(func.lower(Vehicle.name) == name.lower()).limit(1)
    ).first()


def list_all(session: Session) -> Sequence[Vehicle]:
    return session.scalars(select(Vehicle).order_by(Vehicle.id)).all()


def add(session: Session, vehicle: Vehicle) -> Vehicle:
    session.add(vehicle)
    session.flush()
    return vehicle


def delete(session: Session, vehicle: Vehicle) -> None:
    session.delete(vehicle)
    session.flush()
