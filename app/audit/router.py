from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, Response
from pydantic import TypeAdapter, ValidationError

from app.audit import service
from app.audit.schemas import AuditEventRead
from app.auth.deps import Admin, Viewer
from app.core.db import MAX_ID, as_stored_time
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id
from app.core.errors import BadInputError
from app.core.types import NO_NUL

router = APIRouter(tags=["audit"])

Text = Annotated[str | None, Query(max_length=64, pattern=NO_NUL)]
# A date-time as RFC 3339 says, e.g. 2026-12-01T09:00:00Z (UTC when without a zone); pydantic
# alone would also take "0" as 1970, which the schema does not allow.
TimeQuery = Annotated[
    str | None,
    Query(
        max_length=40,
        json_schema_extra={"format": "date-time"},
        description="RFC 3339, e.g. 2026-12-01T09:00:00Z (UTC when without a zone)",
    ),
]
_DATETIME = TypeAdapter(datetime)


def parse_time(name: str, text: str | None) -> datetime | None:
    if text is None:
        return None
    try:
        if not re.fullmatch(
            r"\d{4}-\d{2}-\d{2}[Tt ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?([Zz]|[+-]\d{2}:\d{2})?", text
        ):
            raise ValueError(text)
        return _DATETIME.validate_python(text)
    except (ValueError, ValidationError):
        raise BadInputError(f"{name}: not a date-time (e.g. 2026-12-01T09:00:00Z)") from None


@router.get(
    "/api/audit", response_model=list[AuditEventRead], responses={200: {"headers": TOTAL_HEADER}}
)
def list_audit(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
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
    since: TimeQuery = None,
    until: TimeQuery = None,
) -> list[AuditEventRead]:
    """The whole audit trail, newest first, filtered (admins)."""
    events, total = service.search(
        db=ctx.db,
        actor=actor,
        object_type=object_type,
        object_id=object_id,
        vehicle_id=vehicle_id,
        action=action,
        since=as_stored_time(parse_time("since", since)),
        until=as_stored_time(parse_time("until", until)),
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
