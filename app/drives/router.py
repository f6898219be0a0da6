from __future__ import annotations

from dataclasses import replace
from functools import partial
from typing import Annotated, Any, Literal
from urllib.parse import quote

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from app.auth.deps import Admin, Engineer, Viewer, rate_key
from app.auth.roles import Actor
from app.core.deps import TOTAL_HEADER, AppContext, Context, DefaultPaging, Id, IdQuery
from app.core.responses import ArrayJSONResponse
from app.drives import export, presenters, receive, service, spectrogram, storage, upload_form
from app.drives.models import DriveStatus
from app.drives.params import DriveNarrowing
from app.drives.schemas import DriveCreated, DriveRead, DriveUpdate, WheelSeries
from app.pipeline.vehicle import WheelName

router = APIRouter(tags=["drives"])


@router.post(
    "/api/vehicles/{vehicle_id}/drives",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=DriveCreated,
    responses={
        200: {"model": DriveRead, "description": "These bytes were uploaded before"},
        413: {"description": "over a size limit (the file, its events, its unpacked size)"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"multipart/form-data": {"schema": upload_form.SCHEMA}},
        }
    },
)
async def upload_drive(vehicle_id: Id, request: Request, ctx: Context, actor: Engineer) -> Any:
    """Upload a drive log; it is processed in the background (poll the drive's status).

    The body streams straight to disk: a file over the limit is refused with 413 on its
    `Content-Length` before it is read, or as soon as it passes the limit."""
    with ctx.upload_slots.hold(rate_key(actor), "uploads"):
        return await _upload_drive(vehicle_id, request, ctx, actor)


async def _upload_drive(vehicle_id: int, request: Request, ctx: AppContext, actor: Actor) -> Any:
    parser = await run_in_threadpool(
        partial(service.upload_parser, db=ctx.db, settings=ctx.settings, vehicle_id=vehicle_id)
    )
    form = await receive.receive_form(
        request, ctx.settings, parse=partial(service.ParseInProgress, parser)
    )
    try:
        fields = upload_form.UploadFields.parse(form)  # refuses a form without a file part
        assert form.file is not None
        parsing = form.parsing if isinstance(form.parsing, service.ParseInProgress) else None
        drive, created = await run_in_threadpool(
            partial(
                service.store_received,
                db=ctx.db,
                settings=ctx.settings,
                enqueue=ctx.queue.enqueue,
                actor=actor,
                vehicle_id=vehicle_id,
                received=form.file,
                filename=form.filename or "upload",
                label=fields.label,
                started_at=fields.started_at,
                pressures_kpa=fields.pressures_kpa,
                parsing=parsing,
                channel_map=fields.channel_map,
            )
        )
    except BaseException:
        if form.file is not None:
            storage.discard(form.file)  # a no-op once it has been kept
        raise
    if not created:
        existing = await run_in_threadpool(partial(service.get, db=ctx.db, drive_id=drive.id))
        return JSONResponse(
            presenters.drive_read(existing).model_dump(mode="json"), status_code=200
        )
    return JSONResponse(
        DriveCreated(id=drive.id, status=drive.status).model_dump(), status_code=202
    )


@router.get(
    "/api/drives",
    response_model=list[DriveRead],
    responses={200: {"headers": TOTAL_HEADER}, 404: {"description": "no such vehicle"}},
)
def list_drives(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    narrowed: DriveNarrowing,
    vehicle_id: IdQuery = None,
    status: Annotated[DriveStatus | None, Query(description="only drives in this status")] = None,
    q: Annotated[
        str | None,
        Query(
            max_length=200,
            description='a day or month driven ("2026-12-04", "2026-12"), else a piece of the '
            "label or the vehicle's name (any case)",
        ),
    ] = None,
    order: Annotated[
        Literal["oldest", "newest"], Query(description="oldest first (upload order), or newest")
    ] = "oldest",
) -> list[DriveRead]:
    """Drives, oldest first; all, or one vehicle's, or those matching `status` and `q`; a
    page with `limit`/`offset` (100 unless asked), the count of all matches in
    `X-Total-Count`."""
    drives, total = service.list_drives(
        db=ctx.db,
        vehicle_id=vehicle_id,
        limit=page.limit,
        offset=page.offset,
        which=replace(narrowed, status=status, search=q, newest_first=order == "newest"),
    )
    response.headers["X-Total-Count"] = str(total)
    return [presenters.drive_read(d) for d in drives]


@router.get("/api/drives/{drive_id}", response_model=DriveRead)
def get_drive(drive_id: Id, ctx: Context, _: Viewer) -> DriveRead:
    return presenters.drive_read(service.get(db=ctx.db, drive_id=drive_id))


@router.patch("/api/drives/{drive_id}", response_model=DriveRead)
def update_drive(drive_id: Id, data: DriveUpdate, ctx: Context, actor: Engineer) -> DriveRead:
    """Edit a drive's label, start time or measured pressures."""
    changes = data.model_dump(exclude_unset=True)
    return presenters.drive_read(
        service.update(
            db=ctx.db, actor=actor, drive_id=drive_id, changes=changes, rejudge=ctx.queue.rejudge
        )
    )


Window = Annotated[float | None, Query(description="start of the time window, s")]
Format = Annotated[
    str, Query(alias="format", pattern="^(json|csv)$", description="json, or csv to download")
]


WindowEnd = Annotated[float | None, Query(description="end of the time window, s")]


# `format=csv` answers a CSV file (one row per sample, every stored sample) instead of JSON.
SERIES_AS_CSV: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {"schema": {"type": "string"}}}}
}


@router.get("/api/drives/{drive_id}/resonance", response_model=WheelSeries, responses=SERIES_AS_CSV)
def get_resonance(
    drive_id: Id,
    ctx: Context,
    _: Viewer,
    t0_s: Window = None,
    t1_s: WindowEnd = None,
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 5000,
    fmt: Format = "json",
) -> Any:
    stored = service.drive_results(db=ctx.db, drive_id=drive_id)
    wheels, decimated = presenters.resonance_series(
        stored.wheels,
        stored.rolling_radius_m,
        t0_s=t0_s,
        t1_s=t1_s,
        max_points=presenters.full_resolution(fmt, max_points),
    )
    return presenters.series_response(
        wheels, fmt, f"drive-{drive_id}-resonance", decimated=decimated
    )


@router.get("/api/drives/{drive_id}/speed", response_model=WheelSeries, responses=SERIES_AS_CSV)
def get_speed(
    drive_id: Id,
    ctx: Context,
    _: Viewer,
    t0_s: Window = None,
    t1_s: WindowEnd = None,
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 4000,
    fmt: Format = "json",
) -> Any:
    stored = service.drive_results(db=ctx.db, drive_id=drive_id)
    wheels, decimated = presenters.speed_series(
        stored.wheels,
        stored.rolling_radius_m,
        t0_s=t0_s,
        t1_s=t1_s,
        max_points=presenters.full_resolution(fmt, max_points),
    )
    return presenters.series_response(wheels, fmt, f"drive-{drive_id}-speed", decimated=decimated)


@router.get("/api/drives/{drive_id}/tooth_errors", response_model=WheelSeries)
def get_tooth_errors(drive_id: Id, ctx: Context, _: Viewer) -> WheelSeries:
    stored = service.drive_results(db=ctx.db, drive_id=drive_id)
    return WheelSeries(wheels=presenters.tooth_error_series(stored.wheels))


@router.get("/api/drives/{drive_id}/spectrogram", response_model=dict[str, Any])
def get_spectrogram(
    drive_id: Id,
    ctx: Context,
    _: Viewer,
    wheel: WheelName = "FL",
    t0_s: Window = None,
    t1_s: WindowEnd = None,
    max_columns: Annotated[int, Query(ge=10, le=5000)] = spectrogram.DEFAULT_COLUMNS,
    encoding: Annotated[
        Literal["json", "u8"],
        Query(description="u8: power as base64 bytes (power_db_u8, _offset, _step), for plots"),
    ] = "json",
) -> ArrayJSONResponse:
    # A window whose end is not after its start is empty, as a slice is: no columns, not an
    # error (the schema cannot say that t1_s must exceed t0_s, so it must not be refused).
    body = service.spectrogram(
        db=ctx.db,
        settings=ctx.settings,
        drive_id=drive_id,
        wheel=wheel,
        t0_s=t0_s,
        t1_s=t1_s,
        max_columns=max_columns,
        encoding=encoding,
    )
    body = {"wheel": wheel, **body}
    # Up to ~10^6 numbers: serialise the arrays directly, not through FastAPI's encoder.
    return ArrayJSONResponse(body)


@router.get("/api/drives/{drive_id}/periodogram", response_model=WheelSeries)
def get_periodogram(drive_id: Id, ctx: Context, _: Viewer) -> WheelSeries:
    """Average spectra of the raw (2.15) and the corrected (2.59) speed, dB, 0-120 Hz."""
    stored = service.drive_results(db=ctx.db, drive_id=drive_id)
    return WheelSeries(wheels=presenters.periodogram_series(stored.wheels))


@router.get(
    "/api/drives/{drive_id}/export",
    response_class=Response,
    responses={
        200: {
            "description": "the resonance track, the corrected speed at its uniform rate and "
            "the tooth errors of every wheel, with units, as one file",
            "content": {media: {} for _, media in export.FORMATS.values()},
        }
    },
)
def export_drive(
    drive_id: Id,
    ctx: Context,
    _: Viewer,
    file_format: Annotated[
        Literal["mf4", "parquet", "csv"],
        Query(alias="format", description="mf4 (asammdf, CANape), parquet (pandas) or csv"),
    ] = "mf4",
) -> Response:
    content, name, media_type = service.export_file(
        db=ctx.db, settings=ctx.settings, drive_id=drive_id, file_format=file_format
    )
    return Response(
        content,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get(
    "/api/drives/{drive_id}/file",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def get_file(drive_id: Id, ctx: Context, _: Viewer) -> StreamingResponse:
    """The upload byte for byte, as it was sent (stored compressed, streamed back whole)."""
    original = service.original_file(db=ctx.db, settings=ctx.settings, drive_id=drive_id)
    return StreamingResponse(
        original.chunks(),
        media_type="application/octet-stream",
        headers={
            "Content-Length": str(original.size),
            "Content-Disposition": attachment(original.filename),
        },
    )


def attachment(filename: str) -> str:
    """A Content-Disposition naming the download as Starlette's FileResponse does (RFC 6266:
    a name beyond plain ASCII goes as UTF-8 in ``filename*``)."""
    quoted = quote(filename)
    if quoted != filename:
        return f"attachment; filename*=utf-8''{quoted}"
    return f'attachment; filename="{filename}"'


@router.post(
    "/api/drives/{drive_id}/reprocess",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=DriveCreated,
)
def reprocess_drive(drive_id: Id, ctx: Context, actor: Engineer) -> DriveCreated:
    drive = service.reprocess(db=ctx.db, enqueue=ctx.queue.enqueue, actor=actor, drive_id=drive_id)
    return DriveCreated(id=drive.id, status=drive.status)


@router.delete(
    "/api/vehicles/{vehicle_id}", status_code=status.HTTP_204_NO_CONTENT, tags=["vehicles"]
)
def delete_vehicle(vehicle_id: Id, ctx: Context, actor: Admin) -> Response:
    """Delete a vehicle with its drives, calibrations and the files no other drive shares.
    Served here: the drives package owns the files (app/vehicles imports nothing of it)."""
    service.delete_vehicle(db=ctx.db, settings=ctx.settings, actor=actor, vehicle_id=vehicle_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.delete("/api/drives/{drive_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_drive(drive_id: Id, ctx: Context, actor: Admin) -> Response:
    service.delete(
        db=ctx.db, settings=ctx.settings, actor=actor, drive_id=drive_id, rejudge=ctx.queue.rejudge
    )
    return Response(status_code=status.HTTP_204_NO_CONTENT)
