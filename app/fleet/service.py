"""The fleet summary: each vehicle of a page with its drive counts, its latest drive and the
verdict on its tires now, so the fleet page needs one request whatever the fleet's size."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from app.calibrations import assessment
from app.core.db import Database
from app.fleet import repository
from app.fleet.repository import DriveWheelValue, FleetSort
from app.fleet.schemas import DriveCounts, FleetVehicleRead, LastDrive, SpreadBox, SpreadRead
from app.judgements import settings as detection_settings
from app.judgements.service import DETECTION
from app.vehicles import repository as vehicles_repository
from app.vehicles.models import Vehicle
from app.vehicles.schemas import VehicleRead


def fleet_page(
    *,
    db: Database,
    sort: FleetSort,
    limit: int,
    offset: int,
    wake: Callable[[int], object] | None = None,
) -> tuple[list[FleetVehicleRead], int]:
    """A page of the fleet in `sort` order, and how many vehicles there are in all."""
    with db.read_session() as session:
        vehicles, total = repository.page(session, sort=sort, limit=limit, offset=offset)
        ids = [v.id for v in vehicles]
        counts = repository.drive_counts(session, ids)
        latest = repository.latest_drives(session, ids)
        rows = [
            (
                VehicleRead.of(v),
                DriveCounts.of(counts.get(v.id, {})),
                None
                if (d := latest.get(v.id)) is None
                else LastDrive.model_validate(d, from_attributes=True),
            )
            for v in vehicles
        ]
    # Each verdict is its vehicle's stored judgement, read for the whole page at once.
    statuses = assessment.vehicle_statuses(
        db=db, vehicle_ids=[vehicle.id for vehicle, _, _ in rows], wake=wake
    )
    page = [
        FleetVehicleRead(
            vehicle=vehicle, drives=drive_counts, last_drive=last_drive, status=statuses[vehicle.id]
        )
        for vehicle, drive_counts, last_drive in rows
        if vehicle.id in statuses  # not deleted since the page was read
    ]
    return page, total


SpreadGroup = Literal["vehicle", "tire", "pressure"]
SpreadMetric = Literal["deviation", "resonance"]
# Below this fraction of the vehicle's nominal pressure (the lower of the measurements before
# and after the drive: a leak ends lower) a wheel was under-inflated on that drive.
UNDER_INFLATED_BELOW = 0.9
MAX_OUTLIERS = 100
# Boxes of this many groups (4 wheels each) at most unless asked: a plot of 40 vehicles is
# still read, one of 500 is not, and draws for seconds.
DEFAULT_MAX_GROUPS = 40
MAX_GROUPS = 1000


def pressure_state(pressures_kpa: dict | None, nominal_kpa: float | None, wheel: str) -> str:
    """A wheel's measured state on a drive: "under-inflated", "nominal", or "unknown" without
    a measurement or a nominal pressure.

    >>> pressure_state({"RL": {"before": 180, "after": 176}}, 220, "RL")
    'under-inflated'
    >>> pressure_state({"RL": {"before": 220}}, 220, "FL")
    'unknown'
    """
    measured = (pressures_kpa or {}).get(wheel) or {}
    values = [v for v in (measured.get("before"), measured.get("after")) if v is not None]
    if not values or not nominal_kpa:
        return "unknown"
    return "under-inflated" if min(values) < UNDER_INFLATED_BELOW * nominal_kpa else "nominal"


def spread(
    *,
    db: Database,
    group_by: SpreadGroup,
    metric: SpreadMetric,
    max_groups: int = DEFAULT_MAX_GROUPS,
    wake: Callable[[int], object] | None = None,
) -> SpreadRead:
    """Every done drive's wheels of the fleet, grouped, as box statistics: the page draws
    boxes, not one point per drive. Of more than `max_groups` groups (500 vehicles), those
    whose lowest wheel median sits lowest are kept: the ones to look at first, and a plot
    that stays readable and the same size at 50 vehicles and at 500."""
    with db.read_session() as session:
        vehicles = {v.id: v for v in vehicles_repository.list_all(session)[0]}
        active = detection_settings.active_for(session, list(vehicles))
        values = repository.done_wheel_values(
            session,
            {v: a.config.key for v, a in active.items()},
            DETECTION.key,
            with_pressures=group_by == "pressure",
        )
    grouped: dict[tuple[str, str], list[float]] = {}
    for row in values:
        value = row.deviation_hz if metric == "deviation" else row.resonance_hz_mean
        if value is None:
            continue
        key = (_group(row, vehicles.get(row.vehicle_id), group_by), row.wheel)
        grouped.setdefault(key, []).append(value)
    lowest: dict[str, float] = {}  # group -> its lowest wheel median
    for (group, _), group_values in grouped.items():
        median = float(np.median(group_values))
        lowest[group] = min(median, lowest.get(group, median))
    kept = set(sorted(lowest, key=lambda g: (lowest[g], g))[:max_groups])
    drives = {row.drive_id: row for row in values}
    behind = {r.vehicle_id for r in drives.values() if r.calibrated and not r.judged}
    if wake is not None:
        for vehicle_id in sorted(behind):
            wake(vehicle_id)
    return SpreadRead(
        group_by=group_by,
        metric=metric,
        boxes=[_box(g, w, v) for (g, w), v in sorted(grouped.items()) if g in kept],
        groups_total=len(lowest),
        drives=len(drives),
        not_calibrated=sum(not r.calibrated for r in drives.values()),
        not_judged=sum(r.calibrated and not r.judged for r in drives.values()),
    )


def _group(row: DriveWheelValue, vehicle: Vehicle | None, group_by: SpreadGroup) -> str:
    if group_by == "tire":
        return (vehicle.tire if vehicle else None) or "unknown tire"
    if group_by == "pressure":
        nominal = vehicle.nominal_pressure_kpa if vehicle else None
        return pressure_state(row.pressures_kpa, nominal, row.wheel)
    # Told apart by id: two vehicles may once have had one name.
    return f"{vehicle.name if vehicle else 'vehicle'} (#{row.vehicle_id})"


def _box(group: str, wheel: str, values: list[float]) -> SpreadBox:
    x = np.sort(np.asarray(values, dtype=np.float64))
    q1, median, q3 = (float(q) for q in np.percentile(x, [25, 50, 75]))
    reach = 1.5 * (q3 - q1)
    inside = x[(x >= q1 - reach) & (x <= q3 + reach)]
    outside = x[(x < q1 - reach) | (x > q3 + reach)]
    return SpreadBox(
        group=group,
        wheel=wheel,
        n=int(x.size),
        mean=float(x.mean()),
        q1=q1,
        median=median,
        q3=q3,
        lower_fence=float(inside.min()),
        upper_fence=float(inside.max()),
        outliers=[float(v) for v in outside[:MAX_OUTLIERS]],
    )
