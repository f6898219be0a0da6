from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.auth.deps import Engineer, Viewer
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id
from app.markers import service
from app.markers.schemas import MarkerCreate, MarkerRead, MarkerUpdate

router = APIRouter(tags=["markers"])


@router.post(
    "/api/drives/{drive_id}/markers",
    status_code=status.HTTP_201_CREATED,
    response_model=MarkerRead,
)
def create_marker(drive_id: Id, data: MarkerCreate, ctx: Context, actor: Engineer) -> MarkerRead:
    """A note or a pressure event (`kind: "pressure"`, with `wheel` and `pressure_kpa`) on the
    drive's timeline."""
    marker = service.create(db=ctx.db, actor=actor, drive_id=drive_id, data=data.model_dump())
    return MarkerRead.model_validate(marker)


@router.get(
    "/api/drives/{drive_id}/markers",
    response_model=list[MarkerRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_markers(
    drive_id: Id, ctx: Context, response: Response, page: DefaultPaging, _: Viewer
) -> list[MarkerRead]:
    """The drive's markers in time order; a page with `limit`/`offset` (100 unless asked)."""
    found, total = service.list_of_drive(
        db=ctx.db, drive_id=drive_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return [MarkerRead.model_validate(m) for m in found]


@router.patch("/api/markers/{marker_id}", response_model=MarkerRead)
def update_marker(marker_id: Id, data: MarkerUpdate, ctx: Context, actor: Engineer) -> MarkerRead:
    changes = data.model_dump(exclude_unset=True)
    marker = service.update(db=ctx.db, actor=actor, marker_id=marker_id, changes=changes)
    return MarkerRead.model_validate(marker)


@router.delete("/api/markers/{marker_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_marker(marker_id: Id, ctx: Context, actor: Engineer) -> Response:
    """Markers are the engineers' notes on a drive, as its label is: they delete their own."""
    service.delete(db=ctx.db, actor=actor, marker_id=marker_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
