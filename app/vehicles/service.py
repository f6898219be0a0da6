"""Vehicle use cases. Every write goes through here and is recorded in the audit trail in the
same transaction.

The functions that take a `db` are the use cases: each is one transaction, which it opens (no
router opens a session). `get` and `delete_in` take the caller's session: other services use
them inside transactions of their own (a drive's upload reads its vehicle; deleting a vehicle
is the drives service's, which also deletes the files)."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.core.db import Database
from app.core.errors import ConflictError, found
from app.vehicles import repository
from app.vehicles.models import Vehicle
from app.vehicles.schemas import VehicleCreate, VehicleUpdate


def create(*, db: Database, actor: Actor, data: VehicleCreate) -> Vehicle:
    """Register a vehicle and its ABS specification; names are unique (ignoring case)."""
    with db.write_session() as session:
        _require_unique_name(session, data.name, None)
        vehicle = repository.add(session, Vehicle(**data.model_dump()))
        audit.record(
            session,
            actor,
            "vehicle.create",
            object_type="vehicle",
            object_id=vehicle.id,
            vehicle_id=vehicle.id,
            details=data.model_dump(),
        )
        return vehicle


def _require_unique_name(session: Session, name: str, vehicle_id: int | None) -> None:
    clash = repository.by_name(session, name)
    if clash is not None and clash.id != vehicle_id:
        raise ConflictError(f"vehicle {clash.id} is already named {clash.name!r}")


def get(*, session: Session, vehicle_id: int) -> Vehicle:
    """The vehicle, or NotFoundError, in the caller's transaction."""
    return found(repository.get(session, vehicle_id), "vehicle", vehicle_id)


def read(*, db: Database, vehicle_id: int) -> Vehicle:
    """The vehicle, or NotFoundError."""
    with db.read_session() as session:
        return get(session=session, vehicle_id=vehicle_id)


def list_all(
    *, db: Database, limit: int | None = None, offset: int = 0, ids: Sequence[int] | None = None
) -> tuple[Sequence[Vehicle], int]:
    """A page of vehicles (of those `ids`, when given), oldest first, and the total."""
    with db.read_session() as session:
        return repository.list_all(session, limit=limit, offset=offset, ids=ids)


def update(*, db: Database, actor: Actor, vehicle_id: int, data: VehicleUpdate) -> Vehicle:
    """Change the given fields. ABS changes apply to drives processed afterwards (reprocess)."""
    with db.write_session() as session:
        return _update(session, actor, vehicle_id, data)


def _update(session: Session, actor: Actor, vehicle_id: int, data: VehicleUpdate) -> Vehicle:
    # Locked: what the audit record calls "before" is what this change replaced, also when
    # two admins change the vehicle at once.
    vehicle = found(repository.get_for_update(session, vehicle_id), "vehicle", vehicle_id)
    changes = data.model_dump(exclude_unset=True)
    if changes.get("name") is not None:
        _require_unique_name(session, changes["name"], vehicle_id)
    before = {key: getattr(vehicle, key) for key in changes}
    for key, value in changes.items():
        setattr(vehicle, key, value)
    session.flush()
    if changed := audit.changes(before, changes):
        # The ABS spec changes every later result: its own action, easy to find.
        abs_spec = bool(changed.keys() & {"teeth", "counter_bits", "clock_period_s"})
        audit.record(
            session,
            actor,
            "vehicle.update_abs_spec" if abs_spec else "vehicle.update",
            object_type="vehicle",
            object_id=vehicle_id,
            vehicle_id=vehicle_id,
            details=changed,
        )
    return vehicle


def delete_in(session: Session, *, actor: Actor, vehicle_id: int, drives: int) -> None:
    """Delete the vehicle (its drives and calibrations go with it, ON DELETE CASCADE) in the
    caller's transaction; `drives`, how many, is recorded. `app.drives.service.delete_vehicle`
    is the use case: it also deletes the files no other drive needs."""
    vehicle = get(session=session, vehicle_id=vehicle_id)
    audit.record(
        session,
        actor,
        "vehicle.delete",
        object_type="vehicle",
        object_id=vehicle_id,
        vehicle_id=vehicle_id,
        details={"name": vehicle.name, "drives": drives},
    )
    repository.delete(session, vehicle)
