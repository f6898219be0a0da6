from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.auth.deps import Admin, Viewer
from app.core.deps import TOTAL_HEADER, Context, Id, Paging
from app.drives import storage
from app.vehicles import service
from app.vehicles.schemas import VehicleCreate, VehicleRead, VehicleUpdate

router = APIRouter(prefix="/api/vehicles", tags=["vehicles"])


@router.post("", status_code=status.HTTP_201_CREATED, response_model=VehicleRead)
def create_vehicle(data: VehicleCreate, ctx: Context, actor: Admin) -> VehicleRead:
    with ctx.db.write_session() as session:
        return VehicleRead.of(service.create(session=session, actor=actor, data=data))


@router.get("", response_model=list[VehicleRead], responses={200: {"headers": TOTAL_HEADER}})
def list_vehicles(ctx: Context, response: Response, page: Paging, _: Viewer) -> list[VehicleRead]:
    """Vehicles, oldest first; a page with `limit`/`offset`."""
    with ctx.db.read_session() as session:
        found, total = service.list_all(session=session, limit=page.limit, offset=page.offset)
        response.headers["X-Total-Count"] = str(total)
        return [VehicleRead.of(v) for v in found]


@router.get("/{vehicle_id}", response_model=VehicleRead)
def get_vehicle(vehicle_id: Id, ctx: Context, _: Viewer) -> VehicleRead:
    with ctx.db.read_session() as session:
        return VehicleRead.of(service.get(session=session, vehicle_id=vehicle_id))


@router.patch("/{vehicle_id}", response_model=VehicleRead)
def update_vehicle(vehicle_id: Id, data: VehicleUpdate, ctx: Context, actor: Admin) -> VehicleRead:
    with ctx.db.write_session() as session:
        vehicle = service.update(session=session, actor=actor, vehicle_id=vehicle_id, data=data)
        return VehicleRead.of(vehicle)


@router.delete("/{vehicle_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_vehicle(vehicle_id: Id, ctx: Context, actor: Admin) -> Response:
    with ctx.db.write_session() as session:
        orphaned = service.delete(session=session, actor=actor, vehicle_id=vehicle_id)
    for sha in orphaned:  # after the commit, so a failed delete keeps its files
        storage.originals(ctx.settings).delete(sha)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
