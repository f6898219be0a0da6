"""A vehicle learning its tires by itself: the reset (an engineer's "tires changed, learn
again", the driver's button of a car) and the worker's step that learns a calibration once
the drives since hold enough driving, or says why it will not.

While learning, the vehicle's activation is of no calibration: nothing judges its tires
against the ones it had, and each drive is judged wheel against wheel (the verdict of a
vehicle never calibrated), so a puncture during learning still warns. The worker calls
`advance` before it judges the vehicle; a status only reads what `advance` stored.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor, Via
from app.calibrations import repository
from app.calibrations.models import (
    Calibration,
    CalibrationActivation,
    CalibrationOrigin,
    VehicleChange,
    VehicleLearning,
)
from app.calibrations.service import pooled_tooth_errors, source_of
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.core.errors import ConflictError
from app.drives import repository as drives
from app.pipeline import PIPELINE_VERSION
from app.pipeline.learning import (
    DEFAULT_LOW_WHEEL_HZ,
    learnable_driving_s,
    low_wheel,
    measured_low,
    tire_spread_limit_hz,
    wheel_offsets_hz,
)
from app.pipeline.nominal import NominalConfig, NominalError, learn_nominal
from app.vehicles import service as vehicles

# Learning ends once this much driving above the calibration's minimum speed is in (on the
# wheel with the least), from drives of at least `LEARNING_MIN_DRIVE_S` each: a manual
# calibration's drives need 120 s each, but a car learns from whatever it is driven, and the
# issue's goal is a new calibration within 10 min of driving.
LEARNING_REQUIRED_S = 300.0
LEARNING_MIN_DRIVE_S = 60.0
# The newest drives since the change it learns from: enough for 5 min, and bounded, so a
# vehicle refused for weeks (a tire left low) costs the same per drive as any other.
LEARNING_MAX_DRIVES = 10
# The fleet's records whose scatter sets the low-wheel limit (the newest manual ones).
SPREAD_RECORDS = 200
WORKER = Actor.local("tpms-worker", Via.system)
REASON_TEXT = {"reset": "a reset", "new_tires": "new tires"}

Rejudge = Callable[[int], object]


def reset(
    *,
    db: Database,
    actor: Actor,
    vehicle_id: int,
    note: str | None,
    since: datetime | None = None,
    rejudge: Rejudge | None = None,
) -> VehicleLearning:
    """Put the vehicle into learning now: its calibration stops judging (an activation of no
    calibration, so a rollback to the old record stays one click), and the drives driven from
    `since` (now, unless given) on are learned from. A vehicle learning already starts again."""
    with db.write_session() as session:
        vehicles.get(session=session, vehicle_id=vehicle_id)
        previous = repository.active_id(session, vehicle_id)
        learning = start(session, vehicle_id, reason="reset", since=since, note=note)
        session.add(
            VehicleChange(
                vehicle_id=vehicle_id,
                calibration_id=previous,
                kind="reset",
                evidence={"note": note, "since": learning.since.isoformat()},
                status="applied",
                decided_at=learning.started_at,
            )
        )
        audit.record(
            session,
            actor,
            "vehicle.reset",
            object_type="vehicle",
            object_id=vehicle_id,
            vehicle_id=vehicle_id,
            details={
                "note": note,
                "since": learning.since.isoformat(),
                "active": [previous, None],
            },
        )
    if rejudge is not None:
        rejudge(vehicle_id)  # after commit: the worker learns from what is there already
    return learning


def start(
    session: Session,
    vehicle_id: int,
    *,
    reason: str,
    since: datetime | None,
    note: str | None = None,
    evidence: dict | None = None,
) -> VehicleLearning:
    """Open learning (ending any open one) and stop the calibration judging; no commit."""
    now = utcnow()
    repository.end_learning(session, vehicle_id, calibration_id=None, at=now)
    learning = VehicleLearning(
        vehicle_id=vehicle_id,
        reason=reason,
        note=note,
        evidence=evidence,
        started_at=now,
        since=since or now,
        driving_s=0.0,
        drive_ids=[],
    )
    session.add(learning)
    session.add(CalibrationActivation(vehicle_id=vehicle_id, calibration_id=None))
    session.flush()
    return learning


def current(session: Session, vehicle_ids: list[int]) -> dict[int, VehicleLearning]:
    """Each of these vehicles' open learning, if it has one (one query)."""
    rows = session.scalars(
        select(VehicleLearning).where(
            VehicleLearning.vehicle_id.in_(vehicle_ids), VehicleLearning.ended_at.is_(None)
        )
    )
    return {row.vehicle_id: row for row in rows}


def advance(*, db: Database, settings: Settings, vehicle_id: int) -> int | None:
    """The worker's step: with the drives since the change, update the vehicle's progress,
    and learn and activate a record (source "auto") once the criteria hold and nothing says
    a tire is low; the new record's id, or None while it learns on (or is not learning)."""
    with db.write_session() as session:
        learning = repository.open_learning(session, vehicle_id)
        if learning is None:
            return None
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        radius_m, _ = vehicle.effective_rolling_radius()
        config = NominalConfig(
            min_speed_kmh=settings.calibration_min_speed_kmh, min_driving_s=LEARNING_MIN_DRIVE_S
        )
        refs = drives.done_refs_since(
            session, vehicle_id, learning.since, limit=LEARNING_MAX_DRIVES
        )
        stored = drives.stored_results(session, [r.id for r in refs])
        tracks = {r.id: {w: s.wheel_track() for w, s in stored.get(r.id, {}).items()} for r in refs}
        usable = []
        driving_s = 0.0
        for ref in refs:
            got = learnable_driving_s(
                tracks[ref.id],
                rolling_radius_m=radius_m,
                min_speed_kmh=config.min_speed_kmh,
                block_s=config.block_s,
            )
            if got >= LEARNING_MIN_DRIVE_S:
                usable.append(ref.id)
                driving_s += got
        learning.driving_s = round(driving_s, 1)
        learning.drive_ids = usable
        if driving_s < LEARNING_REQUIRED_S:
            learning.refusal = None
            return None
        rows = drives.get_many(session, usable)
        refusal = measured_low(
            [(i, rows[i].pressures_kpa or {}) for i in usable], vehicle.nominal_pressure_kpa
        )
        nominal = None
        if refusal is None:
            try:
                nominal = learn_nominal(
                    [tracks[i] for i in usable],
                    names=[f"drive {i}" for i in usable],
                    rolling_radius_m=radius_m,
                    config=config,
                )
            except NominalError as exc:  # the drives disagree: a change still going on
                refusal = f"the drives since disagree, learning goes on: {exc}"
        if nominal is not None:
            before = _record_before(session, vehicle_id, learning.started_at)
            limit = DEFAULT_LOW_WHEEL_HZ if before is not None else _spread_limit_hz(session)
            then = None if before is None else before.learned_nominal()
            refusal = low_wheel(nominal, limit, then)
        tooth_errors = None
        if refusal is None and nominal is not None:
            try:
                tooth_errors = pooled_tooth_errors(
                    nominal, [rows[i] for i in usable], {i: stored[i] for i in usable}
                )
            except ConflictError as exc:
                refusal = exc.detail
        learning.refusal = refusal
        if refusal is not None or nominal is None or tooth_errors is None:
            return None
        record = Calibration(
            vehicle_id=vehicle_id,
            note=f"learned by itself after {REASON_TEXT.get(learning.reason, learning.reason)}"
            + (f": {learning.note}" if learning.note else ""),
            drive_ids=usable,
            sources=[source_of(rows[i]) for i in usable],
            teeth=vehicle.teeth,
            clock_period_s=vehicle.clock_period_s,
            rolling_radius_m=radius_m,
            pipeline_version=PIPELINE_VERSION,
            source=CalibrationOrigin.auto,
            evidence={
                "learning_id": learning.id,
                "reason": learning.reason,
                "since": learning.since.isoformat(),
                "driving_s": learning.driving_s,
            },
        )
        record.learned(nominal, tooth_errors)
        repository.add(session, record)
        repository.activate(session, record)
        learning.ended_at = utcnow()
        learning.calibration_id = record.id
        audit.record(
            session,
            WORKER,
            "calibration.learned",
            object_type="calibration",
            object_id=record.id,
            vehicle_id=vehicle_id,
            details={"drive_ids": usable, "learning_id": learning.id, "active": [None, record.id]},
        )
        return record.id


def _record_before(session: Session, vehicle_id: int, started_at: datetime) -> Calibration | None:
    """The vehicle's newest record made before learning started: the tires it had."""
    return session.scalars(
        select(Calibration)
        .where(Calibration.vehicle_id == vehicle_id, Calibration.created_at <= started_at)
        .order_by(Calibration.id.desc())
        .limit(1)
    ).first()


def _spread_limit_hz(session: Session) -> float:
    """The low-wheel limit from the fleet's own manual calibrations' scatter."""
    records = session.scalars(
        select(Calibration)
        .where(Calibration.source == CalibrationOrigin.manual)
        .order_by(Calibration.id.desc())
        .limit(SPREAD_RECORDS)
    )
    offsets = [x for r in records for x in wheel_offsets_hz(r.learned_nominal()).values()]
    return tire_spread_limit_hz(offsets)
