"""Vehicle use cases. Every write goes through here, so a role check can be added in one place."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import Session

from app.core.errors import ConflictError, NotFoundError
from app.vehicles import repository
from app.vehicles.models import Vehicle
from app.vehicles.schemas import VehicleCreate, VehicleUpdate


def create(*, session: Session, data: VehicleCreate) -> Vehicle:
    """Register a vehicle and its ABS specification; names are unique (ignoring case)."""
    _require_unique_name(session, data.name, None)
    return repository.add(session, Vehicle(**data.model_dump()))


def _require_unique_name(session: Session, name: str, vehicle_id: int | None) -> None:
    clash = repository.by_name(session, name)
    if clash is not None and clash.id != vehicle_id:
        raise ConflictError(f"vehicle {clash.id} is already named {clash.name!r}")


def get(*, session: Session, vehicle_id: int) -> Vehicle:
    """The vehicle, or NotFoundError."""
    vehicle = repository.get(session, vehicle_id)
    if vehicle is None:
        raise NotFoundError(f"vehicle {vehicle_id} does not exist")
    return vehicle


def list_all(
    *, session: Session, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[Vehicle], int]:
    """A page of vehicles, oldest first, and the total."""
    return repository.list_all(session, limit=limit, offset=offset)


def update(*, session: Session, vehicle_id: int, data: VehicleUpdate) -> Vehicle:
    """Change the given fields. ABS changes apply to drives processed afterwards (reprocess)."""
    vehicle = get(session=session, vehicle_id=vehicle_id)
    changes = data.model_dump(exclude_unset=True)
    if changes.get("name") is not None:
        _require_unique_name(session, changes["name"], vehicle_id)
    for key, value in changes.items():
        setattr(vehicle, key, value)
    session.flush()
    return vehicle


def delete(*, session: Session, vehicle_id: int) -> list[str]:
    """Delete the vehicle with its drives; returns the hashes of uploads no longer referenced."""
    from app.drives import repository as drives

    vehicle = get(session=session, vehicle_id=vehicle_id)
    hashes = drives.hashes_for_vehicle(session, vehicle_id)
    repository.delete(session, vehicle)
    return [h for h in hashes if not drives.hash_in_use(session, h)]
