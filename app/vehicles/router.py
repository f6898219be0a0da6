from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.auth.deps import Admin, Viewer
from app.core.db import MAX_ID
from app.core.deps import MAX_PAGE, TOTAL_HEADER, Context, DefaultPaging, Id
from app.vehicles import service
from app.vehicles.schemas import VehicleCreate, VehicleRead, VehicleUpdate

router = APIRouter(prefix="/api/vehicles", tags=["vehicles"])


@router.post("", status_code=status.HTTP_201_CREATED, response_model=VehicleRead)
def create_vehicle(data: VehicleCreate, ctx: Context, actor: Admin) -> VehicleRead:
    return VehicleRead.of(service.create(db=ctx.db, actor=actor, data=data))


@router.get("", response_model=list[VehicleRead], responses={200: {"headers": TOTAL_HEADER}})
def list_vehicles(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    id: Annotated[
        list[Annotated[int, Query(ge=1, le=MAX_ID)]] | None,
        Query(
            max_length=MAX_PAGE,
            description="only these vehicles (?id=3&id=9), e.g. to name the vehicles of a page "
            "of drives without listing the fleet",
        ),
    ] = None,
) -> list[VehicleRead]:
    """Vehicles, oldest first; a page with `limit`/`offset` (100 unless asked)."""
    found, total = service.list_all(db=ctx.db, limit=page.limit, offset=page.offset, ids=id)
    response.headers["X-Total-Count"] = str(total)
    return [VehicleRead.of(v) for v in found]


@router.get("/{vehicle_id}", response_model=VehicleRead)
def get_vehicle(vehicle_id: Id, ctx: Context, _: Viewer) -> VehicleRead:
    return VehicleRead.of(service.read(db=ctx.db, vehicle_id=vehicle_id))


@router.patch("/{vehicle_id}", response_model=VehicleRead)
def update_vehicle(vehicle_id: Id, data: VehicleUpdate, ctx: Context, actor: Admin) -> VehicleRead:
    vehicle = service.update(db=ctx.db, actor=actor, vehicle_id=vehicle_id, data=data)
    return VehicleRead.of(vehicle)


# DELETE /api/vehicles/{vehicle_id} is in app/drives/router.py: deleting a vehicle deletes its
# drives' files, which the drives package owns (and vehicles import nothing of drives).
