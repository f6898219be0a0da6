"""Judging drives: one drive, the vehicle's drives since its active calibration as one
cumulative drive, or every drive on its own. The rules are `app.pipeline.judgement`'s; this
module reads what they need (each use case in one read session) and serves the verdict as the
API shows it.

A vehicle's status comes from its stored judgement (`app.judgements`): the detector's state
after its latest judged drive, not a new run over every track. A single drive, or every drive
on its own, is still judged from its tracks against the calibration active now.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sqlalchemy.orm import Session

from app.calibrations import learning, repository
from app.calibrations.models import Calibration, VehicleChange, VehicleLearning
from app.calibrations.schemas import (
    AlarmRead,
    AssessmentRead,
    CusumRead,
    LearningRead,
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
from app.drives.repository import DriveRef
from app.drives.service import require_done
from app.judgements import service as judgements
from app.judgements import settings as detection_settings
from app.judgements.settings import ActiveSettings
from app.pipeline.detection import (
    UNKNOWN,
    WARNING,
    Alarm,
    CusumResult,
    DetectionConfig,
    DetectorState,
    calendar_day,
)
from app.pipeline.judgement import (
    NO_CALIBRATION,
    Judgement,
    WheelJudgement,
    judge_state,
    nothing_to_judge,
)
from app.pipeline.nominal import Nominal
from app.vehicles import repository as vehicles_repository
from app.vehicles import service as vehicles
from app.vehicles.models import Vehicle


def drive_assessment(*, db: Database, drive_id: int) -> AssessmentRead:
    """One drive judged against the vehicle's active calibration, or wheel against wheel."""
    with db.read_session() as session:
        drive = found(drives_repository.get(session, drive_id, with_wheels=True), "drive", drive_id)
        require_done(drive, "it can be assessed once it is done")
        vehicle = vehicles.get(session=session, vehicle_id=drive.vehicle_id)
        record = repository.active(session, vehicle.id)
        if record is None:
            return _read(_wheel_against_wheel(session, drive), None, [drive.id])
        active = detection_settings.active(session, vehicle.id)
        result = _against(session, record, vehicle, [drive], cumulative=False, active=active)
        swaps = repository.proposed(session, [vehicle.id]).get(vehicle.id, [])
        shown = [s for s in swaps if s.drive_id is not None and _not_before(session, drive, s)]
        return _held_for_swaps(result, shown)


def vehicle_status(
    *, db: Database, vehicle_id: int, wake: Callable[[int], object] | None = None
) -> AssessmentRead:
    """The vehicle's tires now: its drives since the active calibration judged as one
    cumulative drive; without a calibration, its latest processed drive wheel against wheel.

    When the stored judgement is behind, `wake` (the queue's) asks a worker to store it; when
    it is further behind than a request may catch up itself, the verdict is of the drives
    judged so far and `rejudging_drives` says how many wait."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        return _statuses(session, [vehicle], wake)[vehicle_id]


def vehicle_statuses(
    *, db: Database, vehicle_ids: Sequence[int], wake: Callable[[int], object] | None = None
) -> dict[int, AssessmentRead]:
    """`vehicle_status` of each of these vehicles (one deleted meanwhile is left out), in a
    fixed number of queries for all of them: a page of the fleet."""
    with db.read_session() as session:
        found_vehicles = vehicles_repository.get_many(session, vehicle_ids)
        return _statuses(session, found_vehicles, wake)


def _statuses(
    session: Session, of: Sequence[Vehicle], wake: Callable[[int], object] | None
) -> dict[int, AssessmentRead]:
    ids = [v.id for v in of]
    records = repository.active_records(session, ids)
    refs = drives_repository.drive_refs_of(session, ids)
    restarts = repository.restarts(session, [r.id for r in records.values()])
    judged = {
        records[v.id].id: (
            records[v.id],
            judgements.judged_drives(
                session, records[v.id], refs[v.id], restarts.get(records[v.id].id)
            ),
        )
        for v in of
        if v.id in records
    }
    active = detection_settings.active_for(session, ids)
    # One call per settings in use: each judges its vehicles' chains under its own key.
    by_settings: dict[str, dict] = {}
    for v in of:
        if v.id in records and judged[records[v.id].id][1].ids:
            by_settings.setdefault(active[v.id].config.key, {})[records[v.id].id] = judged[
                records[v.id].id
            ]
    configs = {a.config.key: a.config for a in active.values()}
    standings: dict[int, judgements.Standing] = {}
    for key, group in by_settings.items():
        standings |= judgements.standings(session, group, config=configs[key])
    skipped = drives_repository.wheel_names_of(
        session, [r.id for _, j in judged.values() for r in j.skipped]
    )
    uncalibrated = [v.id for v in of if v.id not in records]
    latest = {
        v_id: done[-1].id
        for v_id in uncalibrated
        if (done := [r for r in refs[v_id] if r.status == DriveStatus.done])
    }
    # Without a calibration the state is the last judgeable evidence, not the last drive: a
    # crawl with no estimate after a drive that showed a soft tire must not hide it.
    evidence = drives_repository.latest_judgeable(session, uncalibrated) if uncalibrated else {}
    latest_drives = drives_repository.get_many(
        session, [d for v_id, d in latest.items() if v_id not in evidence]
    )
    shown = {
        v_id: drive
        for v_id in uncalibrated
        if (drive := evidence.get(v_id) or latest_drives.get(latest.get(v_id, -1))) is not None
    }
    against = judgements.against_each_other(session, list(shown.values()))
    out = {}
    for vehicle in of:
        record = records.get(vehicle.id)
        if record is None:
            drive = shown.get(vehicle.id)
            if drive is None:
                why = "no processed drive yet"
                out[vehicle.id] = _read(nothing_to_judge(calibrated=False, why=why), None, [])
                continue
            result = _read(against[drive.id], None, [drive.id])
            result.evidence_at = drive.started_at or drive.created_at
            result.notes.insert(0, NO_CALIBRATION)
            later = [r.id for r in refs[vehicle.id] if r.status == DriveStatus.done]
            later = later[later.index(drive.id) + 1 :]
            if later:
                result.notes.insert(
                    1,
                    f"judged on drive {drive.id}, the latest whose wheels can be compared; the "
                    f"later drive{'s' if len(later) > 1 else ''} "
                    f"{', '.join(map(str, later[-3:]))} had nothing to compare (estimates on "
                    "fewer than two wheels, or an ABS spec that does not fit)",
                )
            out[vehicle.id] = result
            continue
        drives_now = judged[record.id][1]
        standing = standings.get(record.id)
        if standing is None:
            result = _read(
                nothing_to_judge(calibrated=True, why="no processed drive since the calibration"),
                record,
                [],
            )
        else:
            result = _from_standing(
                record, vehicle, drives_now, standing, skipped, active[vehicle.id]
            )
            if standing.unstored and wake is not None:
                wake(vehicle.id)
        result.pending_drive_ids = drives_now.pending
        out[vehicle.id] = result
    for vehicle in of:
        record = records.get(vehicle.id)
        restart = restarts.get(record.id) if record is not None else None
        if restart is not None and vehicle.id in out:
            out[vehicle.id].notes.insert(
                0,
                f"judged from drive {restart[0]} on: a tire was re-inflated there, which ended "
                "the warning before (the calibration is kept)",
            )
    for vehicle_id, asked in repository.proposed(session, ids, "new_tires").items():
        for change in asked:
            if vehicle_id in out and change.calibration_id == out[vehicle_id].calibration_id:
                # The warning stands: it may be the loss it looks like.
                out[vehicle_id].notes.insert(0, _new_tires_question(change))
    for vehicle_id, swaps in repository.proposed(session, ids).items():
        if vehicle_id in out:
            result = out[vehicle_id]
            order = {drive_id: k for k, drive_id in enumerate(result.drive_ids)}
            # Warnings from the swap's drive on are the swap's, until it is decided.
            out[vehicle_id] = _held_for_swaps(
                result, [s for s in swaps if s.drive_id in order], order
            )
    for vehicle_id, open_learning in learning.current(session, ids).items():
        if vehicle_id in out:
            read = learning_read(open_learning)
            out[vehicle_id].learning = read
            # Learning, not "never calibrated": say what it waits for.
            notes = [n for n in out[vehicle_id].notes if n != NO_CALIBRATION]
            out[vehicle_id].notes = notes
            notes.insert(0, read.text)
            if read.refusal:
                out[vehicle_id].notes.insert(1, f"not learned yet: {read.refusal}")
    return out


def _new_tires_question(change: VehicleChange) -> str:
    return (
        f"new tires on drive {change.drive_id}? Their damping says another type of tire, but "
        "all four sit lower than calibrated, as four tires losing pressure would: check the "
        "pressures, then learn them (the vehicle page, or POST /api/vehicles/"
        f"{change.vehicle_id}/changes/{change.id}/apply) or dismiss the proposal"
    )


def _not_before(session: Session, drive: Drive, swap: VehicleChange) -> bool:
    """Whether `drive` was driven at the swap's drive or after it."""
    if swap.drive_id == drive.id:
        return True
    shown = drives_repository.get(session, swap.drive_id) if swap.drive_id else None
    if shown is None:
        return False
    return (drive.started_at or drive.created_at) >= (shown.started_at or shown.created_at)


def _held_for_swaps(
    result: AssessmentRead, swaps: Sequence[VehicleChange], order: dict[int, int] | None = None
) -> AssessmentRead:
    """A warning on a wheel a proposed swap moved, raised on the swap's drive or later, is
    the swap's doing until an engineer applies or dismisses it: the wheel is "unknown" with
    that reason, not a false alarm (a real loss as well would not fit the pattern)."""
    for swap in swaps:
        if swap.calibration_id != result.calibration_id or not swap.permutation:
            continue
        name = swap.name or "a swap"
        moved = {w for w, came_from in swap.permutation.items() if came_from != w}
        for wheel in moved & set(result.wheels):
            verdict = result.wheels[wheel]
            raised_on = verdict.warning_drive_id
            if verdict.status != WARNING:
                continue
            before = order is not None and raised_on in (order or {})
            if before and order[raised_on] < order[swap.drive_id]:  # type: ignore[index]
                continue  # raised before the swap: a warning of its own
            verdict.status = UNKNOWN
            verdict.reason = (
                f"{name} on drive {swap.drive_id}? That explains this wheel's deviation: "
                "apply the proposed swap (the vehicle page, or POST /api/vehicles/"
                f"{swap.vehicle_id}/changes/{swap.id}/apply), or dismiss it to see the warning"
            )
        if not any(v.status == WARNING for v in result.wheels.values()) and (
            result.status == WARNING
        ):
            result.status = UNKNOWN
            result.summary = (
                f"{name} on drive {swap.drive_id}? Apply or dismiss the proposed swap to "
                "judge those wheels again."
            )
    return result


def learning_read(row: VehicleLearning) -> LearningRead:
    driving_s, required_s = row.driving_s or 0.0, learning.LEARNING_REQUIRED_S
    return LearningRead(
        since_drive_id=row.drive_ids[0] if row.drive_ids else None,
        since=row.since,
        reason=row.reason,
        driving_s=driving_s,
        required_s=required_s,
        drive_ids=list(row.drive_ids or []),
        refusal=row.refusal,
        text=f"learning: {driving_s / 60:.1f} of {required_s / 60:.0f} min of driving above "
        "the calibration's minimum speed",
    )


def _from_standing(
    record: Calibration,
    vehicle: Vehicle,
    judged: judgements.JudgedDrives,
    standing: judgements.Standing,
    skipped_wheels: dict[int, list[str]],
    active: ActiveSettings,
) -> AssessmentRead:
    """The status from the stored judgement's standing."""
    usable_ids = [ref.id for ref in judged.usable]
    counted = set(usable_ids[: standing.judged]) | {ref.id for ref in judged.skipped}
    result = _against_state(
        record,
        vehicle,
        standing.state,
        judged_ids=[i for i in judged.ids if i in counted],
        usable_ids=usable_ids[: standing.judged],
        skipped={r.id: skipped_wheels.get(r.id, []) for r in judged.skipped},
        cumulative=True,
        active=active,
    )
    result.rejudging_drives = standing.behind
    if standing.behind:
        result.notes.insert(
            0,
            f"re-judging {standing.behind} drive{'s' if standing.behind != 1 else ''} under the "
            f"active calibration: this verdict is of the {standing.judged} judged so far",
        )
    return result


def reference_status(*, db: Database, vehicle_id: int) -> AssessmentRead:
    """The vehicle's status as the detector finds it run again over every track since the
    active calibration: what the stored judgement must equal (the tests', the benchmarks')."""
    with db.read_session() as session:
        record = repository.active(session, vehicle_id)
        if record is None:
            raise ValueError(f"vehicle {vehicle_id} has no calibration to judge against")
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        judged = judgements.judged_drives(session, record)
        if not judged.ids:
            raise ValueError(f"vehicle {vehicle_id}: no processed drive since the calibration")
        by_id = drives_repository.get_many(session, judged.ids)
        active = detection_settings.active(session, vehicle_id)
        result = _against(
            session, record, vehicle, [by_id[i] for i in judged.ids], cumulative=True, active=active
        )
    result.pending_drive_ids = judged.pending
    return result


def vehicle_drive_assessments(
    *,
    db: Database,
    vehicle_id: int,
    limit: int,
    offset: int = 0,
    which: drives_repository.DriveFilter | None = None,
    wake: Callable[[int], object] | None = None,
) -> tuple[dict[int, AssessmentRead], int]:
    """The done drives of a page of the vehicle's drives (oldest first, as `GET /api/drives`
    pages them, of those `which` lets through), each judged on its own, and how many drives
    it lets through. Against a calibration each comes from its stored single judgement; one
    missing (just processed, or the vehicle just recalibrated) is judged here, and `wake` asks
    a worker to store it."""
    with db.read_session() as session:
        vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
        page, total = drives_repository.list_drives(
            session, vehicle_id, limit=limit, offset=offset, which=which
        )
        done = [d for d in page if d.status == DriveStatus.done]
        record = repository.active(session, vehicle_id)
        if record is None:
            against = judgements.against_each_other(session, done)
            return {d.id: _read(against[d.id], None, [d.id]) for d in done}, total
        refs = [
            DriveRef(
                d.id, d.started_at or d.created_at, d.status, not d.warnings, d.claim_generation
            )
            for d in done
        ]
        active = detection_settings.active(session, vehicle_id)
        states, judged_now = judgements.single_states(session, record, refs, config=active.config)
        swaps = repository.proposed(session, [vehicle_id]).get(vehicle_id, [])
        swap_when = {
            s.id: when
            for s in swaps
            if s.drive_id is not None
            and (shown := drives_repository.get(session, s.drive_id)) is not None
            and (when := shown.started_at or shown.created_at) is not None
        }
    nominal = record.learned_nominal()  # once, not per drive
    verdicts = {}
    for d in done:
        alone = d.id in states
        verdicts[d.id] = _against_state(
            record,
            vehicle,
            states.get(d.id, DetectorState()),
            judged_ids=[d.id],
            usable_ids=[d.id] if alone else [],
            skipped={} if alone else {d.id: [w.wheel for w in d.wheels]},
            cumulative=False,
            nominal=nominal,
            active=active,
        )
        driven = d.started_at or d.created_at
        held = [s for s in swaps if s.id in swap_when and driven >= swap_when[s.id]]
        verdicts[d.id] = _held_for_swaps(verdicts[d.id], held)
    if judged_now and wake is not None:
        wake(vehicle_id)
    return verdicts, total


def _wheel_against_wheel(session: Session, drive: Drive) -> Judgement:
    return judgements.against_each_other(session, [drive])[drive.id]


def _against(
    session: Session,
    record: Calibration,
    vehicle: Vehicle,
    judged: Sequence[Drive],
    *,
    cumulative: bool,
    active: ActiveSettings,
    stored: dict | None = None,
    nominal: Nominal | None = None,
) -> AssessmentRead:
    """`judged` (done drives in time order, with their wheel rows) against the calibration,
    from their tracks, under the `active` detection settings."""
    usable = [d for d in judged if not d.warnings]
    if stored is None:
        stored = drives_repository.stored_results(session, [d.id for d in usable])
    nominal = nominal or record.learned_nominal()
    state = DetectorState()
    if not cumulative and len(usable) == 1:
        # A drive on its own is judged with the season the vehicle's chain had followed.
        season = judgements.seasonal_before(session, record, active.config, [usable[0].id])
        state = DetectorState(seasonal_hz=season.get(usable[0].id, 0.0))
    for d in usable:
        tracks = {w: s.wheel_track() for w, s in stored.get(d.id, {}).items()}
        driven = d.started_at or d.created_at
        state = state.after(tracks, nominal, active.config, driven_day=calendar_day(driven))
    return _against_state(
        record,
        vehicle,
        state,
        judged_ids=[d.id for d in judged],
        usable_ids=[d.id for d in usable],
        skipped={d.id: [w.wheel for w in d.wheels] for d in judged if d.warnings},
        cumulative=cumulative,
        nominal=nominal,
        active=active,
    )


def _against_state(
    record: Calibration,
    vehicle: Vehicle,
    state: DetectorState,
    *,
    judged_ids: list[int],
    usable_ids: list[int],
    skipped: dict[int, list[str]],
    cumulative: bool,
    active: ActiveSettings,
    nominal: Nominal | None = None,
) -> AssessmentRead:
    """The verdict of a detector in `state` after the drives `usable_ids` (in order; its alarms
    name them by index), with the drives `skipped` (id -> wheels) left out for their spec."""
    nominal = nominal or record.learned_nominal()
    judgement = judge_state(
        state,
        nominal,
        config=active.config,
        cumulative=cumulative,
        unjudged_wheels=[w for wheels in skipped.values() for w in wheels],
    )
    notes = []
    if record.teeth != vehicle.teeth:
        notes.append(
            f"the active calibration was learned with {record.teeth} teeth; the vehicle now "
            f"declares {vehicle.teeth}: recalibrate"
        )
    notes += [
        f"drive {drive_id} is not judged: its declared ABS spec does not fit its data"
        for drive_id in skipped
    ]
    result = _read(judgement, record, judged_ids, alarm_ids=usable_ids)
    result.detection_settings_id = active.settings_id
    result.recent_s = active.config.recent_s
    result.seasonal_hz = round(state.seasonal_hz, 3)
    if abs(state.seasonal_hz) >= 0.005:
        notes.append(
            f"the absolute test follows the common drift of all four tires, now "
            f"{state.seasonal_hz:+.2f} Hz (the season's temperature: at most "
            f"{active.config.seasonal_rate_hz_per_day:g} Hz a day, "
            f"{active.config.seasonal_cap_hz:g} Hz in all; a loss is never followed)"
        )
    result.notes = notes + result.notes
    for wheel, verdict in result.wheels.items():
        verdict.indicators = _indicators(
            wheel, judgement.wheels[wheel], nominal, usable_ids, active.config
        )
    return result


def _read(
    judgement: Judgement,
    record: Calibration | None,
    drive_ids: list[int],
    *,
    alarm_ids: Sequence[int] | None = None,
) -> AssessmentRead:
    """`alarm_ids`: the drives an alarm's index counts in (default `drive_ids`)."""
    wheels = {}
    for wheel, verdict in judgement.wheels.items():
        warning = _alarm(verdict.warning, drive_ids if alarm_ids is None else alarm_ids)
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
    wheel: str,
    verdict: WheelJudgement,
    nominal: Nominal,
    ids: Sequence[int],
    config: DetectionConfig,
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
            threshold=config.threshold,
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
            fused=config.fuse_radius,
        ),
    )
