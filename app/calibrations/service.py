"""Calibration use cases: learn a record from drives, list and show records, activate one.

Services never commit (the `Database` session blocks do); every write goes through here so a
role check can later sit in one place. Records are immutable: activating one appends an
activation row.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

from app.audit import service as audit
from app.auth.roles import Actor
from app.calibrations import repository
from app.calibrations.models import Calibration
from app.calibrations.schemas import CalibrationCreate, CalibrationRead, CalibrationWheel
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.core.errors import BadInputError, ConflictError, found
from app.drives import repository as drives_repository
from app.drives.models import Drive, DriveStatus
from app.drives.results import StoredWheel
from app.pipeline import PIPELINE_VERSION
from app.pipeline.learning import PRESSURE_TOLERANCE  # the drives' gauge, by hand or not
from app.pipeline.nominal import Nominal, NominalConfig, NominalError, learn_nominal
from app.pipeline.tooth_errors import ToothErrorPrior, pool_tooth_errors
from app.vehicles import service as vehicles
from app.vehicles.models import Vehicle

Rejudge = Callable[[int], object]  # a vehicle's re-judging wake-up (the queue's)


def create(
    *,
    db: Database,
    settings: Settings,
    actor: Actor,
    vehicle_id: int,
    data: CalibrationCreate,
    rejudge: Rejudge | None = None,
) -> CalibrationRead:
    """Learn a calibration from done nominal drives of the vehicle; it becomes the active one,
    and `rejudge` (the queue's) has a worker judge the drives since under it.

    One transaction: the drives are read and the record written in the same snapshot, so a
    drive deleted or reprocessed meanwhile cannot end up learned half."""
    if len(set(data.drive_ids)) != len(data.drive_ids):
        raise BadInputError("drive_ids: each drive may be named only once")
    with db.write_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        existing = drives_repository.get_many(session, data.drive_ids)
        chosen = [_usable_drive(existing.get(i), i, vehicle) for i in data.drive_ids]
        stored = drives_repository.stored_results(session, data.drive_ids)
        for drive in chosen:
            if not stored.get(drive.id):
                raise ConflictError(f"drive {drive.id} has no processed wheel to calibrate from")
        radius_m, _ = vehicle.effective_rolling_radius()
        try:
            nominal = learn_nominal(
                [{w: s.wheel_track() for w, s in stored[d.id].items()} for d in chosen],
                names=[f"drive {d.id}" for d in chosen],
                rolling_radius_m=radius_m,
                config=NominalConfig(
                    min_speed_kmh=settings.calibration_min_speed_kmh,
                    min_driving_s=settings.calibration_min_driving_s,
                ),
            )
        except NominalError as exc:  # too little driving, or drives that disagree
            raise ConflictError(str(exc)) from None
        record = Calibration(
            vehicle_id=vehicle_id,
            note=data.note,
            drive_ids=list(data.drive_ids),
            sources=[source_of(d) for d in chosen],
            teeth=vehicle.teeth,
            clock_period_s=vehicle.clock_period_s,
            rolling_radius_m=radius_m,
            pipeline_version=PIPELINE_VERSION,
        )
        record.learned(nominal, pooled_tooth_errors(nominal, chosen, stored))
        previous = repository.active_id(session, vehicle_id)
        repository.add(session, record)
        repository.activate(session, record)
        repository.end_learning(session, vehicle_id, calibration_id=record.id, at=utcnow())
        audit.record(
            session,
            actor,
            "calibration.create",
            object_type="calibration",
            object_id=record.id,
            vehicle_id=vehicle_id,
            details={
                "drive_ids": list(data.drive_ids),
                "note": data.note,
                "active": [previous, record.id],
            },
        )
    if rejudge is not None:
        rejudge(vehicle_id)  # after commit, so the worker sees the record
    return to_read(record, active_id=record.id)


def pooled_tooth_errors(
    nominal: Nominal, chosen: Sequence[Drive], stored: dict[int, dict[str, StoredWheel]]
) -> dict[str, ToothErrorPrior]:
    """Each wheel's tooth errors pooled over the calibration's drives."""
    pooled = {}
    for wheel in nominal.wheels:
        estimates = [
            (t.tooth_errors_rad, t.tooth_error_std_rad)
            for t in (stored[d.id][wheel].tooth_errors for d in chosen if wheel in stored[d.id])
        ]
        try:
            pooled[wheel] = ToothErrorPrior(*pool_tooth_errors(estimates))
        except ValueError as exc:
            raise ConflictError(
                f"{wheel}: the drives' tooth-error patterns do not match ({exc}); were they all "
                "taken with this vehicle's ABS ring?"
            ) from None
    return pooled


def _usable_drive(drive: Drive | None, drive_id: int, vehicle: Vehicle) -> Drive:
    """The drive, or the reason it cannot calibrate this vehicle."""
    # The request is well formed; what stands in its way is the state of a drive it names
    # (409). A missing drive is a 409 too, not a 404: that would say the vehicle is missing.
    if drive is None:
        raise ConflictError(f"drive {drive_id} does not exist")
    if drive.vehicle_id != vehicle.id:
        raise ConflictError(
            f"drive {drive_id} belongs to vehicle {drive.vehicle_id}, not to vehicle {vehicle.id}"
        )
    if drive.status != DriveStatus.done:
        raise ConflictError(
            f"drive {drive_id} is {drive.status}; only done drives can calibrate a vehicle"
        )
    if drive.warnings:
        raise ConflictError(f"drive {drive_id} cannot calibrate: {drive.warnings[0]}")
    nominal_kpa = vehicle.nominal_pressure_kpa
    for wheel, measured in sorted((drive.pressures_kpa or {}).items()):
        for when, kpa in sorted(measured.items(), key=lambda kv: kv[0] != "before"):
            if nominal_kpa and abs(kpa / nominal_kpa - 1.0) > PRESSURE_TOLERANCE:
                raise ConflictError(
                    f"drive {drive_id}: {wheel} was measured at {kpa:g} kPa ({when}), "
                    f"{100 * kpa / nominal_kpa:.0f} % of the nominal {nominal_kpa:g} kPa; "
                    "calibrate only from drives at nominal pressure"
                )
    return drive


def source_of(drive: Drive) -> dict[str, Any]:
    return {
        "drive_id": drive.id,
        "label": drive.label,
        "started_at": drive.started_at.isoformat() if drive.started_at else None,
        "created_at": drive.created_at.isoformat(),
        "duration_s": drive.duration_s,
        "original_filename": drive.original_filename,
    }


def to_read(record: Calibration, *, active_id: int | None) -> CalibrationRead:
    nominal = record.learned_nominal()
    priors = record.tooth_error_priors()
    wheels = {}
    for wheel, n in nominal.wheels.items():
        prior = priors.get(wheel)
        wheels[wheel] = CalibrationWheel(
            resonance_hz=n.resonance_hz,
            resonance_hz_std=n.resonance_hz_std,
            resonance_hz_se=n.resonance_hz_se,
            speed_slope_hz_per_kmh=n.speed_slope_hz_per_kmh,
            speed_slope_se=n.speed_slope_se,
            reference_speed_kmh=n.reference_speed_kmh,
            speed_range_kmh=n.speed_range_kmh,
            noise_scale=n.noise_scale,
            driving_s=n.driving_s,
            n_estimates=n.n_estimates,
            bandwidth_hz=n.bandwidth_hz,
            tooth_errors_rad=[] if prior is None else prior.tooth_errors_rad.tolist(),
            tooth_error_std_rad=[] if prior is None else prior.tooth_error_std_rad.tolist(),
        )
    radius = None if nominal.radius is None else asdict(nominal.radius)
    return CalibrationRead(
        id=record.id,
        vehicle_id=record.vehicle_id,
        active=record.id == active_id,
        created_at=record.created_at,
        drive_ids=record.drive_ids,
        note=record.note,
        sources=record.sources,
        teeth=record.teeth,
        clock_period_s=record.clock_period_s,
        rolling_radius_m=record.rolling_radius_m,
        pipeline_version=record.pipeline_version,
        wheels=wheels,
        wheel_radius=radius,
        source=record.source or "manual",
        evidence=record.evidence,
    )


def list_for_vehicle(
    *, db: Database, vehicle_id: int, limit: int | None = None, offset: int = 0
) -> tuple[list[CalibrationRead], int]:
    """A page of the vehicle's calibration history, newest first, the active one marked; and
    how many records it has."""
    with db.read_session() as session:
        vehicles.get(session=session, vehicle_id=vehicle_id)
        active = repository.active_id(session, vehicle_id)
        records, total = repository.list_for_vehicle(
            session, vehicle_id, limit=limit, offset=offset
        )
    return [to_read(r, active_id=active) for r in records], total


def get(*, db: Database, calibration_id: int) -> CalibrationRead:
    with db.read_session() as session:
        record = _get(session, calibration_id)
        active = repository.active_id(session, record.vehicle_id)
    return to_read(record, active_id=active)


def activate(
    *, db: Database, actor: Actor, calibration_id: int, rejudge: Rejudge | None = None
) -> CalibrationRead:
    """Make this record the vehicle's active calibration (a roll-back, or forward again); a
    judgement still stored under it is valid again at once, `rejudge` brings it up to date."""
    with db.write_session() as session:
        record = _get(session, calibration_id)
        previous = repository.active_id(session, record.vehicle_id)
        if previous != record.id:
            repository.activate(session, record)
            repository.end_learning(
                session, record.vehicle_id, calibration_id=record.id, at=utcnow()
            )
            audit.record(
                session,
                actor,
                "calibration.activate",
                object_type="calibration",
                object_id=record.id,
                vehicle_id=record.vehicle_id,
                details={"active": [previous, record.id]},
            )
    if rejudge is not None and previous != record.id:
        rejudge(record.vehicle_id)
    return to_read(record, active_id=record.id)


def active(*, db: Database, vehicle_id: int) -> Calibration | None:
    """The vehicle's active calibration record, if it has one."""
    with db.read_session() as session:
        return repository.active(session, vehicle_id)


def _get(session: Any, calibration_id: int) -> Calibration:
    return found(repository.get(session, calibration_id), "calibration", calibration_id)
