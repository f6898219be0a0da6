from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.auth.deps import Engineer, Viewer
from app.calibrations import assessment, changes, learning, service
from app.calibrations.schemas import (
    AssessmentRead,
    CalibrationCreate,
    CalibrationRead,
    ChangeRead,
    LearningRead,
    ResetCreate,
)
from app.core.db import as_stored_time
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id
from app.drives.params import DriveNarrowing

router = APIRouter(tags=["calibrations"])


@router.post(
    "/api/vehicles/{vehicle_id}/calibrations",
    status_code=status.HTTP_201_CREATED,
    response_model=CalibrationRead,
)
def create_calibration(
    vehicle_id: Id, data: CalibrationCreate, ctx: Context, actor: Engineer
) -> CalibrationRead:
    """Learn each wheel's nominal from done drives at nominal pressure; it becomes active."""
    return service.create(
        db=ctx.db,
        settings=ctx.settings,
        actor=actor,
        vehicle_id=vehicle_id,
        data=data,
        rejudge=ctx.queue.rejudge,
    )


@router.get(
    "/api/vehicles/{vehicle_id}/calibrations",
    response_model=list[CalibrationRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_calibrations(
    vehicle_id: Id, ctx: Context, response: Response, page: DefaultPaging, _: Viewer
) -> list[CalibrationRead]:
    """The vehicle's calibration history, newest first; 100 a page unless asked."""
    records, total = service.list_for_vehicle(
        db=ctx.db, vehicle_id=vehicle_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return records


@router.get("/api/calibrations/{calibration_id}", response_model=CalibrationRead)
def get_calibration(calibration_id: Id, ctx: Context, _: Viewer) -> CalibrationRead:
    return service.get(db=ctx.db, calibration_id=calibration_id)


@router.post("/api/calibrations/{calibration_id}/activate", response_model=CalibrationRead)
def activate_calibration(calibration_id: Id, ctx: Context, actor: Engineer) -> CalibrationRead:
    """Make this the vehicle's active calibration (roll back to it, or forward again)."""
    return service.activate(
        db=ctx.db, actor=actor, calibration_id=calibration_id, rejudge=ctx.queue.rejudge
    )


@router.post(
    "/api/vehicles/{vehicle_id}/reset",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=LearningRead,
)
def reset_vehicle(vehicle_id: Id, data: ResetCreate, ctx: Context, actor: Engineer) -> LearningRead:
    """Tires changed or inflated: learn them again (the driver's reset button). The active
    calibration stops judging at once (activating it again rolls back); the drives driven
    from `since` on are learned from by a worker, and the new record (source "auto") becomes
    active by itself once 5 min of driving agree and no tire looks or measures low. Meanwhile
    each drive is judged wheel against wheel."""
    started = learning.reset(
        db=ctx.db,
        actor=actor,
        vehicle_id=vehicle_id,
        note=data.note,
        since=as_stored_time(data.since),
        rejudge=ctx.queue.rejudge,
    )
    return assessment.learning_read(started)


@router.get(
    "/api/vehicles/{vehicle_id}/changes",
    response_model=list[ChangeRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_changes(
    vehicle_id: Id, ctx: Context, response: Response, page: DefaultPaging, _: Viewer
) -> list[ChangeRead]:
    """What the vehicle's drives show changed since its calibrations, newest first: wheel
    swaps and new tires that sit lower (proposed until applied or dismissed), other new tires
    (learning started), re-inflations, ABS rings, resets."""
    found, total = changes.list_for_vehicle(
        db=ctx.db, vehicle_id=vehicle_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return [ChangeRead.model_validate(c, from_attributes=True) for c in found]


@router.post("/api/vehicles/{vehicle_id}/changes/{change_id}/apply", response_model=ChangeRead)
def apply_change(vehicle_id: Id, change_id: Id, ctx: Context, actor: Engineer) -> ChangeRead:
    """Apply a proposed change. A swap: a new calibration record (source "swap") of the
    calibrated nominals moved to the wheels their tires went to, active at once; the tooth
    errors stay with their hubs. New tires (proposed where their damping says another type but
    all four sit lower, as a loss on all four would): learning starts from their drive."""
    applied = changes.apply(
        db=ctx.db,
        actor=actor,
        vehicle_id=vehicle_id,
        change_id=change_id,
        rejudge=ctx.queue.rejudge,
    )
    return ChangeRead.model_validate(applied, from_attributes=True)


@router.post("/api/vehicles/{vehicle_id}/changes/{change_id}/dismiss", response_model=ChangeRead)
def dismiss_change(vehicle_id: Id, change_id: Id, ctx: Context, actor: Engineer) -> ChangeRead:
    """Dismiss a proposed swap: the same pattern is not proposed again against this record."""
    dismissed = changes.dismiss(db=ctx.db, actor=actor, vehicle_id=vehicle_id, change_id=change_id)
    return ChangeRead.model_validate(dismissed, from_attributes=True)


@router.get("/api/drives/{drive_id}/assessment", response_model=AssessmentRead)
def get_drive_assessment(drive_id: Id, ctx: Context, _: Viewer) -> AssessmentRead:
    """The drive judged against the vehicle's active calibration (nothing is reprocessed)."""
    return assessment.drive_assessment(db=ctx.db, drive_id=drive_id)


@router.get("/api/vehicles/{vehicle_id}/status", response_model=AssessmentRead)
def get_vehicle_status(vehicle_id: Id, ctx: Context, _: Viewer) -> AssessmentRead:
    """The drives since the active calibration, in time order, judged as one cumulative drive."""
    return assessment.vehicle_status(
        db=ctx.db, vehicle_id=vehicle_id, wake=ctx.queue.remind_rejudge
    )


@router.get(
    "/api/vehicles/{vehicle_id}/assessments",
    response_model=dict[int, AssessmentRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_drive_assessments(
    vehicle_id: Id,
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    narrowed: DriveNarrowing,
) -> dict[int, AssessmentRead]:
    """The done drives among a page of the vehicle's drives (the page `GET /api/drives?
    vehicle_id=` gives for the same limit, offset, label and days), each judged on its own, by
    drive id; `X-Total-Count` counts all the vehicle's drives those let through."""
    verdicts, total = assessment.vehicle_drive_assessments(
        db=ctx.db,
        vehicle_id=vehicle_id,
        limit=page.limit,
        offset=page.offset,
        which=narrowed,
        wake=ctx.queue.remind_rejudge,
    )
    response.headers["X-Total-Count"] = str(total)
    return verdicts
