"""Was the product right? Each wheel of a drive classed against its truth (`truth.py`).

The rules, per wheel (they are the README's "Outcome rules"):

* A wheel is **lossy** when its true loss reaches `loss_threshold_pct` (a campaign setting,
  10 % by default) at some moment of the drive; below that it counts as nominal, so a warning
  on it is a false warning.
* **hit**: a lossy wheel warned at or after its loss started. The detection time runs from the
  loss's start to the warning, in seconds of the log and in seconds of driving.
* **false warning**: a nominal wheel warned, or a lossy wheel warned *before* its loss started
  (a warning already on when the drive began, carried from an earlier one, is at 0 s). An early
  warning is not an early hit: the loss did not exist yet.
* **wrong wheel**: a lossy wheel was not warned, but a nominal wheel of the same drive was, at
  or after that loss's start; both wheels are classed so, and neither counts as a false
  warning of nominal driving nor as a hit.
* **miss**: a lossy wheel was not warned, and no other wheel was in its place.
* **correct silence**: a nominal wheel, not warned.
* **no truth**: nothing was measured or noted for the wheel.

A loss at an unknown time (readings before and after, no event) is lossy or nominal by its
reading after; warned, it is a hit with no detection time (its start is not known). A tire
already low when the drive began lost its air while parked: its loss starts at 0 s.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike

from app.pipeline import _validation as check
from app.pipeline.truth import TruthKind, WheelTruth, loss_pct

DEFAULT_LOSS_THRESHOLD_PCT = 10.0


class OutcomeClass(StrEnum):
    HIT = "hit"
    MISS = "miss"
    FALSE_WARNING = "false_warning"
    CORRECT_SILENCE = "correct_silence"
    WRONG_WHEEL = "wrong_wheel"
    NO_TRUTH = "no_truth"


@dataclass(frozen=True)
class WheelOutcome:
    outcome: OutcomeClass
    true_loss_pct: float | None  # the largest of the drive
    loss_start_s: float | None  # None: no loss, or its start is not known
    warning_at_s: float | None  # seconds into the drive; 0 for a warning carried in
    detection_time_s: float | None  # seconds of the log from the loss's start to the warning
    detection_driving_s: float | None  # the same, counting only seconds of driving
    lost_pct_when_warned: float | None
    lossy: bool = False  # its true loss reached the threshold (a tire the detector must find)


# Seconds of driving between two times of the drive (the speed above the minimum).
DrivingClock = Callable[[float, float], float]


def _log_clock(start_s: float, end_s: float) -> float:
    return max(0.0, end_s - start_s)


def drive_outcomes(
    truths: Mapping[str, WheelTruth],
    nominal_kpa: Mapping[str, float | None],
    warning_at_s: Mapping[str, float | None],
    *,
    loss_threshold_pct: float = DEFAULT_LOSS_THRESHOLD_PCT,
    driving_s: DrivingClock = _log_clock,
) -> dict[str, WheelOutcome]:
    """Each wheel of `truths` classed. `nominal_kpa` per wheel (None: its "before" stands in
    for it); `warning_at_s` when the product first warned on the wheel during this drive
    (absent or None: it did not)."""
    if not 0 < loss_threshold_pct < 100:
        raise ValueError(f"loss_threshold_pct must be in (0, 100), got {loss_threshold_pct}")
    lossy: dict[str, bool] = {}
    largest: dict[str, float | None] = {}
    reference: dict[str, float | None] = {}
    for wheel, truth in truths.items():
        reference[wheel] = nominal_kpa.get(wheel) or truth.before_kpa
        lowest = truth.lowest_kpa()
        if truth.kind is TruthKind.NONE or lowest is None or reference[wheel] is None:
            largest[wheel] = None
            continue
        largest[wheel] = max(0.0, float(loss_pct(lowest, reference[wheel])))  # type: ignore[arg-type]
        lossy[wheel] = largest[wheel] >= loss_threshold_pct  # type: ignore[operator]

    def warned_in_place_of(wheel: str, start_s: float | None) -> bool:
        for other, is_lossy in lossy.items():
            at = warning_at_s.get(other)
            if (
                other != wheel
                and not is_lossy
                and at is not None
                and (start_s is None or at >= start_s)
            ):
                return True
        return False

    outcomes: dict[str, WheelOutcome] = {}
    for wheel, truth in truths.items():
        at = warning_at_s.get(wheel)
        if wheel not in lossy:
            outcomes[wheel] = WheelOutcome(OutcomeClass.NO_TRUTH, None, None, at, None, None, None)
            continue
        start = _loss_start_s(truth) if lossy[wheel] else None
        detection = detection_driving = lost_when = None
        if at is not None and truth.kind is TruthKind.KNOWN:
            lost_when = float(loss_pct(truth.pressure_kpa(at), reference[wheel]))  # type: ignore[arg-type]
            lost_when = None if np.isnan(lost_when) else round(max(0.0, lost_when), 2)
        if lossy[wheel]:
            if at is None:
                # A lossy wheel nobody warned: was another warned in its place?
                outcome = (
                    OutcomeClass.WRONG_WHEEL
                    if warned_in_place_of(wheel, start)
                    else OutcomeClass.MISS
                )
            elif start is not None and at < start:
                outcome = OutcomeClass.FALSE_WARNING
            else:
                outcome = OutcomeClass.HIT
                if start is not None:
                    detection = round(at - start, 3)
                    detection_driving = round(driving_s(start, at), 3)
        elif at is None:
            outcome = OutcomeClass.CORRECT_SILENCE
        else:
            outcome = (
                OutcomeClass.WRONG_WHEEL
                if any(
                    lossy.get(other)
                    and warning_at_s.get(other) is None
                    and ((s := _loss_start_s(truths[other])) is None or at >= s)
                    for other in truths
                    if other != wheel
                )
                else OutcomeClass.FALSE_WARNING
            )
        outcomes[wheel] = WheelOutcome(
            outcome,
            None if largest[wheel] is None else round(largest[wheel], 2),  # type: ignore[arg-type]
            start,
            at,
            detection,
            detection_driving,
            lost_when,
            lossy[wheel],
        )
    return outcomes


def nominal_driving_s(
    outcomes: Mapping[str, WheelOutcome], driving_s: DrivingClock, end_s: float
) -> float:
    """The driving of a drive in which every tire was nominal, the time false warnings are
    counted against: all of it without a loss, up to the first loss's start with one; none
    with a loss of unknown start, or without any truth."""
    with_truth = [o for o in outcomes.values() if o.outcome is not OutcomeClass.NO_TRUTH]
    if not with_truth:
        return 0.0
    starts = [o.loss_start_s for o in with_truth if o.lossy]
    if any(start is None for start in starts):
        return 0.0
    return driving_s(0.0, min((float(s) for s in starts if s is not None), default=end_s))


def _loss_start_s(truth: WheelTruth) -> float | None:
    """When a lossy wheel's loss began: where its pressure starts to fall; for a tire low
    from the start (it lost its air while parked), the drive's start; for one first noted
    low by an event with no reading before, that event; None at an unknown time."""
    if truth.kind is not TruthKind.KNOWN:
        return None
    start = truth.loss_start_s()
    if start is not None:
        return start
    if truth.before_kpa is not None or not truth.events:
        return 0.0
    return truth.events[0].t_s


def false_warnings_per_hour_upper(
    false_warnings: int, nominal_hours: float, *, level: float = 0.95
) -> float | None:
    """The one-sided upper confidence bound on a Poisson rate of false warnings: with none in
    3 h, 1.0 per hour at 95 % (-ln 0.05 / 3), not "0". None without nominal driving."""
    if false_warnings < 0:
        raise ValueError(f"false_warnings must be >= 0, got {false_warnings}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if nominal_hours <= 0:
        return None
    from scipy import stats  # here: scipy.stats costs every web process ~0.4 s to import

    return float(stats.chi2.ppf(level, 2 * (false_warnings + 1)) / 2 / nominal_hours)


def profile_clock(t_s: ArrayLike, speed_kmh: ArrayLike) -> Callable[[float, float], DrivingClock]:
    """Clocks of the seconds driven within a speed band, from a speed profile sampled at a
    fixed rate over the valid driving only (a stop, or a stretch below the pipeline's minimum
    speed, is a gap in it and so counts for nothing). `band(lo, hi)(t0, t1)`: the seconds of
    [t0, t1) spent between lo and hi km/h."""
    t = check.as_float_1d(t_s, "t_s", min_length=0)
    speed = check.as_float_1d(speed_kmh, "speed_kmh", min_length=0)
    if t.size != speed.size:
        raise ValueError(f"t_s and speed_kmh differ in length ({t.size} and {speed.size})")
    if t.size > 1 and not (np.diff(t) > 0).all():
        raise ValueError("t_s must increase")
    # The sampling step: the most common one (the gaps are longer).
    step_s = float(np.median(np.diff(t))) if t.size > 1 else 0.0

    def band(low_kmh: float, high_kmh: float) -> DrivingClock:
        inside = (speed >= low_kmh) & (speed <= high_kmh)
        seconds = np.concatenate([[0.0], np.cumsum(inside) * step_s])

        def clock(start_s: float, end_s: float) -> float:
            first, last = np.searchsorted(t, [start_s, end_s])
            return max(0.0, float(seconds[last] - seconds[first]))

        return clock

    return band


# --- the regulations' procedures --------------------------------------------------------------


@dataclass(frozen=True)
class Procedure:
    """A test procedure as data: `tires_min`..`tires_max` tires at least `loss_pct` below
    their nominal must each be warned within `time_limit_s` of driving between
    `speed_min_kmh` and `speed_max_kmh`, counted from the loss's start."""

    name: str
    loss_pct: float
    tires_min: int
    tires_max: int
    time_limit_s: float
    speed_min_kmh: float
    speed_max_kmh: float

    @property
    def tires_text(self) -> str:
        """ "1", or "1-4": how many tires it tests."""
        if self.tires_min == self.tires_max:
            return str(self.tires_min)
        return f"{self.tires_min}-{self.tires_max}"

    def __post_init__(self) -> None:
        if not 0 < self.loss_pct < 100:
            raise ValueError(f"loss_pct must be in (0, 100), got {self.loss_pct}")
        if not 1 <= self.tires_min <= self.tires_max <= 4:
            raise ValueError(
                f"tires_min and tires_max must satisfy 1 <= min <= max <= 4, got "
                f"{self.tires_min} and {self.tires_max}"
            )
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s}")
        if not 0 <= self.speed_min_kmh < self.speed_max_kmh:
            raise ValueError(
                f"speed_min_kmh must be >= 0 and below speed_max_kmh, got "
                f"{self.speed_min_kmh} and {self.speed_max_kmh}"
            )


@dataclass(frozen=True)
class ProcedureDrive:
    """What a procedure reads of one drive: its outcomes, its end, and a clock of the seconds
    driven within a speed band (km/h) between two times."""

    drive_id: int
    outcomes: Mapping[str, WheelOutcome]
    end_s: float
    band_clock: Callable[[float, float], DrivingClock]


@dataclass(frozen=True)
class ProcedureVerdict:
    name: str
    verdict: str  # "pass" | "fail" | "not_applicable"
    reasons: list[str]
    passed_drive_ids: list[int]
    failed_drive_ids: list[int]


def judge_procedure(procedure: Procedure, drives: Sequence[ProcedureDrive]) -> ProcedureVerdict:
    """Pass when at least one drive the procedure applies to passed and none failed; fail
    when one failed; not applicable otherwise. A drive applies when all its wheels have a
    truth and `tires_min`..`tires_max` of them lost at least `loss_pct` at a known time. A
    tested wheel not warned is a failure only after `time_limit_s` of driving in the band;
    with less, the drive is not judged (too short), and neither is a wheel warned before
    its loss began (that shows no detection)."""
    band = (procedure.speed_min_kmh, procedure.speed_max_kmh)
    limit_min = procedure.time_limit_s / 60
    band_text = f"{band[0]:g}-{band[1]:g} km/h"
    failures: list[str] = []
    notes: list[str] = []
    passed: list[int] = []
    failed: list[int] = []
    without_truth = other_losses = 0
    for drive in drives:
        outcomes = drive.outcomes
        if any(o.outcome is OutcomeClass.NO_TRUTH for o in outcomes.values()):
            without_truth += 1  # a wheel of unknown truth may hide a loss
            continue
        tested = {
            w: o
            for w, o in outcomes.items()
            if o.true_loss_pct is not None and o.true_loss_pct >= procedure.loss_pct
        }
        untimed = sorted(w for w, o in tested.items() if o.loss_start_s is None)
        if not procedure.tires_min <= len(tested) <= procedure.tires_max:
            other_losses += 1
            continue
        if untimed:
            notes.append(f"drive {drive.drive_id}: not judged, no time for the loss of {untimed}")
            continue
        clock = drive.band_clock(*band)
        drive_failures: list[str] = []
        short = False
        for wheel, outcome in sorted(tested.items()):
            start = float(outcome.loss_start_s)  # type: ignore[arg-type]
            if outcome.outcome is OutcomeClass.HIT:
                in_band = clock(start, float(outcome.warning_at_s))  # type: ignore[arg-type]
                if in_band > procedure.time_limit_s:
                    drive_failures.append(
                        f"drive {drive.drive_id}: {wheel} warned after {in_band / 60:.1f} min "
                        f"at {band_text} (limit {limit_min:g} min)"
                    )
                continue
            if outcome.outcome is OutcomeClass.FALSE_WARNING:
                notes.append(
                    f"drive {drive.drive_id}: not judged, {wheel} was warned before its loss"
                )
                short = True
                continue
            available = clock(start, drive.end_s)
            if available >= procedure.time_limit_s:
                how = (
                    "another wheel was warned instead"
                    if (outcome.outcome is OutcomeClass.WRONG_WHEEL)
                    else "not warned"
                )
                drive_failures.append(
                    f"drive {drive.drive_id}: {wheel} {how} within {limit_min:g} min at {band_text}"
                )
            else:
                notes.append(
                    f"drive {drive.drive_id}: not judged, {available / 60:.1f} min at "
                    f"{band_text} after {wheel}'s loss (the limit is {limit_min:g} min)"
                )
                short = True
        if drive_failures:
            failures += drive_failures
            failed.append(drive.drive_id)
        elif not short:
            passed.append(drive.drive_id)
    if failed:
        verdict = "fail"
    elif passed:
        verdict = "pass"
    else:
        verdict = "not_applicable"
    summary = f"{len(passed)} drive(s) passed, {len(failed)} failed"
    if other_losses:
        notes.append(
            f"{other_losses} drive(s) are not its test: not {procedure.tires_text} tire(s) "
            f"{procedure.loss_pct:g} % or more below nominal"
        )
    if without_truth:
        notes.append(f"{without_truth} drive(s) left out: a tire with no truth may hide a loss")
    return ProcedureVerdict(procedure.name, verdict, [summary, *failures, *notes], passed, failed)


# --- the campaign's tables ---------------------------------------------------------------------

LOSS_LEVELS_PCT = (10.0, 15.0, 20.0, 25.0, 30.0)


def loss_level(loss_pct_: float) -> str:
    """The detection table's row of a loss: "10-15 %", ..., "30 % and more"."""
    edges = LOSS_LEVELS_PCT
    for low, high in itertools.pairwise(edges):
        if low <= loss_pct_ < high:
            return f"{low:g}-{high:g} %"
    if loss_pct_ >= edges[-1]:
        return f"{edges[-1]:g} % and more"
    return f"below {edges[0]:g} %"
