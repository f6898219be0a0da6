from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.auth.deps import Admin, Engineer, Viewer
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id, IdQuery
from app.reprocessing import service
from app.reprocessing.models import RunScope
from app.reprocessing.schemas import FleetReprocess, ReprocessRunRead

router = APIRouter(tags=["reprocessing"])


@router.post(
    "/api/vehicles/{vehicle_id}/reprocess",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ReprocessRunRead,
)
def reprocess_vehicle(vehicle_id: Id, ctx: Context, actor: Engineer) -> ReprocessRunRead:
    """Reprocess every finished drive of the vehicle with today's pipeline, a few at a time
    across the workers (follow it at `GET /api/reprocess/{run_id}`); 409 when a run has them
    all already."""
    run = service.start(
        db=ctx.db,
        actor=actor,
        enqueue=ctx.queue.enqueue,
        scope=RunScope.vehicle,
        vehicle_id=vehicle_id,
    )
    return ReprocessRunRead.of(run)


@router.post(
    "/api/reprocess", status_code=status.HTTP_202_ACCEPTED, response_model=ReprocessRunRead
)
def reprocess_fleet(body: FleetReprocess, ctx: Context, actor: Admin) -> ReprocessRunRead:
    """Reprocess every finished drive of the fleet, or those of a pipeline older than
    `older_than`; drives another active run has still to do are left to it."""
    run = service.start(
        db=ctx.db,
        actor=actor,
        enqueue=ctx.queue.enqueue,
        scope=RunScope.all if body.older_than is None else RunScope.older_than,
        older_than=body.older_than,
    )
    return ReprocessRunRead.of(run)


@router.get(
    "/api/reprocess",
    response_model=list[ReprocessRunRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_runs(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    active: Annotated[bool | None, Query(description="only running (or only ended) runs")] = None,
    vehicle_id: IdQuery = None,
) -> list[ReprocessRunRead]:
    """Reprocess runs, newest first, with their progress (`vehicle_id`: those with drives of
    that vehicle)."""
    rows, total = service.runs(
        db=ctx.db, active=active, vehicle_id=vehicle_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return [ReprocessRunRead.of(r) for r in rows]


@router.get("/api/reprocess/{run_id}", response_model=ReprocessRunRead)
def get_run(run_id: Id, ctx: Context, _: Viewer) -> ReprocessRunRead:
    """A run's progress: its drives per state, and the time left at its pace so far."""
    return ReprocessRunRead.of(service.progress(db=ctx.db, run_id=run_id))


@router.post("/api/reprocess/{run_id}/cancel", response_model=ReprocessRunRead)
def cancel_run(run_id: Id, ctx: Context, actor: Engineer) -> ReprocessRunRead:
    """Send no more of the run's drives (those in flight finish); a fleet run needs an admin.
    409 once it has ended."""
    run = service.cancel(db=ctx.db, actor=actor, run_id=run_id, rejudge=ctx.queue.rejudge)
    return ReprocessRunRead.of(run)
