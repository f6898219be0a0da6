"""The product's verdict on a drive or a vehicle: per wheel a status and the reason for it, and
one sentence for the whole, on either of two bases.

* **Against a calibration** (`judge_against_nominal`): the detector of `app.pipeline.detection`
  on the drives since the calibration, with its alarms and evidence turned into words.
* **Against the other wheels** (`judge_wheels_against_each_other`): a vehicle without a
  calibration has no nominal, so each wheel's mean resonance on one drive is compared with the
  median of the others, over the whole drive and over each stretch of its recent driving
  (`recent_relative_lows`). That finds one soft tire, never an equal loss on all four.

Every threshold and every message of the verdict is written here once; the API serves the
result and the pages only display it.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from app.pipeline.detection import (
    OK,
    UNCALIBRATED,
    UNKNOWN,
    WARNING,
    Alarm,
    DetectionConfig,
    DetectorState,
    Status,
    WheelVerdict,
)
from app.pipeline.nominal import Nominal
from app.pipeline.tracks import DriveTracks
from app.pipeline.vehicle import WHEELS

# Without a calibration a wheel this far below the median of the other wheels' mean resonance
# stands out: about 15 % of pressure at -0.1 Hz / %, well beyond the 0.3-0.5 Hz that tires of
# one set differ by at equal pressure (Table 5.3 and the demo's scatter).
RELATIVE_LOW_HZ = 1.5
# The same test over the last this-many seconds of estimates, at each estimate: a leak that
# begins during a drive shows there about a minute late, where the drive's mean (or its mean
# so far) shows it only once the loss is twice as deep. 120 s is steady enough: on the
# simulated fleet's nominal drives (bench/window_noise.py, docs/window-noise.md) a wheel's
# 120-s mean sat at most 0.78 Hz below the others' median, 0.5 Hz of it its tire's own offset
# (0.93 Hz over 60 s), so the 1.5 Hz test keeps 0.7 Hz in hand; a 40 % leak over 20 min is
# seen at 14-16 % lost, against 28 % by the mean so far.
RECENT_RELATIVE_S = 120.0
# A stretch counts with at least this many estimates on the wheel (2 s apart while driving: half
# of 120 s), so a few estimates between stops never make a noisy mean.
RECENT_MIN_ESTIMATES = 30

SPEC_REASON = "not judged: the declared ABS spec does not fit this drive (see its warnings)"
NO_CALIBRATION = "no calibration yet: calibrate the vehicle from drives at nominal pressure"
RELATIVE_RULE = (
    "Until then a tire only stands out against the other wheels of the same drive: more than "
    f"{RELATIVE_LOW_HZ:g} Hz below their median, over the drive or over any "
    f"{RECENT_RELATIVE_S / 60:g} minutes of its driving. A loss in all four tires cannot show "
    "this way."
)


class Basis(StrEnum):
    """What a verdict judged against."""

    CALIBRATION = "calibration"  # the vehicle's active calibration record
    OTHER_WHEELS = "other_wheels"  # no calibration: each wheel against the others of its drive


@dataclass(frozen=True)
class WheelJudgement:
    """One wheel's verdict.

    `deviation_hz` is from the calibrated nominal over the recent driving (basis calibration),
    or from the median of the other wheels' means (basis other_wheels); `warning` when and on
    which drive (an index into the judged drives) a warning started; `evidence` the detector's
    tests behind a verdict against a calibration.
    """

    status: Status
    reason: str | None
    deviation_hz: float | None = None
    deviation_std_hz: float | None = None
    warning: Alarm | None = None
    evidence: WheelVerdict | None = None


@dataclass(frozen=True)
class Judgement:
    """A drive's or a vehicle's verdict: overall status, basis, one sentence, notes, wheels."""

    status: Status
    basis: Basis
    summary: str
    wheels: dict[str, WheelJudgement]
    notes: list[str] = field(default_factory=list)
    driving_s: float = 0.0
    common_mode_hz: float | None = None

    @property
    def low_wheels(self) -> list[str]:
        return [w for w, v in self.wheels.items() if v.status == WARNING]


def judge_against_nominal(
    drives: Sequence[DriveTracks],
    nominal: Nominal,
    *,
    config: DetectionConfig,
    cumulative: bool = False,
    unjudged_wheels: Sequence[str] = (),
) -> Judgement:
    """The detector's verdict on `drives` (in time order, judged as one cumulative drive).

    Parameters
    ----------
    drives : sequence of dict wheel -> WheelTrack
        The drives to judge; empty when none can be (then every wheel is "unknown").
    nominal : Nominal
        The calibration's learned values.
    config : DetectionConfig
    cumulative : bool
        Whether the drives are a vehicle's since its calibration (the summary says so).
    unjudged_wheels : sequence of str
        Wheels of drives left out because their declared ABS spec does not fit: "unknown" with
        that reason, where no judged drive has the wheel.
    """
    state = DetectorState()
    for drive in drives:
        state = state.after(drive, nominal, config)
    return judge_state(
        state, nominal, config=config, cumulative=cumulative, unjudged_wheels=unjudged_wheels
    )


def judge_state(
    state: DetectorState,
    nominal: Nominal,
    *,
    config: DetectionConfig,
    cumulative: bool = False,
    unjudged_wheels: Sequence[str] = (),
) -> Judgement:
    """The verdict of a detector that has judged `state.drives` drives (a stored state, or the
    fold of `judge_against_nominal`): the same words whichever way the state was reached."""
    result = state.assessment(nominal, config)
    wheels = {w: _against_nominal(w, v, nominal, config) for w, v in result.wheels.items()}
    for wheel in unjudged_wheels:
        wheels.setdefault(wheel, WheelJudgement(UNKNOWN, SPEC_REASON))
    status = result.status if state.drives else UNKNOWN
    wheels = _in_wheel_order(wheels)
    return Judgement(
        status=status,
        basis=Basis.CALIBRATION,
        summary=_summary(status, wheels, cumulative=cumulative),
        wheels=wheels,
        driving_s=result.driving_s,
        common_mode_hz=result.common_mode_hz,
    )


def judge_wheels_against_each_other(
    resonance_hz_means: Mapping[str, float | None],
    *,
    spec_fits: bool = True,
    recent_low_at_s: Mapping[str, float | None] | None = None,
) -> Judgement:
    """A drive without a calibration to judge by: each wheel's mean resonance against the
    median of the other wheels' (`RELATIVE_LOW_HZ`), over the drive and, where
    `recent_low_at_s` says so, over a stretch of it.

    Parameters
    ----------
    resonance_hz_means : dict wheel -> float or None
        Each processed wheel's mean resonance over the drive (None: no estimates).
    spec_fits : bool
        False when the declared ABS spec does not fit the drive: its numbers are not a tire's,
        so nothing is judged.
    recent_low_at_s : dict wheel -> float or None, optional
        `recent_relative_lows` of the drive's tracks: when a wheel first sat too low over
        `RECENT_RELATIVE_S` of driving (None, or absent: never). Such a wheel warns from then,
        whatever its mean over the drive.

    Examples
    --------
    >>> j = judge_wheels_against_each_other({"FL": 45.0, "FR": 45.2, "RL": 44.9, "RR": 43.1})
    >>> j.status.value, j.low_wheels, j.wheels["RR"].deviation_hz
    ('warning', ['RR'], -1.9)
    >>> j = judge_wheels_against_each_other({"FL": 45.0, "FR": 45.2, "RL": 44.9, "RR": 44.0},
    ...                                     recent_low_at_s={"RR": 480.0})
    >>> j.low_wheels, j.wheels["RR"].warning.at_s
    (['RR'], 480.0)
    """
    notes = [RELATIVE_RULE]
    present = _in_wheel_order(dict(resonance_hz_means))
    recent = recent_low_at_s or {}
    if not spec_fits:
        wheels = {w: WheelJudgement(UNKNOWN, SPEC_REASON) for w in present}
        summary = "Not judged: the declared ABS spec does not fit this drive."
        return Judgement(UNKNOWN, Basis.OTHER_WHEELS, summary, wheels, notes)
    wheels = {}
    for wheel, mean_hz in present.items():
        others = [m for o, m in present.items() if o != wheel and m is not None]
        if mean_hz is None or not others:
            why = "no resonance estimates on this wheel" if mean_hz is None else None
            wheels[wheel] = WheelJudgement(UNKNOWN, why or "no other wheel to compare with")
            continue
        below_hz = float(np.median(others)) - mean_hz
        recent_at_s = recent.get(wheel)
        low = below_hz > RELATIVE_LOW_HZ or recent_at_s is not None
        reason = (
            f"{abs(below_hz):.2f} Hz {'below' if below_hz > 0 else 'above'} the median of the "
            "other wheels"
        )
        if below_hz > RELATIVE_LOW_HZ:
            reason += ": probably lower pressure"
        elif recent_at_s is not None:
            reason += (
                f" over the drive, and more than {RELATIVE_LOW_HZ:g} Hz below them over "
                f"{RECENT_RELATIVE_S:.0f} s of driving by {recent_at_s:.0f} s: probably losing "
                "pressure"
            )
        # To 1e-6 Hz: the pages show it to 0.01 Hz, as they did when they computed it.
        deviation_hz = round(-below_hz, 6)
        alarm = (
            None
            if recent_at_s is None
            else Alarm(drive_index=0, at_s=float(recent_at_s), cumulative_s=float(recent_at_s))
        )
        wheels[wheel] = WheelJudgement(
            WARNING if low else OK, reason, deviation_hz=deviation_hz, warning=alarm
        )
    judged = [v for v in wheels.values() if v.status != UNKNOWN]
    lows = [w for w, v in wheels.items() if v.status == WARNING]
    if len(judged) < 2:
        status = UNKNOWN
        summary = (
            "Too few resonance estimates to compare the wheels: the drive was too slow or too "
            "short."
        )
    elif lows:
        status = WARNING
        summary = (
            f"{', '.join(lows)} {'sits' if len(lows) == 1 else 'sit'} more than "
            f"{RELATIVE_LOW_HZ:g} Hz below the other wheels: probably lower pressure."
        )
    else:
        status = OK
        summary = (
            f"No wheel sits more than {RELATIVE_LOW_HZ:g} Hz below the others (an equal loss on "
            "all four would not show)."
        )
    return Judgement(status, Basis.OTHER_WHEELS, summary, wheels, notes)


def recent_relative_lows(
    tracks_hz: Mapping[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, float | None]:
    """Per wheel, the first moment its mean resonance over the last `RECENT_RELATIVE_S` of
    estimates sat more than `RELATIVE_LOW_HZ` below the median of the other wheels' means over
    the same span (None: never); see `recent_relative_deviation`.

    The worker computes it once per drive, from all its wheels' tracks, and stores it beside
    each wheel's mean: the verdicts that read it never read a track.

    Examples
    --------
    >>> t = np.arange(0.0, 600.0, 2.0)
    >>> tracks = {w: (t, np.full(t.size, 45.0)) for w in ("FL", "FR", "RL")}
    >>> tracks["RR"] = (t, 45.0 - 4.0 * t / 600.0)  # 4 Hz lost over 10 min
    >>> lows = recent_relative_lows(tracks)
    >>> lows["FL"], lows["RR"]
    (None, 286.0)
    """
    grid_s, deviation_hz = recent_relative_deviation(tracks_hz)
    lows: dict[str, float | None] = dict.fromkeys(tracks_hz)
    for wheel, deviation in deviation_hz.items():
        with np.errstate(invalid="ignore"):
            at = np.flatnonzero(deviation < -RELATIVE_LOW_HZ)
        lows[wheel] = float(grid_s[at[0]]) if at.size else None
    return lows


def recent_relative_deviation(
    tracks_hz: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    span_s: float = RECENT_RELATIVE_S,
    min_estimates: int = RECENT_MIN_ESTIMATES,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """At each estimate time of the drive, each wheel's mean resonance over the last `span_s`
    of its estimates minus the median of the other wheels' means over the same span, Hz (nan
    where the wheel, or every other wheel, has fewer than `min_estimates` estimates in it).

    Parameters
    ----------
    tracks_hz : dict wheel -> (t_s, resonance_hz)
        Each wheel's resonance track (window centres in s, Hz), 1-D arrays of one size.
    span_s, min_estimates : float, int
        The verdict's are `RECENT_RELATIVE_S` and `RECENT_MIN_ESTIMATES`; inf and 1 give each
        wheel's mean so far; others are for measuring what they trade (bench/window_noise.py).

    Returns
    -------
    grid_s : ndarray
        Every wheel's estimate times, sorted, once each.
    deviation_hz : dict wheel -> ndarray
        On `grid_s`, for each wheel with estimates, when there are two or more such wheels.
    """
    if not span_s > 0:  # inf is allowed: the mean so far (`time_relative_warnings`)
        raise ValueError(f"span_s must be > 0, got {span_s}")
    present = {}
    for wheel, (t_s, f_hz) in tracks_hz.items():
        t_s, f_hz = np.asarray(t_s, dtype=float), np.asarray(f_hz, dtype=float)
        if t_s.shape != f_hz.shape or t_s.ndim != 1:
            raise ValueError(f"tracks_hz[{wheel!r}]: t_s and resonance_hz must be 1-D, one size")
        if t_s.size:
            order = np.argsort(t_s, kind="stable")
            present[wheel] = (t_s[order], f_hz[order])
    if len(present) < 2:
        return np.zeros(0), {}
    grid_s = np.unique(np.concatenate([t for t, _ in present.values()]))
    recent = {}  # wheel -> its mean over the span ending at each grid time (nan: too few)
    for wheel, (t_s, f_hz) in present.items():
        sums = np.concatenate([[0.0], np.cumsum(f_hz)])
        hi = np.searchsorted(t_s, grid_s, side="right")
        lo = np.searchsorted(t_s, grid_s - span_s, side="right")
        counts = hi - lo
        with np.errstate(invalid="ignore", divide="ignore"):
            recent[wheel] = np.where(
                counts >= min_estimates, (sums[hi] - sums[lo]) / counts, np.nan
            )
    deviation_hz = {}
    for wheel in present:
        others = np.array([m for o, m in recent.items() if o != wheel])
        with warnings.catch_warnings():
            # A time where no other wheel has a full span is all-nan: nothing to compare with.
            warnings.simplefilter("ignore", RuntimeWarning)
            median_hz = np.nanmedian(others, axis=0)
        deviation_hz[wheel] = recent[wheel] - median_hz
    return grid_s, deviation_hz


def time_relative_warnings(
    judgement: Judgement, tracks_hz: Mapping[str, tuple[np.ndarray, np.ndarray]]
) -> Judgement:
    """`judgement` (against the other wheels) with a time for each warning: the first moment
    the wheel's mean resonance so far sat more than `RELATIVE_LOW_HZ` below the median of the
    other wheels' means so far, as a display in the car showing the drive's verdict as it goes
    would have warned.

    Parameters
    ----------
    judgement : Judgement
        From `judge_wheels_against_each_other` on the same drive's means.
    tracks_hz : dict wheel -> (t_s, resonance_hz)
        Each wheel's resonance track (window centres in s, Hz), as its mean was taken from.

    The means so far equal the drive's means at the drive's last estimate, where the drive's
    verdict was taken, so every warning of the drive's mean gets a time at or before it. A
    warning already timed by a recent stretch (`recent_relative_lows`) keeps the earlier time.

    Examples
    --------
    >>> t = np.arange(0.0, 100.0, 10.0)
    >>> tracks = {w: (t, np.full(10, 45.0)) for w in ("FL", "FR", "RL")}
    >>> tracks["RR"] = (t, np.where(t < 50, 45.0, 40.0))  # a puncture at 50 s
    >>> j = judge_wheels_against_each_other({w: float(f.mean()) for w, (_, f) in tracks.items()})
    >>> time_relative_warnings(j, tracks).wheels["RR"].warning.at_s
    70.0
    """
    if judgement.basis != Basis.OTHER_WHEELS or not judgement.low_wheels:
        return judgement
    # The mean so far is the mean over an unbounded span, from its first estimate on.
    grid_s, deviation_hz = recent_relative_deviation(
        {w: tracks_hz[w] for w in judgement.wheels if w in tracks_hz},
        span_s=np.inf,
        min_estimates=1,
    )
    wheels = dict(judgement.wheels)
    for wheel in judgement.low_wheels:
        if wheel not in deviation_hz:
            continue
        with np.errstate(invalid="ignore"):
            at = np.flatnonzero(deviation_hz[wheel] < -RELATIVE_LOW_HZ)
        earlier = wheels[wheel].warning  # from a recent stretch (`recent_relative_lows`)
        if at.size and (earlier is None or float(grid_s[at[0]]) < earlier.at_s):
            at_s = float(grid_s[at[0]])
            wheels[wheel] = replace(
                wheels[wheel], warning=Alarm(drive_index=0, at_s=at_s, cumulative_s=at_s)
            )
    return replace(judgement, wheels=wheels)


def nothing_to_judge(*, calibrated: bool, why: str) -> Judgement:
    """A vehicle with no drive its verdict could come from (yet)."""
    basis = Basis.CALIBRATION if calibrated else Basis.OTHER_WHEELS
    notes = [why] if calibrated else [NO_CALIBRATION, why]
    status = UNKNOWN if calibrated else UNCALIBRATED
    summary = (
        "No processed drive since the calibration to judge yet."
        if calibrated
        else "Not calibrated yet, and no processed drive to compare the wheels on."
    )
    return Judgement(status, basis, summary, {}, notes)


def _against_nominal(
    wheel: str, verdict: WheelVerdict, nominal: Nominal, config: DetectionConfig
) -> WheelJudgement:
    cal = nominal.wheels.get(wheel)
    reason = None
    if verdict.status == WARNING and cal is not None:
        which = (
            "relative to the other wheels"
            if verdict.warned_by == "relative"
            else "against its calibrated value"
        )
        reason = f"low pressure detected {which}"
        if verdict.recovered:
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
    return WheelJudgement(
        status=verdict.status,
        reason=reason,
        deviation_hz=verdict.deviation_hz,
        deviation_std_hz=verdict.deviation_std_hz,
        warning=verdict.warning,
        evidence=verdict,
    )


def _summary(status: Status, wheels: Mapping[str, WheelJudgement], *, cumulative: bool) -> str:
    scope = "Since the calibration" if cumulative else "On this drive"
    low = [w for w, v in wheels.items() if v.status == WARNING]
    if low:
        return (
            f"{scope}, {', '.join(low)} {'has' if len(low) == 1 else 'have'} lost pressure "
            "(resonance below the calibrated value)."
        )
    if status == UNKNOWN:
        return f"{scope}, not every wheel could be judged (see why on each wheel)."
    return f"{scope}, every tire is within the allowance of its calibrated resonance."


def _in_wheel_order(wheels: dict) -> dict:
    return dict(sorted(wheels.items(), key=lambda kv: WHEELS.index(kv[0])))
