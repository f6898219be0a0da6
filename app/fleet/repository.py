"""The fleet summary's queries: a page of vehicles in the order asked for, and for the vehicles
of one page their drive counts and latest drives. Each is one statement whatever the page's size,
so a page costs the same at 5 vehicles and at 500."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from sqlalchemy import func, select
from sqlalchemy import null as sql_null
from sqlalchemy.orm import Session

from app.calibrations.models import CalibrationActivation
from app.drives.models import Drive, DriveStatus, DriveWheel
from app.judgements.models import SingleJudgement
from app.vehicles.models import Vehicle

FleetSort = Literal["name", "-name", "id", "-id", "last_drive", "-last_drive"]


def _when():
    """When a drive was driven: its start, or its upload when the file did not say."""
    return func.coalesce(Drive.started_at, Drive.created_at)


def page(
    session: Session, *, sort: FleetSort, limit: int, offset: int
) -> tuple[Sequence[Vehicle], int]:
    """A page of vehicles in `sort` order ("-": descending; ties by id), and the total."""
    total = session.scalar(select(func.count()).select_from(Vehicle)) or 0
    descending = sort.startswith("-")
    key = sort.lstrip("-")
    query = select(Vehicle)
    if key == "last_drive":
        last = (
            select(Drive.vehicle_id, func.max(_when()).label("at"))
            .group_by(Drive.vehicle_id)
            .subquery()
        )
        query = query.outerjoin(last, last.c.vehicle_id == Vehicle.id)
        order = last.c.at.desc().nulls_last() if descending else last.c.at.asc().nulls_last()
        query = query.order_by(order, Vehicle.id)
    else:
        column = func.lower(Vehicle.name) if key == "name" else Vehicle.id
        query = query.order_by(column.desc() if descending else column.asc(), Vehicle.id)
    return session.scalars(query.offset(offset).limit(limit)).all(), total


def drive_counts(session: Session, vehicle_ids: Sequence[int]) -> dict[int, dict[str, int]]:
    """Per vehicle: how many of its drives are in each status."""
    rows = session.execute(
        select(Drive.vehicle_id, Drive.status, func.count())
        .where(Drive.vehicle_id.in_(vehicle_ids))
        .group_by(Drive.vehicle_id, Drive.status)
    )
    counts: dict[int, dict[str, int]] = {}
    for vehicle_id, status, n in rows:
        counts.setdefault(vehicle_id, {})[status] = n
    return counts


def latest_drives(session: Session, vehicle_ids: Sequence[int]) -> dict[int, Drive]:
    """Per vehicle: its latest drive by when it was driven (then by id), the order the verdict
    judges drives in."""
    ranked = select(
        Drive.id,
        func.row_number()
        .over(partition_by=Drive.vehicle_id, order_by=(_when().desc(), Drive.id.desc()))
        .label("rank"),
    ).where(Drive.vehicle_id.in_(vehicle_ids))
    latest = ranked.subquery()
    drives = session.scalars(
        select(Drive).join(latest, latest.c.id == Drive.id).where(latest.c.rank == 1)
    )
    return {d.vehicle_id: d for d in drives}


@dataclass(frozen=True)
class DriveWheelValue:
    """One wheel of one done drive, with what the fleet comparison groups and plots it by."""

    drive_id: int
    vehicle_id: int
    wheel: str
    resonance_hz_mean: float | None
    pressures_kpa: dict | None
    deviation_hz: float | None  # from the vehicle's active calibration, when judged and stored
    calibrated: bool
    judged: bool  # its single judgement under the active calibration is stored


def done_wheel_values(
    session: Session,
    settings_keys: Mapping[int, str],
    default_key: str,
    *,
    with_pressures: bool = True,
) -> list[DriveWheelValue]:
    """Every wheel of every done drive of the fleet, in four statements whatever its size: the
    drives, their wheels, the vehicles' active calibrations and their stored single judgements
    (valid only for the drive's current processing). A drive's JSON columns are read once, not
    once per wheel (they were most of the cost at 10,000 drives), and its measured pressures
    only `with_pressures`."""
    latest = (
        select(
            CalibrationActivation.vehicle_id,
            func.max(CalibrationActivation.id).label("activation_id"),
        )
        .group_by(CalibrationActivation.vehicle_id)
        .subquery()
    )
    active = dict(
        session.execute(
            select(CalibrationActivation.vehicle_id, CalibrationActivation.calibration_id).join(
                latest, latest.c.activation_id == CalibrationActivation.id
            )
        ).all()
    )
    keys = {default_key, *settings_keys.values()}
    stored = {
        drive_id: deviations
        for drive_id, vehicle_id, calibration_id, key, deviations in session.execute(
            select(
                SingleJudgement.drive_id,
                SingleJudgement.vehicle_id,
                SingleJudgement.calibration_id,
                SingleJudgement.settings_key,
                SingleJudgement.deviation_hz,
            )
            .join(Drive, Drive.id == SingleJudgement.drive_id)
            .where(
                SingleJudgement.settings_key.in_(sorted(keys)),
                Drive.status == DriveStatus.done,
                SingleJudgement.drive_generation == Drive.claim_generation,
            )
        )
        # Each vehicle's own: under its active calibration and its active settings.
        if active.get(vehicle_id) == calibration_id
        and key == settings_keys.get(vehicle_id, default_key)
    }
    pressures_column = Drive.pressures_kpa if with_pressures else sql_null().label("pressures")
    drives = {
        drive_id: (vehicle_id, pressures, bool(warnings))
        for drive_id, vehicle_id, pressures, warnings in session.execute(
            select(Drive.id, Drive.vehicle_id, pressures_column, Drive.warnings).where(
                Drive.status == DriveStatus.done
            )
        )
    }
    wheels = session.execute(
        select(DriveWheel.drive_id, DriveWheel.wheel, DriveWheel.resonance_hz_mean)
        .join(Drive, Drive.id == DriveWheel.drive_id)
        .where(Drive.status == DriveStatus.done)
        .order_by(DriveWheel.drive_id, DriveWheel.wheel)
    )
    out = []
    for drive_id, wheel, mean_hz in wheels:
        if drive_id not in drives:  # done since the drives were read
            continue
        vehicle_id, pressures, spec_warned = drives[drive_id]
        deviations = None if spec_warned else stored.get(drive_id)
        out.append(
            DriveWheelValue(
                drive_id=drive_id,
                vehicle_id=vehicle_id,
                wheel=wheel,
                resonance_hz_mean=mean_hz,
                pressures_kpa=pressures,
                deviation_hz=None if deviations is None else deviations.get(wheel),
                calibrated=vehicle_id in active,
                judged=deviations is not None,
            )
        )
    return out
