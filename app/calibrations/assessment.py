"""Judging drives against the vehicle's active calibration: one drive, or the vehicle's drives
since it was calibrated, as one cumulative drive (`app.pipeline.detection.assess`).

Nothing is reprocessed and nothing is stored: every call reads the stored tracks and the
calibration active now, so recalibrating or rolling back re-judges every drive at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from app.calibrations import service as calibrations
from app.calibrations.models import Calibration
from app.calibrations.schemas import Alarm as AlarmRead
from app.calibrations.schemas import AssessmentRead, TestRead, WheelAssessment
from app.core.db import Database
from app.drives import repository as drives_repository
from app.drives import service as drives
from app.drives.models import Drive, DriveStatus
from app.pipeline.detection import (
    OK,
    UNCALIBRATED,
    UNKNOWN,
    WARNING,
    Alarm,
    DetectionConfig,
    Nominal,
    Status,
    Test,
    WheelVerdict,
    assess,
)
from app.pipeline.vehicle import WHEELS
from app.vehicles import service as vehicles

DETECTION = DetectionConfig()
SPEC_REASON = "not judged: the declared ABS spec does not fit this drive (see its warnings)"


def drive_assessment(*, db: Database, drive_id: int) -> AssessmentRead:
    """One drive judged against the vehicle's active calibration."""
    drive, vehicle = drives.with_vehicle(db=db, drive_id=drive_id)
    drives.require_done(drive, "it can be assessed once it is done")
    record = calibrations.active(db=db, vehicle_id=vehicle.id)
    if record is None:
        return _uncalibrated([drive.id], drives.wheel_names(db=db, drive_id=drive.id))
    return _judge(db, record, [drive], vehicle_teeth=vehicle.teeth)


def vehicle_status(*, db: Database, vehicle_id: int) -> AssessmentRead:
    """The vehicle's drives since its active calibration, judged as one cumulative drive."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        everything, _ = drives_repository.list_drives(session, vehicle_id)
    record = calibrations.active(db=db, vehicle_id=vehicle_id)
    if record is None:
        return _uncalibrated([], sorted({w.wheel for d in everything for w in d.wheels}))
    sources = {s["drive_id"]: s for s in record.sources}
    # The calibration's own drives fix where "since" starts, as they were when it was made.
    starts = [datetime.fromisoformat(s["started_at"] or s["created_at"]) for s in sources.values()]
    since = max(starts)
    later = sorted(
        (d for d in everything if d.id not in sources and _when(d) > since),
        key=lambda d: (_when(d), d.id),
    )
    done = [d for d in later if d.status == DriveStatus.done]
    result = _judge(db, record, done, vehicle_teeth=vehicle.teeth)
    result.pending_drive_ids = [
        d.id for d in later if d.status in (DriveStatus.queued, DriveStatus.processing)
    ]
    if not done:
        result.notes.append("no processed drive since the calibration")
    return result


def vehicle_drive_assessments(*, db: Database, vehicle_id: int) -> dict[int, AssessmentRead]:
    """Every done drive of the vehicle, each judged on its own (for tables and comparisons)."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        everything, _ = drives_repository.list_drives(session, vehicle_id)
    done = [d for d in everything if d.status == DriveStatus.done]
    record = calibrations.active(db=db, vehicle_id=vehicle_id)
    if record is None:
        return {d.id: _uncalibrated([d.id], [w.wheel for w in d.wheels]) for d in done}  # listed
    arrays = drives.result_arrays(
        db=db, drive_ids=[d.id for d in done], keys=calibrations.TRACK_KEYS
    )
    return {d.id: _judge(db, record, [d], vehicle_teeth=vehicle.teeth, arrays=arrays) for d in done}


def _when(drive: Drive) -> datetime:
    return drive.started_at or drive.created_at


def _uncalibrated(drive_ids: list[int], wheels: Sequence[str]) -> AssessmentRead:
    reason = "no calibration yet: calibrate the vehicle from drives at nominal pressure"
    return AssessmentRead(
        status=UNCALIBRATED,
        calibration_id=None,
        drive_ids=drive_ids,
        driving_s=0.0,
        common_mode_hz=None,
        notes=[reason],
        wheels={w: _unjudged(UNCALIBRATED, reason) for w in sorted(set(wheels), key=WHEELS.index)},
    )


def _unjudged(status: Status, reason: str) -> WheelAssessment:
    """A wheel there is nothing to judge with, and why."""
    return WheelAssessment(
        status=status,
        deviation_hz=None,
        deviation_std_hz=None,
        warning_at_s=None,
        reason=reason,
        indicators={},
    )


def _judge(
    db: Database,
    record: Calibration,
    judged: Sequence[Drive],
    *,
    vehicle_teeth: int,
    arrays: dict | None = None,
) -> AssessmentRead:
    nominal = Nominal.from_dict(record.nominal)
    notes = []
    if record.teeth != vehicle_teeth:
        notes.append(
            f"the active calibration was learned with {record.teeth} teeth; the vehicle now "
            f"declares {vehicle_teeth}: recalibrate"
        )
    usable = [d for d in judged if not d.warnings]
    skipped = [d for d in judged if d.warnings]
    for d in skipped:
        notes.append(f"drive {d.id} is not judged: its declared ABS spec does not fit its data")
    if arrays is None:
        arrays = drives.result_arrays(
            db=db, drive_ids=[d.id for d in usable], keys=calibrations.TRACK_KEYS
        )
    tracks = [calibrations.tracks_of(arrays.get(d.id, {})) for d in usable]
    result = assess(tracks, nominal, config=DETECTION)
    ids = [d.id for d in usable]
    wheels = {w: _wheel(w, v, nominal, ids) for w, v in result.wheels.items()}
    for d in skipped:
        for wheel in drives.wheel_names(db=db, drive_id=d.id):
            wheels.setdefault(wheel, _unjudged(UNKNOWN, SPEC_REASON))
    status = result.status if usable else UNKNOWN
    return AssessmentRead(
        status=status,
        calibration_id=record.id,
        drive_ids=[d.id for d in judged],
        driving_s=result.driving_s,
        common_mode_hz=result.common_mode_hz,
        notes=notes,
        wheels=dict(sorted(wheels.items(), key=lambda kv: WHEELS.index(kv[0]))),
    )


def _alarm(alarm: Alarm | None, ids: Sequence[int]) -> AlarmRead | None:
    if alarm is None:
        return None
    return AlarmRead(
        drive_id=ids[alarm.drive_index], at_s=alarm.at_s, cumulative_s=alarm.cumulative_s
    )


def _test(test: Test | None, ids: Sequence[int], digits: int = 3) -> TestRead | None:
    if test is None:
        return None
    return TestRead(
        deviation=None if test.deviation is None else round(test.deviation, digits),
        deviation_std=None if test.deviation_std is None else round(test.deviation_std, digits),
        statistic=round(test.statistic, 2),
        peak=round(test.peak, 2),
        alarm=_alarm(test.alarm, ids),
        n=test.n,
    )


def _wheel(
    wheel: str, verdict: WheelVerdict, nominal: Nominal, ids: Sequence[int]
) -> WheelAssessment:
    cal = nominal.wheels.get(wheel)
    warning = _alarm(verdict.warning, ids)
    reason = None
    if verdict.status == WARNING and cal is not None:
        which = (
            "relative to the other wheels"
            if (
                verdict.relative.alarm is not None
                and (
                    verdict.absolute.alarm is None
                    or verdict.relative.alarm.cumulative_s < verdict.absolute.alarm.cumulative_s
                )
            )
            else "against its calibrated value"
        )
        reason = f"low pressure detected {which}"
        recovered = max(verdict.absolute.statistic, verdict.relative.statistic) < (
            0.1 * DETECTION.threshold
        )
        if recovered:
            # The warning latches (as in a car) but the evidence has gone: say so.
            reason += (
                f"; its resonance has come back since ({verdict.deviation_hz:+.2f} Hz over the "
                "recent driving): if the tire was re-inflated, calibrate again to clear it"
            )
        else:
            reason = (
                f"{-(verdict.deviation_hz or 0):.2f} Hz below its calibrated "
                f"{cal.resonance_hz:.2f} Hz; " + reason
            )
    elif verdict.status == UNKNOWN:
        reason = (
            f"too few resonance estimates ({verdict.n_estimates}) to judge: the drive was too "
            "short or slower than the ~30 km/h the estimator needs"
        )
    elif verdict.status == UNCALIBRATED:
        reason = "the active calibration has no record of this wheel"
    elif verdict.status == OK and cal is not None:
        reason = f"within the allowance of its calibrated {cal.resonance_hz:.2f} Hz"
    indicators = {
        "resonance": {
            "calibrated_hz": None if cal is None else cal.resonance_hz,
            "calibrated_std_hz": None if cal is None else cal.resonance_hz_std,
            "reference_speed_kmh": None if cal is None else cal.reference_speed_kmh,
            "speed_slope_hz_per_kmh": None if cal is None else cal.speed_slope_hz_per_kmh,
            "threshold": DETECTION.threshold,
            "absolute": _test(verdict.absolute, ids),
            "relative": _test(verdict.relative, ids),
        },
        "wheel_radius": None
        if verdict.radius is None
        else {
            "epsilon_evidence": _test(verdict.radius, ids, digits=6),
            "fused": DETECTION.fuse_radius,
            "note": (
                "eq. (5.2) eps deviation signed for this wheel (positive: this wheel or its "
                "diagonal partner turns faster, i.e. rolls on a smaller radius); it cannot tell "
                "diagonal partners apart, so it only confirms the resonance test"
            ),
        },
    }
    return WheelAssessment(
        status=verdict.status,
        deviation_hz=verdict.deviation_hz,
        deviation_std_hz=verdict.deviation_std_hz,
        warning_at_s=None if warning is None else warning.at_s,
        warning_drive_id=None if warning is None else warning.drive_id,
        reason=reason,
        indicators=indicators,
    )
