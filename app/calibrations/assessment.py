"""Judging drives: one drive, the vehicle's drives since its active calibration as one
cumulative drive, or every drive on its own. The rules are `app.pipeline.judgement`'s; this
module reads what they need (each use case in one read session, so one snapshot) and serves
the verdict as the API shows it.

Nothing is reprocessed and nothing is stored: every call reads the stored tracks and the
calibration active now, so recalibrating or rolling back re-judges every drive at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy.orm import Session

from app.calibrations import repository
from app.calibrations.models import Calibration
from app.calibrations.schemas import (
    AlarmRead,
    AssessmentRead,
    CusumRead,
    RadiusEvidenceRead,
    RadiusIndicator,
    ResonanceIndicators,
    WheelAssessment,
    WheelIndicators,
)
from app.core.db import Database
from app.core.errors import found
from app.drives import repository as drives_repository
from app.drives.models import Drive, DriveStatus
from app.drives.service import require_done
from app.pipeline.detection import Alarm, CusumResult, DetectionConfig
from app.pipeline.judgement import (
    NO_CALIBRATION,
    Judgement,
    WheelJudgement,
    judge_against_nominal,
    judge_wheels_against_each_other,
    nothing_to_judge,
)
from app.pipeline.nominal import Nominal
from app.vehicles import service as vehicles
from app.vehicles.models import Vehicle

DETECTION = DetectionConfig()


def drive_assessment(*, db: Database, drive_id: int) -> AssessmentRead:
    """One drive judged against the vehicle's active calibration, or wheel against wheel."""
    with db.read_session() as session:
        drive = found(drives_repository.get(session, drive_id, with_wheels=True), "drive", drive_id)
        require_done(drive, "it can be assessed once it is done")
        vehicle = vehicles.get(session=session, vehicle_id=drive.vehicle_id)
        record = _active(session, vehicle.id)
        if record is None:
            return _read(_wheel_against_wheel(drive), None, [drive.id])
        return _against(session, record, vehicle, [drive], cumulative=False)


def vehicle_status(*, db: Database, vehicle_id: int) -> AssessmentRead:
    """The vehicle's tires now: its drives since the active calibration judged as one
    cumulative drive; without a calibration, its latest processed drive wheel against wheel."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        everything = sorted(
            drives_repository.list_drives(session, vehicle_id)[0], key=lambda d: (_when(d), d.id)
        )
        record = _active(session, vehicle_id)
        if record is None:
            done = [d for d in everything if d.status == DriveStatus.done]
            if not done:
                return _read(
                    nothing_to_judge(calibrated=False, why="no processed drive yet"), None, []
                )
            result = _read(_wheel_against_wheel(done[-1]), None, [done[-1].id])
            result.notes.insert(0, NO_CALIBRATION)
            return result
        sources = {s["drive_id"]: s for s in record.sources}
        # The calibration's own drives fix where "since" starts, as they were when it was made.
        since = max(
            datetime.fromisoformat(s["started_at"] or s["created_at"]) for s in sources.values()
        )
        later = [d for d in everything if d.id not in sources and _when(d) > since]
        done = [d for d in later if d.status == DriveStatus.done]
        pending = [d.id for d in later if d.status in (DriveStatus.queued, DriveStatus.processing)]
        if not done:
            result = _read(
                nothing_to_judge(calibrated=True, why="no processed drive since the calibration"),
                record,
                [],
            )
        else:
            result = _against(session, record, vehicle, done, cumulative=True)
    result.pending_drive_ids = pending
    return result


def vehicle_drive_assessments(*, db: Database, vehicle_id: int) -> dict[int, AssessmentRead]:
    """Every done drive of the vehicle, each judged on its own (for tables and comparisons)."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        everything, _ = drives_repository.list_drives(session, vehicle_id)
        done = [d for d in everything if d.status == DriveStatus.done]
        record = _active(session, vehicle_id)
        if record is None:
            return {d.id: _read(_wheel_against_wheel(d), None, [d.id]) for d in done}
        stored = drives_repository.stored_results(session, [d.id for d in done if not d.warnings])
        nominal = record.learned_nominal()  # once, not per drive
        return {
            d.id: _against(
                session, record, vehicle, [d], cumulative=False, stored=stored, nominal=nominal
            )
            for d in done
        }


def _active(session: Session, vehicle_id: int) -> Calibration | None:
    calibration_id = repository.active_id(session, vehicle_id)
    return None if calibration_id is None else repository.get(session, calibration_id)


def _when(drive: Drive) -> datetime:
    return drive.started_at or drive.created_at


def _wheel_against_wheel(drive: Drive) -> Judgement:
    means = {w.wheel: w.resonance_hz_mean for w in drive.wheels}
    return judge_wheels_against_each_other(means, spec_fits=not drive.warnings)


def _against(
    session: Session,
    record: Calibration,
    vehicle: Vehicle,
    judged: Sequence[Drive],
    *,
    cumulative: bool,
    stored: dict | None = None,
    nominal: Nominal | None = None,
) -> AssessmentRead:
    """`judged` (done drives in time order, with their wheel rows) against the calibration."""
    usable = [d for d in judged if not d.warnings]
    skipped = [d for d in judged if d.warnings]
    if stored is None:
        stored = drives_repository.stored_results(session, [d.id for d in usable])
    tracks = [{w: s.wheel_track() for w, s in stored.get(d.id, {}).items()} for d in usable]
    nominal = nominal or record.learned_nominal()
    judgement = judge_against_nominal(
        tracks,
        nominal,
        config=DETECTION,
        cumulative=cumulative,
        unjudged_wheels=[w.wheel for d in skipped for w in d.wheels],
    )
    notes = []
    if record.teeth != vehicle.teeth:
        notes.append(
            f"the active calibration was learned with {record.teeth} teeth; the vehicle now "
            f"declares {vehicle.teeth}: recalibrate"
        )
    notes += [
        f"drive {d.id} is not judged: its declared ABS spec does not fit its data" for d in skipped
    ]
    result = _read(judgement, record, [d.id for d in judged], alarm_ids=[d.id for d in usable])
    result.notes = notes + result.notes
    for wheel, verdict in result.wheels.items():
        verdict.indicators = _indicators(
            wheel, judgement.wheels[wheel], nominal, [d.id for d in usable]
        )
    return result


def _read(
    judgement: Judgement,
    record: Calibration | None,
    drive_ids: list[int],
    *,
    alarm_ids: Sequence[int] = (),
) -> AssessmentRead:
    wheels = {}
    for wheel, verdict in judgement.wheels.items():
        warning = _alarm(verdict.warning, alarm_ids)
        wheels[wheel] = WheelAssessment(
            status=verdict.status,
            deviation_hz=verdict.deviation_hz,
            deviation_std_hz=verdict.deviation_std_hz,
            warning_at_s=None if warning is None else warning.at_s,
            warning_drive_id=None if warning is None else warning.drive_id,
            reason=verdict.reason,
            indicators=None,
        )
    return AssessmentRead(
        status=judgement.status,
        basis=judgement.basis,
        summary=judgement.summary,
        calibration_id=None if record is None else record.id,
        drive_ids=drive_ids,
        driving_s=judgement.driving_s,
        common_mode_hz=judgement.common_mode_hz,
        notes=list(judgement.notes),
        wheels=wheels,
    )


def _alarm(alarm: Alarm | None, ids: Sequence[int]) -> AlarmRead | None:
    if alarm is None:
        return None
    return AlarmRead(
        drive_id=ids[alarm.drive_index], at_s=alarm.at_s, cumulative_s=alarm.cumulative_s
    )


def _cusum(test: CusumResult, ids: Sequence[int]) -> CusumRead:
    return CusumRead(
        deviation=None if test.deviation is None else round(test.deviation, 3),
        deviation_std=None if test.deviation_std is None else round(test.deviation_std, 3),
        statistic=round(test.statistic, 2),
        peak=round(test.peak, 2),
        alarm=_alarm(test.alarm, ids),
        n=test.n,
    )


def _indicators(
    wheel: str, verdict: WheelJudgement, nominal: Nominal, ids: Sequence[int]
) -> WheelIndicators | None:
    """The detector's evidence behind a wheel's verdict (none for a verdict without it)."""
    evidence = verdict.evidence
    if evidence is None:
        return None
    cal = nominal.wheels.get(wheel)
    radius = evidence.radius
    return WheelIndicators(
        resonance=ResonanceIndicators(
            calibrated_hz=None if cal is None else cal.resonance_hz,
            calibrated_std_hz=None if cal is None else cal.resonance_hz_std,
            reference_speed_kmh=None if cal is None else cal.reference_speed_kmh,
            speed_slope_hz_per_kmh=None if cal is None else cal.speed_slope_hz_per_kmh,
            threshold=DETECTION.threshold,
            absolute=_cusum(evidence.absolute, ids),
            relative=_cusum(evidence.relative, ids),
        ),
        wheel_radius=None
        if radius is None
        else RadiusIndicator(
            epsilon_evidence=RadiusEvidenceRead(
                deviation=None if radius.deviation is None else round(radius.deviation, 6),
                deviation_std=None
                if radius.deviation_std is None
                else round(radius.deviation_std, 6),
                statistic=round(radius.statistic, 2),
                peak=round(radius.peak, 2),
                n=radius.n,
            ),
            fused=DETECTION.fuse_radius,
        ),
    )
