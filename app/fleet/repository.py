"""The fleet summary's queries: a page of vehicles in the order asked for, and for the vehicles
of one page their drive counts and latest drives. Each is one statement whatever the page's size,
so a page costs the same at 5 vehicles and at 500."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.drives.models import Drive
from app.vehicles.models import Vehicle

FleetSort = Literal["name", "-name", "id", "-id", "last_drive", "-last_drive"]


def _when():
    """When a drive was driven: its start, or its upload when the file did not say."""
    return func.coalesce(Drive.started_at, Drive.created_at)


def page(
    session: Session, *, sort: FleetSort, limit: int, offset: int
) -> tuple[Sequence[Vehicle], int]:
    """A page of vehicles in `sort` order ("-": descending; ties by id), and the total."""
    total = session.scalar(select(func.count()).select_from(Vehicle)) or 0
    descending = sort.startswith("-")
    key = sort.lstrip("-")
    query = select(Vehicle)
    if key == "last_drive":
        last = (
            select(Drive.vehicle_id, func.max(_when()).label("at"))
            .group_by(Drive.vehicle_id)
            .subquery()
        )
        query = query.outerjoin(last, last.c.vehicle_id == Vehicle.id)
        order = last.c.at.desc().nulls_last() if descending else last.c.at.asc().nulls_last()
        query = query.order_by(order, Vehicle.id)
    else:
        column = func.lower(Vehicle.name) if key == "name" else Vehicle.id
        query = query.order_by(column.desc() if descending else column.asc(), Vehicle.id)
    return session.scalars(query.offset(offset).limit(limit)).all(), total


def drive_counts(session: Session, vehicle_ids: Sequence[int]) -> dict[int, dict[str, int]]:
    """Per vehicle: how many of its drives are in each status."""
    rows = session.execute(
        select(Drive.vehicle_id, Drive.status, func.count())
        .where(Drive.vehicle_id.in_(vehicle_ids))
        .group_by(Drive.vehicle_id, Drive.status)
    )
    counts: dict[int, dict[str, int]] = {}
    for vehicle_id, status, n in rows:
        counts.setdefault(vehicle_id, {})[status] = n
    return counts


def latest_drives(session: Session, vehicle_ids: Sequence[int]) -> dict[int, Drive]:
    """Per vehicle: its latest drive by when it was driven (then by id), the order the verdict
    judges drives in."""
    ranked = select(
        Drive.id,
        func.row_number()
        .over(partition_by=Drive.vehicle_id, order_by=(_when().desc(), Drive.id.desc()))
        .label("rank"),
    ).where(Drive.vehicle_id.in_(vehicle_ids))
    latest = ranked.subquery()
    drives = session.scalars(
        select(Drive).join(latest, latest.c.id == Drive.id).where(latest.c.rank == 1)
    )
    return {d.vehicle_id: d for d in drives}
