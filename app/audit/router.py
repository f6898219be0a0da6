from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, Response

from app.audit import service
from app.audit.schemas import AuditEventRead
from app.auth.deps import Admin, Viewer
from app.core.db import MAX_ID, as_stored_time
from app.core.deps import TOTAL_HEADER, Context, Id, Paging
from app.core.types import NO_NUL

router = APIRouter(tags=["audit"])

Text = Annotated[str | None, Query(max_length=64, pattern=NO_NUL)]


@router.get(
    "/api/audit", response_model=list[AuditEventRead], responses={200: {"headers": TOTAL_HEADER}}
)
def list_audit(
    ctx: Context,
    response: Response,
    page: Paging,
    _: Admin,
    actor: Annotated[
        str | None, Query(max_length=64, pattern=NO_NUL, description="user name or id")
    ] = None,
    object_type: Text = None,
    object_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    vehicle_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    action: Annotated[
        str | None,
        Query(max_length=64, pattern=NO_NUL, description='"drive.upload", or "drive" for all'),
    ] = None,
    since: Annotated[
        datetime | None, Query(description="from this time on (UTC without a zone)")
    ] = None,
    until: Annotated[datetime | None, Query(description="up to this time")] = None,
) -> list[AuditEventRead]:
    """The whole audit trail, newest first, filtered (admins)."""
    events, total = service.search(
        db=ctx.db,
        actor=actor,
        object_type=object_type,
        object_id=object_id,
        vehicle_id=vehicle_id,
        action=action,
        since=as_stored_time(since),
        until=as_stored_time(until),
        limit=page.limit,
        offset=page.offset,
    )
    response.headers["X-Total-Count"] = str(total)
    return [AuditEventRead.of(e) for e in events]


@router.get("/api/vehicles/{vehicle_id}/history", response_model=list[AuditEventRead])
def vehicle_history(vehicle_id: Id, ctx: Context, _: Viewer) -> list[AuditEventRead]:
    """Every change to the vehicle, its drives and its calibrations, newest first (addresses
    only in /api/audit). A deleted vehicle keeps its history."""
    events, _total = service.search(db=ctx.db, vehicle_id=vehicle_id, limit=500)
    return [AuditEventRead.of(e, with_address=False) for e in events]


@router.get("/api/drives/{drive_id}/history", response_model=list[AuditEventRead])
def drive_history(drive_id: Id, ctx: Context, _: Viewer) -> list[AuditEventRead]:
    """Every change to the drive, newest first."""
    events, _total = service.search(db=ctx.db, object_type="drive", object_id=drive_id, limit=500)
    return [AuditEventRead.of(e, with_address=False) for e in events]
