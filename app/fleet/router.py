from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from app.auth.deps import Viewer
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging
from app.fleet import service
from app.fleet.repository import FleetSort
from app.fleet.schemas import FleetVehicleRead, SpreadRead
from app.fleet.service import DEFAULT_MAX_GROUPS, MAX_GROUPS, SpreadGroup, SpreadMetric

router = APIRouter(tags=["fleet"])


@router.get(
    "/api/fleet", response_model=list[FleetVehicleRead], responses={200: {"headers": TOTAL_HEADER}}
)
def fleet(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    sort: Annotated[
        FleetSort, Query(description='"name", "id" (creation) or "last_drive"; "-" descending')
    ] = "name",
) -> list[FleetVehicleRead]:
    """The fleet, a page at a time: per vehicle its drive counts, latest drive and tires now."""
    rows, total = service.fleet_page(
        db=ctx.db, sort=sort, limit=page.limit, offset=page.offset, wake=ctx.queue.remind_rejudge
    )
    response.headers["X-Total-Count"] = str(total)
    return rows


@router.get("/api/fleet/spread", response_model=SpreadRead)
def fleet_spread(
    ctx: Context,
    _: Viewer,
    group_by: Annotated[SpreadGroup, Query(description='"vehicle", "tire" or "pressure"')] = (
        "vehicle"
    ),
    metric: Annotated[
        SpreadMetric,
        Query(description='"deviation" (from the calibration) or "resonance" (the mean)'),
    ] = "deviation",
    max_groups: Annotated[
        int,
        Query(
            ge=1,
            le=MAX_GROUPS,
            description="boxes of at most this many groups: of more, those whose lowest wheel "
            "median sits lowest (`groups_total` says how many there are)",
        ),
    ] = DEFAULT_MAX_GROUPS,
) -> SpreadRead:
    """Every done drive of the fleet, per group and wheel, as box statistics (one request,
    of one size at 50 vehicles and at 500)."""
    return service.spread(
        db=ctx.db,
        group_by=group_by,
        metric=metric,
        max_groups=max_groups,
        wake=ctx.queue.remind_rejudge,
    )
