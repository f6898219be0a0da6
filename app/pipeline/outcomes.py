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
reading after; warned, it is a hit with no detection time (its start is not known).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy import stats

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
        start = truth.loss_start_s() if lossy[wheel] else None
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
                    and ((s := truths[other].loss_start_s()) is None or at >= s)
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
        )
    return outcomes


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
    return float(stats.chi2.ppf(level, 2 * (false_warnings + 1)) / 2 / nominal_hours)
