"""What a vehicle's history shows changed since its calibration: wheel swaps (proposed, then
applied or dismissed by an engineer), new tires (learning starts at once, unless their damping
alone says so while all four sit lower: proposed like a swap), and a tire re-inflated after a
warning (judging starts again from that drive, the calibration kept).

The worker scans each drive judged under the active calibration once (`DriveChangeScan`), after
it learns and before it judges, so a new drive costs what one drive costs; the pure reading is
`app.pipeline.changes`. A swap applied is a new record (source "swap"): the old nominals
permuted to the wheels their tires went to, the tooth errors left with their hubs, the wheel
radius comparison learned again from the drive that showed the swap.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.calibrations import assessment, learning, repository
from app.calibrations.models import (
    Calibration,
    CalibrationOrigin,
    DriveChangeScan,
    VehicleChange,
)
from app.calibrations.service import source_of
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.core.errors import ConflictError, NotFoundError, found
from app.drives import repository as drives
from app.drives.models import Drive
from app.judgements import service as judgements
from app.pipeline import PIPELINE_VERSION
from app.pipeline.changes import (
    drive_levels,
    find_change,
    permuted,
    reinflated,
    ring_changed,
)
from app.pipeline.detection import WARNING
from app.pipeline.judgement import Basis
from app.pipeline.learning import measured_low
from app.pipeline.nominal import NominalConfig, learn_radius
from app.pipeline.vehicle import WHEELS
from app.vehicles import service as vehicles

# Drives scanned per worker pass: a long history after a recalibration is caught up over a
# few passes rather than in one long transaction.
SCAN_PER_PASS = 20
PROPOSED, APPLIED, DISMISSED = "proposed", "applied", "dismissed"
Rejudge = Callable[[int], object]


def scan(*, db: Database, settings: Settings, vehicle_id: int) -> int:
    """Look at the drives since the active calibration not looked at yet (oldest first, a
    pass's worth); record a swap (or new tires that sit lower) as proposed, and start
    learning on other new tires. How many drives were looked at."""
    with db.write_session() as session:
        record = repository.active(session, vehicle_id)
        if record is None:
            return 0
        usable = judgements.judged_drives(session, record).usable
        seen = dict(
            session.execute(
                select(DriveChangeScan.drive_id, DriveChangeScan.drive_generation).where(
                    DriveChangeScan.calibration_id == record.id,
                    DriveChangeScan.drive_id.in_([r.id for r in usable]),
                )
            ).all()
        )
        todo = [r for r in usable if seen.get(r.id) != r.generation][:SCAN_PER_PASS]
        if not todo:
            return 0
        nominal = record.learned_nominal()
        tracks = drives.stored_results(session, [r.id for r in todo])
        uploaded = drives.get_many(session, [r.id for r in todo])
        for ref in todo:
            session.merge(
                DriveChangeScan(
                    drive_id=ref.id, calibration_id=record.id, drive_generation=ref.generation
                )
            )
            if not _new_since(uploaded.get(ref.id), record):
                continue
            rings = _changed_rings(record, tracks.get(ref.id, {}))
            if rings:
                _learn_rings_again(session, record, ref.id, rings, tracks[ref.id])
                break  # the new record scans the rest
            drive = {w: s.wheel_track() for w, s in tracks.get(ref.id, {}).items()}
            levels = drive_levels(drive, nominal, min_speed_kmh=settings.calibration_min_speed_kmh)
            finding = find_change(levels, nominal)
            if finding.kind == "swap" or finding.confirm:
                # A swap, or new tires that sit lower (another type, or four tires losing
                # pressure): an engineer says which, once; meanwhile the calibration judges.
                if not _known(session, record.id, finding.kind, finding.permutation):
                    session.add(
                        VehicleChange(
                            vehicle_id=vehicle_id,
                            calibration_id=record.id,
                            drive_id=ref.id,
                            kind=finding.kind,
                            name=finding.name or "new tires?",
                            permutation=finding.permutation,
                            evidence=finding.evidence(),
                            status=PROPOSED,
                        )
                    )
            elif finding.kind == "new_tires":
                change = VehicleChange(
                    vehicle_id=vehicle_id,
                    calibration_id=record.id,
                    drive_id=ref.id,
                    kind="new_tires",
                    evidence=finding.evidence(),
                    status=APPLIED,
                    decided_at=utcnow(),
                )
                session.add(change)
                session.flush()
                learning.start(
                    session,
                    vehicle_id,
                    reason="new_tires",
                    since=ref.when,
                    note=f"new tires on drive {ref.id}",
                    evidence={"change_id": change.id} | finding.evidence(),
                )
                break  # the calibration no longer judges: the rest is learning's
        return len(todo)


def _changed_rings(record: Calibration, stored: dict) -> list[str]:
    """The wheels whose tooth-error pattern on this drive is another ring's than the
    record's (the worker processed them with the record's as a prior, which a pattern that
    does not line up leaves alone)."""
    out = []
    for wheel, entry in sorted(record.tooth_errors.items(), key=lambda kv: WHEELS.index(kv[0])):
        if wheel not in stored:
            continue
        own = stored[wheel].tooth_errors
        if ring_changed(own.tooth_errors_rad, own.tooth_error_std_rad, entry["tooth_errors_rad"]):
            out.append(wheel)
    return out


def _learn_rings_again(
    session: Session, record: Calibration, drive_id: int, wheels: list[str], stored: dict
) -> None:
    """A new record (source auto) with these wheels' tooth errors learned again from the drive;
    the tires' nominals and its drives stay the record's, so judging goes on as it was
    (a warning stays), and the change is listed."""
    renewed = dict(record.tooth_errors)
    for wheel in wheels:
        own = stored[wheel].tooth_errors
        renewed[wheel] = {
            "tooth_errors_rad": [float(x) for x in own.tooth_errors_rad],
            "tooth_error_std_rad": [float(x) for x in own.tooth_error_std_rad],
        }
    successor = Calibration(
        vehicle_id=record.vehicle_id,
        note=f"{', '.join(wheels)}: ABS ring or sensor changed on drive {drive_id}; its tooth "
        f"errors learned again (calibration {record.id} otherwise)",
        drive_ids=list(record.drive_ids),
        sources=list(record.sources),
        teeth=record.teeth,
        clock_period_s=record.clock_period_s,
        rolling_radius_m=record.rolling_radius_m,
        pipeline_version=PIPELINE_VERSION,
        nominal=dict(record.nominal),
        tooth_errors=renewed,
        source=CalibrationOrigin.auto,
        evidence={"ring": wheels, "drive_id": drive_id, "from_calibration_id": record.id},
    )
    repository.add(session, successor)
    repository.activate(session, successor)
    session.add(
        VehicleChange(
            vehicle_id=record.vehicle_id,
            calibration_id=record.id,
            drive_id=drive_id,
            kind="ring",
            name=f"{', '.join(wheels)} ABS ring or sensor changed",
            evidence={"wheels": wheels},
            status=APPLIED,
            decided_at=utcnow(),
            result_calibration_id=successor.id,
        )
    )
    audit.record(
        session,
        learning.WORKER,
        "calibration.ring",
        object_type="calibration",
        object_id=successor.id,
        vehicle_id=record.vehicle_id,
        details={"drive_id": drive_id, "wheels": wheels, "active": [record.id, successor.id]},
    )


def check_reinflation(*, db: Database, settings: Settings, vehicle_id: int) -> bool:
    """After the vehicle is judged: when it warns, and its last drive (not the one that raised
    a warning) fits the calibration as it is, a tire was re-inflated (or all four, after a
    cold morning): record it, so that judging starts again from that drive and the warning
    ends, the calibration kept. Whether it did (judge the vehicle again then)."""
    status = assessment.vehicle_status(db=db, vehicle_id=vehicle_id)
    warned = {w for w, v in status.wheels.items() if v.status == WARNING}
    if status.basis != Basis.CALIBRATION or not warned or not status.drive_ids:
        return False
    if status.rejudging_drives or status.pending_drive_ids:
        return False  # judged to the end first
    last = status.drive_ids[-1]
    if any(status.wheels[w].warning_drive_id == last for w in warned):
        return False
    with db.write_session() as session:
        record = repository.active(session, vehicle_id)
        if record is None or record.id != status.calibration_id:
            return False
        if repository.restarts(session, [record.id]).get(record.id, (None,))[0] == last:
            return False
        shown = drives.get(session, last)
        if not _new_since(shown, record) or shown is None:
            return False
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        if measured_low([(last, shown.pressures_kpa or {})], vehicle.nominal_pressure_kpa):
            return False  # the gauge says a tire is still low: not re-inflated
        stored = drives.stored_results(session, [last]).get(last, {})
        nominal = record.learned_nominal()
        levels = drive_levels(
            {w: s.wheel_track() for w, s in stored.items()},
            nominal,
            min_speed_kmh=settings.calibration_min_speed_kmh,
        )
        if not reinflated(levels, nominal):
            return False
        finding = find_change(levels, nominal)
        session.add(
            VehicleChange(
                vehicle_id=vehicle_id,
                calibration_id=record.id,
                drive_id=last,
                kind="reinflation",
                name=f"{', '.join(sorted(warned, key=WHEELS.index))} re-inflated",
                evidence={"wheels": sorted(warned, key=WHEELS.index)} | finding.evidence(),
                status=APPLIED,
                decided_at=utcnow(),
            )
        )
        audit.record(
            session,
            learning.WORKER,
            "vehicle.reinflated",
            object_type="vehicle",
            object_id=vehicle_id,
            vehicle_id=vehicle_id,
            details={"drive_id": last, "wheels": sorted(warned), "calibration_id": record.id},
        )
    return True


def _new_since(drive: Drive | None, record: Calibration) -> bool:
    """Whether the drive came in after the record was made: a change is found in new data.
    The drives an engineer had when calibrating (a history uploaded before, however dated)
    are theirs to have judged; what they chose to calibrate from says the tires then."""
    return drive is not None and drive.created_at > record.created_at


def _known(
    session: Session, calibration_id: int, kind: str | None, permutation: dict | None
) -> bool:
    """A change of this kind (a swap: of this pattern) already proposed, applied or dismissed
    against this calibration: an engineer is asked once."""
    rows = session.scalars(
        select(VehicleChange.permutation).where(
            VehicleChange.calibration_id == calibration_id, VehicleChange.kind == kind
        )
    )
    return any(p == permutation for p in rows)


def list_for_vehicle(
    *, db: Database, vehicle_id: int, limit: int, offset: int
) -> tuple[list[VehicleChange], int]:
    with db.read_session() as session:
        vehicles.get(session=session, vehicle_id=vehicle_id)
        where = VehicleChange.vehicle_id == vehicle_id
        total = session.scalar(select(func.count()).select_from(VehicleChange).where(where))
        rows = session.scalars(
            select(VehicleChange)
            .where(where)
            .order_by(VehicleChange.id.desc())
            .offset(offset)
            .limit(limit)
        )
        return list(rows), int(total or 0)


def apply(
    *,
    db: Database,
    actor: Actor,
    vehicle_id: int,
    change_id: int,
    rejudge: Rejudge | None = None,
) -> VehicleChange:
    """Apply a proposed change: a swap is a new record of the permuted nominals, active at
    once; new tires start learning from their drive on."""
    with db.write_session() as session:
        change = _proposed(session, vehicle_id, change_id, "applied")
        if change.kind == "new_tires":
            _learn_new_tires(session, actor, change)
        else:
            _apply_swap(session, actor, change)
    if rejudge is not None:
        rejudge(vehicle_id)
    return change


def _learn_new_tires(session: Session, actor: Actor, change: VehicleChange) -> None:
    """An engineer confirms the tires were changed: learning starts from the drive that showed
    them (its refusals still hold: a low tire among them is not learned)."""
    shown = None if change.drive_id is None else drives.get(session, change.drive_id)
    if shown is None:
        raise ConflictError(f"the drive that showed change {change.id} was deleted")
    if repository.active_id(session, change.vehicle_id) != change.calibration_id:
        raise ConflictError(
            f"change {change.id} was found against calibration {change.calibration_id}, which "
            "is no longer active: dismiss it"
        )
    learning.start(
        session,
        change.vehicle_id,
        reason="new_tires",
        since=shown.started_at or shown.created_at,
        note=f"new tires on drive {shown.id} (confirmed)",
        evidence={"change_id": change.id} | dict(change.evidence or {}),
    )
    change.status, change.decided_at = APPLIED, utcnow()
    audit.record(
        session,
        actor,
        "vehicle.new_tires",
        object_type="vehicle",
        object_id=change.vehicle_id,
        vehicle_id=change.vehicle_id,
        details={
            "change_id": change.id,
            "drive_id": shown.id,
            "active": [change.calibration_id, None],
        },
    )


def _apply_swap(session: Session, actor: Actor, change: VehicleChange) -> None:
    """A new record of the permuted nominals, active at once."""
    vehicle_id, change_id = change.vehicle_id, change.id
    if change.permutation is None:
        raise ConflictError(f"change {change_id} is {change.kind}: it cannot be applied")
    old_id = change.calibration_id or 0  # a swap is always found against a record
    old = found(repository.get(session, old_id), "calibration", old_id)
    if repository.active_id(session, vehicle_id) != old.id:
        raise ConflictError(
            f"change {change_id} was found against calibration {old.id}, which is no longer "
            "active: dismiss it, or activate that record first"
        )
    evidence_drive = None if change.drive_id is None else drives.get(session, change.drive_id)
    if evidence_drive is None:
        raise ConflictError(f"the drive that showed change {change_id} was deleted")
    nominal = permuted(old.learned_nominal(), change.permutation)
    stored = drives.stored_results(session, [evidence_drive.id]).get(evidence_drive.id, {})
    radius = learn_radius(
        [{w: s.wheel_track() for w, s in stored.items()}],
        old.rolling_radius_m,
        NominalConfig(),
    )
    nominal = replace(nominal, radius=radius)
    record = Calibration(
        vehicle_id=vehicle_id,
        note=f"{change.name} on drive {evidence_drive.id} (applied to calibration {old.id})",
        drive_ids=[evidence_drive.id],
        sources=[source_of(evidence_drive)],
        teeth=old.teeth,
        clock_period_s=old.clock_period_s,
        rolling_radius_m=old.rolling_radius_m,
        pipeline_version=PIPELINE_VERSION,
        source=CalibrationOrigin.swap,
        evidence={"change_id": change.id, "from_calibration_id": old.id}
        | {"permutation": change.permutation},
    )
    record.nominal = nominal.to_dict()
    record.tooth_errors = dict(old.tooth_errors)  # the rings stay on their hubs
    repository.add(session, record)
    repository.activate(session, record)
    repository.end_learning(session, vehicle_id, calibration_id=record.id, at=utcnow())
    change.status, change.decided_at = APPLIED, utcnow()
    change.result_calibration_id = record.id
    audit.record(
        session,
        actor,
        "calibration.swap",
        object_type="calibration",
        object_id=record.id,
        vehicle_id=vehicle_id,
        details={
            "change_id": change.id,
            "permutation": change.permutation,
            "active": [old.id, record.id],
        },
    )


def dismiss(*, db: Database, actor: Actor, vehicle_id: int, change_id: int) -> VehicleChange:
    with db.write_session() as session:
        change = _proposed(session, vehicle_id, change_id, "dismissed")
        change.status, change.decided_at = DISMISSED, utcnow()
        audit.record(
            session,
            actor,
            "vehicle.change_dismissed",
            object_type="vehicle",
            object_id=vehicle_id,
            vehicle_id=vehicle_id,
            details={"change_id": change.id, "kind": change.kind, "name": change.name},
        )
        return change


def _proposed(session: Session, vehicle_id: int, change_id: int, to: str) -> VehicleChange:
    change = session.get(VehicleChange, change_id)
    if change is None or change.vehicle_id != vehicle_id:
        raise NotFoundError(f"vehicle {vehicle_id} has no change {change_id}")
    if change.status != PROPOSED:
        raise ConflictError(f"change {change_id} is {change.status} already; it cannot be {to}")
    return change
