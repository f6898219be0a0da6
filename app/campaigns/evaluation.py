"""A campaign judged against its truth: each drive's outcome per wheel, the procedures'
verdicts, the detection table and the false-warning rate.

What the product said of a drive is its own judgement against the vehicle's active
calibration (the stored single judgement, as the drive page shows it), so a campaign's test
drives do not carry warnings from one into the next: each starts as a test starts, from a
calibrated car. A vehicle with no calibration is judged wheel against wheel from the drive's
means, a verdict known only at the drive's end: its warnings count from there. Everything is
read in one session and computed from stored tracks and rows; nothing is reprocessed.
"""

from __future__ import annotations

import statistics
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from sqlalchemy.orm import Session

from app.calibrations import repository as calibrations
from app.calibrations.models import Calibration
from app.campaigns import repository
from app.campaigns.models import Campaign
from app.campaigns.schemas import (
    DetectionRow,
    DriveOutcomeRead,
    NotJudgedRead,
    OutcomesRead,
    ProcedureVerdictRead,
    WheelOutcomeRead,
)
from app.campaigns.service import as_procedure
from app.core.db import Database
from app.core.errors import found
from app.drives import repository as drives
from app.drives.models import Drive, DriveStatus
from app.drives.repository import DriveRef
from app.judgements import service as judgements
from app.judgements import settings as detection_settings
from app.markers import repository as markers
from app.pipeline.detection import WARNING, DetectionConfig, DetectorState, first_warnings_s
from app.pipeline.judgement import judge_state
from app.pipeline.nominal import Nominal
from app.pipeline.outcomes import (
    DrivingClock,
    OutcomeClass,
    ProcedureDrive,
    WheelOutcome,
    drive_outcomes,
    false_warnings_per_hour_upper,
    judge_procedure,
    loss_level,
    nominal_driving_s,
    profile_clock,
)
from app.pipeline.truth import PressureEvent, WheelTruth, wheel_truth
from app.pipeline.vehicle import WHEELS, speed_kmh
from app.vehicles import repository as vehicles
from app.vehicles.models import Vehicle

BandClock = Callable[[float, float], DrivingClock]


@dataclass(frozen=True)
class _Judged:
    drive: Drive
    outcomes: dict[str, WheelOutcome]
    band_clock: BandClock
    driving_s: float
    nominal_driving_s: float


def campaign_outcomes(*, db: Database, campaign_id: int) -> OutcomesRead:
    with db.read_session() as session:
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        loaded = _load(session, campaign)
        warned = _warnings(session, loaded.done, loaded.records)
        procedures = repository.procedures(session)
    judged, not_judged = _judge(loaded, warned), loaded.not_judged
    verdicts = []
    for row in procedures:
        verdict = judge_procedure(
            as_procedure(row),
            [
                ProcedureDrive(j.drive.id, j.outcomes, j.drive.duration_s or 0.0, j.band_clock)
                for j in judged
            ],
        )
        verdicts.append(
            ProcedureVerdictRead(
                procedure_id=row.id,
                name=row.name,
                verdict=verdict.verdict,
                reasons=verdict.reasons,
                passed_drive_ids=verdict.passed_drive_ids,
                failed_drive_ids=verdict.failed_drive_ids,
            )
        )
    classes = Counter(str(o.outcome) for j in judged for o in j.outcomes.values())
    false_warnings = classes.get(OutcomeClass.FALSE_WARNING, 0)
    nominal_hours = sum(j.nominal_driving_s for j in judged) / 3600
    return OutcomesRead(
        campaign_id=campaign.id,
        loss_threshold_pct=campaign.loss_threshold_pct,
        drives=[_drive_read(j) for j in judged],
        not_judged=not_judged,
        procedures=verdicts,
        classes={str(c): classes.get(c, 0) for c in OutcomeClass},
        detection=_detection_table(judged),
        nominal_hours=round(nominal_hours, 4),
        false_warnings=false_warnings,
        false_warnings_per_hour_upper_95=false_warnings_per_hour_upper(
            false_warnings, nominal_hours
        ),
    )


@dataclass
class _Loaded:
    """What judging a campaign's drives needs, read once."""

    campaign: Campaign
    done: list[Drive]
    not_judged: list[NotJudgedRead]
    by_vehicle: dict[int, Vehicle]
    records: dict[int, Calibration]
    truths: dict[int, dict[str, WheelTruth]]
    nominal_kpa: dict[int, dict[str, float | None]]
    band_clocks: dict[int, BandClock]


def _load(session: Session, campaign: Campaign) -> _Loaded:
    ids = repository.drive_ids(session, campaign.id)
    rows = drives.get_many(session, ids)
    not_judged = []
    done = []
    for drive_id in ids:
        drive = rows[drive_id]
        if drive.status != DriveStatus.done:
            not_judged.append(NotJudgedRead(drive_id=drive_id, reason=f"it is {drive.status}"))
        elif drive.warnings:
            reason = "the product does not judge it: its declared ABS spec does not fit its data"
            not_judged.append(NotJudgedRead(drive_id=drive_id, reason=reason))
        else:
            done.append(drive)
    vehicle_ids = sorted({d.vehicle_id for d in done})
    by_vehicle = {v.id: v for v in vehicles.get_many(session, vehicle_ids)}
    records = dict(calibrations.active_records(session, vehicle_ids))
    events: dict[int, dict[str, list[PressureEvent]]] = defaultdict(lambda: defaultdict(list))
    for marker in markers.pressure_events_of(session, [d.id for d in done]):
        events[marker.drive_id][str(marker.wheel)].append(
            PressureEvent(marker.t_s, float(marker.pressure_kpa))  # type: ignore[arg-type]
        )
    speeds = drives.one_wheel_results(session, [d.id for d in done])
    clocks = {}
    for drive in done:
        radius_m, _ = by_vehicle[drive.vehicle_id].effective_rolling_radius()
        stored = speeds.get(drive.id)
        if stored is None:
            t_s, kmh = np.zeros(0), np.zeros(0)
        else:
            t_s, kmh = stored.speed.speed_t_s, speed_kmh(stored.speed.speed_rad_s, radius_m)
        clocks[drive.id] = profile_clock(t_s, kmh)
    return _Loaded(
        campaign,
        done,
        not_judged,
        by_vehicle,
        records,
        {d.id: _truths(d, events.get(d.id, {})) for d in done},
        _nominal_kpa(session, by_vehicle, records),
        clocks,
    )


def _judge(loaded: _Loaded, warned: Mapping[int, Mapping[str, float | None]]) -> list[_Judged]:
    judged = []
    for drive in loaded.done:
        band_clock = loaded.band_clocks[drive.id]
        driving = band_clock(0.0, np.inf)
        outcomes = drive_outcomes(
            loaded.truths[drive.id],
            loaded.nominal_kpa.get(drive.vehicle_id, {}),
            warned.get(drive.id, {}),
            loss_threshold_pct=loaded.campaign.loss_threshold_pct,
            driving_s=driving,
        )
        end_s = drive.duration_s or 0.0
        judged.append(
            _Judged(
                drive,
                outcomes,
                band_clock,
                driving(0.0, end_s),
                nominal_driving_s(outcomes, driving, end_s),
            )
        )
    return judged


def _warnings(
    session: Session, done: Sequence[Drive], records: Mapping[int, Calibration]
) -> dict[int, dict[str, float | None]]:
    """When the product first warned on each wheel of each drive (seconds into it)."""
    out: dict[int, dict[str, float | None]] = {}
    by_vehicle: dict[int, list[Drive]] = defaultdict(list)
    for drive in done:
        by_vehicle[drive.vehicle_id].append(drive)
    for vehicle_id, its in by_vehicle.items():
        record = records.get(vehicle_id)
        if record is None:
            out |= _wheels_against_each_other(session, its)
            continue
        refs = [
            DriveRef(d.id, d.started_at or d.created_at, d.status, True, d.claim_generation)
            for d in its
        ]
        config = detection_settings.active(session, vehicle_id).config
        states, _ = judgements.single_states(session, record, refs, config=config)
        nominal = record.learned_nominal()
        for drive in its:
            out[drive.id] = _warning_times(states[drive.id], nominal, config)
    return out


def _warning_times(
    state: DetectorState, nominal: Nominal, config: DetectionConfig
) -> dict[str, float | None]:
    """When the verdict of a drive judged on its own first warned on each wheel."""
    verdict = judge_state(state, nominal, config=config, cumulative=False)
    return {w: v.warning.at_s if v.warning is not None else None for w, v in verdict.wheels.items()}


def _nominal_kpa(
    session: Session, by_vehicle: Mapping[int, Vehicle], records: Mapping[int, Calibration]
) -> dict[int, dict[str, float | None]]:
    """Each wheel's nominal: the vehicle's, else what its calibration drives measured."""
    out: dict[int, dict[str, float | None]] = {}
    for vehicle_id, vehicle in by_vehicle.items():
        if vehicle.nominal_pressure_kpa:
            out[vehicle_id] = {w: vehicle.nominal_pressure_kpa for w in WHEELS}
            continue
        record = records.get(vehicle_id)
        measured: dict[str, list[float]] = defaultdict(list)
        if record is not None:
            for drive in drives.get_many(session, record.drive_ids).values():
                for wheel, pair in (drive.pressures_kpa or {}).items():
                    if "before" in pair:
                        measured[wheel].append(float(pair["before"]))
        out[vehicle_id] = {
            w: statistics.fmean(measured[w]) if measured[w] else None for w in WHEELS
        }
    return out


def _truths(drive: Drive, events: Mapping[str, list[PressureEvent]]) -> dict[str, WheelTruth]:
    pressures = drive.pressures_kpa or {}
    wheels = sorted({w.wheel for w in drive.wheels} | set(events), key=WHEELS.index)
    return {
        w: wheel_truth(
            pressures.get(w, {}).get("before"), pressures.get(w, {}).get("after"), events.get(w, [])
        )
        for w in wheels
    }


def _drive_read(judged: _Judged) -> DriveOutcomeRead:
    return DriveOutcomeRead(
        drive_id=judged.drive.id,
        vehicle_id=judged.drive.vehicle_id,
        label=judged.drive.label,
        driving_s=round(judged.driving_s, 1),
        nominal_driving_s=round(judged.nominal_driving_s, 1),
        wheels={
            w: WheelOutcomeRead(
                outcome_class=o.outcome,
                true_loss_pct=o.true_loss_pct,
                loss_start_s=o.loss_start_s,
                warning_at_s=o.warning_at_s,
                detection_time_s=o.detection_time_s,
                detection_driving_s=o.detection_driving_s,
                lost_pct_when_warned=o.lost_pct_when_warned,
                lossy=o.lossy,
            )
            for w, o in judged.outcomes.items()
        },
    )


def _detection_table(judged: Sequence[_Judged]) -> list[DetectionRow]:
    """Detection rate by loss level and by how many tires of the drive lost pressure."""
    cells: dict[tuple[str, int], list[WheelOutcome]] = defaultdict(list)
    for j in judged:
        lossy = [o for o in j.outcomes.values() if o.lossy]
        for o in lossy:
            cells[(loss_level(float(o.true_loss_pct or 0.0)), len(lossy))].append(o)
    rows = []
    for (level, tires), found_ in sorted(cells.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        hits = [o for o in found_ if o.outcome is OutcomeClass.HIT]
        times = [o.detection_driving_s for o in hits if o.detection_driving_s is not None]
        rows.append(
            DetectionRow(
                loss_level=level,
                tires=tires,
                lossy_wheels=len(found_),
                hits=len(hits),
                detection_rate=round(len(hits) / len(found_), 4) if found_ else None,
                median_detection_driving_s=round(statistics.median(times), 1) if times else None,
            )
        )
    return rows


# --- the detector's operating curve --------------------------------------------------------------

# The default grid: the alarm threshold, and both tests' allowances scaled together (the
# day-to-day drift the absolute test allows, the wheel-to-wheel wander the relative one does).
CURVE_THRESHOLDS = (5.0, 7.5, 10.0, 15.0, 20.0)
CURVE_ALLOWANCE_SCALES = (0.7, 0.85, 1.0, 1.25, 1.5)


@dataclass(frozen=True)
class CurvePoint:
    threshold: float
    allowance_scale: float
    config: DetectionConfig
    current: bool
    lossy_wheels: int
    hits: int
    false_warnings: int
    nominal_hours: float
    median_detection_driving_s: float | None

    @property
    def detection_rate(self) -> float | None:
        return self.hits / self.lossy_wheels if self.lossy_wheels else None

    @property
    def false_warnings_per_hour(self) -> float | None:
        return self.false_warnings / self.nominal_hours if self.nominal_hours > 0 else None


def grid(
    base: DetectionConfig,
    thresholds: Sequence[float] = CURVE_THRESHOLDS,
    allowance_scales: Sequence[float] = CURVE_ALLOWANCE_SCALES,
) -> list[tuple[float, float, DetectionConfig]]:
    """Thresholds and allowance scales around `base` (its threshold is replaced; its
    allowances scaled)."""
    return [
        (
            threshold,
            scale,
            replace(
                base,
                threshold=threshold,
                common_drift_hz=base.common_drift_hz * scale,
                wheel_drift_hz=base.wheel_drift_hz * scale,
            ),
        )
        for scale in allowance_scales
        for threshold in thresholds
    ]


def operating_curve(
    *,
    db: Database,
    campaign_id: int,
    settings: Sequence[tuple[float, float, DetectionConfig]] | None = None,
) -> tuple[list[CurvePoint], list[tuple[str, float]]]:
    """The campaign judged again under each of `settings` (the default grid around the fleet's
    settings), from the stored tracks only: per setting, the detection rate, the median
    detection time (driving) and the false warnings per hour of nominal driving. And the
    procedures' time limits. `current` marks the fleet's settings."""
    with db.read_session() as session:
        fleet = detection_settings.fleet_default(session).config
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        loaded = _load(session, campaign)
        calibrated = [d for d in loaded.done if d.vehicle_id in loaded.records]
        tracks = drives.stored_results(session, [d.id for d in calibrated])
        limits = [(p.name, p.time_limit_s) for p in repository.procedures(session)]
        uncalibrated = _wheels_against_each_other(
            session, [d for d in loaded.done if d.vehicle_id not in loaded.records]
        )
    settings = list(settings or grid(fleet))
    # What each drive's tracks are, once; and the verdicts that do not depend on the settings.
    drive_tracks = {
        d.id: {w: s.wheel_track() for w, s in tracks.get(d.id, {}).items()} for d in calibrated
    }
    nominals = {vid: record.learned_nominal() for vid, record in loaded.records.items()}
    # Each drive's warnings under every setting at once: its settings-free evidence is
    # worked out once (pipeline.detection.first_warnings_s).
    configs = [config for _, _, config in settings]
    per_drive = {
        d.id: first_warnings_s(drive_tracks[d.id], nominals[d.vehicle_id], configs)
        for d in calibrated
    }
    points = []
    for k, (threshold, scale, config) in enumerate(settings):
        warned: dict[int, dict[str, float | None]] = dict(uncalibrated)
        warned |= {drive_id: times[k] for drive_id, times in per_drive.items()}
        judged = _judge(loaded, warned)
        outcomes = [o for j in judged for o in j.outcomes.values()]
        scored = [o for o in outcomes if o.lossy]
        hits = [o for o in scored if o.outcome is OutcomeClass.HIT]
        times = [o.detection_driving_s for o in hits if o.detection_driving_s is not None]
        points.append(
            CurvePoint(
                threshold=threshold,
                allowance_scale=scale,
                config=config,
                current=config.key == fleet.key,
                lossy_wheels=len(scored),
                hits=len(hits),
                false_warnings=sum(o.outcome is OutcomeClass.FALSE_WARNING for o in outcomes),
                nominal_hours=sum(j.nominal_driving_s for j in judged) / 3600,
                median_detection_driving_s=statistics.median(times) if times else None,
            )
        )
    return points, limits


def _wheels_against_each_other(
    session: Session, done: Sequence[Drive]
) -> dict[int, dict[str, float | None]]:
    """When each wheel of these drives (of vehicles without a calibration) first stood out
    against the others, seconds into its drive."""
    verdicts = judgements.against_each_other(session, done)
    return {
        drive_id: {
            w: None if v.status != WARNING or v.warning is None else v.warning.at_s
            for w, v in verdict.wheels.items()
        }
        for drive_id, verdict in verdicts.items()
    }
