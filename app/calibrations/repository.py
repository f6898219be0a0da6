"""Every calibration query."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.calibrations.models import (
    Calibration,
    CalibrationActivation,
    VehicleChange,
    VehicleLearning,
)


def get(session: Session, calibration_id: int) -> Calibration | None:
    return session.get(Calibration, calibration_id)


def list_for_vehicle(
    session: Session, vehicle_id: int, *, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[Calibration], int]:
    """A page of the vehicle's records, newest first, and how many it has."""
    where = Calibration.vehicle_id == vehicle_id
    total = session.scalar(select(func.count()).select_from(Calibration).where(where)) or 0
    query = select(Calibration).where(where).order_by(Calibration.id.desc())
    return session.scalars(query.offset(offset).limit(limit)).all(), total


def active_id(session: Session, vehicle_id: int) -> int | None:
    """The calibration of the vehicle's latest activation."""
    return session.scalars(
        select(CalibrationActivation.calibration_id)
        .where(CalibrationActivation.vehicle_id == vehicle_id)
        .order_by(CalibrationActivation.id.desc())
        .limit(1)
    ).first()


def active(session: Session, vehicle_id: int) -> Calibration | None:
    """The vehicle's active calibration record, if it has one."""
    calibration_id = active_id(session, vehicle_id)
    return None if calibration_id is None else get(session, calibration_id)


def active_records(session: Session, vehicle_ids: Sequence[int]) -> dict[int, Calibration]:
    """Each of these vehicles' active calibration (those that have one), two queries."""
    latest = (
        select(func.max(CalibrationActivation.id))
        .where(CalibrationActivation.vehicle_id.in_(list(vehicle_ids)))
        .group_by(CalibrationActivation.vehicle_id)
    )
    ids = session.scalars(
        select(CalibrationActivation.calibration_id).where(CalibrationActivation.id.in_(latest))
    ).all()
    records = session.scalars(select(Calibration).where(Calibration.id.in_(list(ids))))
    return {record.vehicle_id: record for record in records}


def add(session: Session, calibration: Calibration) -> Calibration:
    session.add(calibration)
    session.flush()
    return calibration


def activate(session: Session, calibration: Calibration) -> None:
    session.add(
        CalibrationActivation(vehicle_id=calibration.vehicle_id, calibration_id=calibration.id)
    )
    session.flush()


def open_learning(session: Session, vehicle_id: int) -> VehicleLearning | None:
    return session.scalars(
        select(VehicleLearning)
        .where(VehicleLearning.vehicle_id == vehicle_id, VehicleLearning.ended_at.is_(None))
        .order_by(VehicleLearning.id.desc())
        .limit(1)
    ).first()


def end_learning(
    session: Session, vehicle_id: int, *, calibration_id: int | None, at: datetime
) -> None:
    """End the vehicle's open learning, if any: a record activated (learned, made by hand or
    rolled back to) ends it, and so does a reset that starts it again."""
    learning = open_learning(session, vehicle_id)
    if learning is not None:
        learning.ended_at = at
        learning.calibration_id = calibration_id
        session.flush()


def proposed(
    session: Session, vehicle_ids: Sequence[int], kind: str = "swap"
) -> dict[int, list[VehicleChange]]:
    """Each of these vehicles' changes of this kind proposed and not yet decided (one query)."""
    rows = session.scalars(
        select(VehicleChange).where(
            VehicleChange.vehicle_id.in_(list(vehicle_ids)),
            VehicleChange.kind == kind,
            VehicleChange.status == "proposed",
        )
    )
    out: dict[int, list[VehicleChange]] = {}
    for row in rows:
        out.setdefault(row.vehicle_id, []).append(row)
    return out


Restart = tuple[int, datetime]  # (drive id, when it was driven): judging starts again there


def restarts(session: Session, calibration_ids: Sequence[int]) -> dict[int, Restart]:
    """Each of these records' latest re-inflation: the drive its judging starts again from
    (its warnings ended there), one query."""
    from app.drives.models import Drive  # the one place a restart needs the drive's time

    when = func.coalesce(Drive.started_at, Drive.created_at)
    rows = session.execute(
        select(VehicleChange.calibration_id, VehicleChange.drive_id, when)
        .join(Drive, Drive.id == VehicleChange.drive_id)
        .where(
            VehicleChange.calibration_id.in_(list(calibration_ids)),
            VehicleChange.kind == "reinflation",
        )
        .order_by(VehicleChange.id)
    )
    return {
        calibration_id: (drive_id, driven)
        for calibration_id, drive_id, driven in rows
        if calibration_id is not None and drive_id is not None  # joined and filtered: never
    }
