"""The fleet summary: each vehicle of a page with its drive counts, its latest drive and the
verdict on its tires now, so the fleet page needs one request whatever the fleet's size."""

from __future__ import annotations

from collections.abc import Callable

from app.calibrations import assessment
from app.core.db import Database
from app.core.errors import NotFoundError
from app.fleet import repository
from app.fleet.repository import FleetSort
from app.fleet.schemas import DriveCounts, FleetVehicleRead, LastDrive
from app.vehicles.schemas import VehicleRead


def fleet_page(
    *,
    db: Database,
    sort: FleetSort,
    limit: int,
    offset: int,
    wake: Callable[[int], object] | None = None,
) -> tuple[list[FleetVehicleRead], int]:
    """A page of the fleet in `sort` order, and how many vehicles there are in all."""
    with db.read_session() as session:
        vehicles, total = repository.page(session, sort=sort, limit=limit, offset=offset)
        ids = [v.id for v in vehicles]
        counts = repository.drive_counts(session, ids)
        latest = repository.latest_drives(session, ids)
        rows = [
            (
                VehicleRead.of(v),
                DriveCounts.of(counts.get(v.id, {})),
                None
                if (d := latest.get(v.id)) is None
                else LastDrive.model_validate(d, from_attributes=True),
            )
            for v in vehicles
        ]
    page = []
    for vehicle, drive_counts, last_drive in rows:
        # Each verdict is its vehicle's stored judgement (a few small queries and one state).
        try:
            status = assessment.vehicle_status(db=db, vehicle_id=vehicle.id, wake=wake)
        except NotFoundError:
            continue  # deleted since the page was read
        page.append(
            FleetVehicleRead(
                vehicle=vehicle, drives=drive_counts, last_drive=last_drive, status=status
            )
        )
    return page, total
