"""Calibration and pressure-loss detection: learn each tire's nominal, then judge drives against it.

An indirect TPMS cannot measure pressure; it learns each tire's resonance at a known-good
pressure (the driver's "calibrate" button, section 5.3.4) and warns when a wheel falls away from
it. What moves a wheel's resonance track, and how this module tells them apart:

* **Noise.** Each estimate has a standard error (the Fisher information of its fit, ~0.2 Hz).
  Neighbouring estimates share 4 of their 5 blocks (`TrackConfig`: 2-s blocks, 10-s window), so
  their errors are correlated: a sum over n estimates carries the information of n / 5. Every
  log-likelihood step is weighted by 1 / `estimates_per_window` for that reason; without it a
  CUSUM counts the same evidence five times and raises false alarms on every mildly bad minute.
* **Speed.** The resonance depends a little on speed. The calibration fits the slope where its
  drives span enough speeds to show one; otherwise the slope's uncertainty widens the allowance
  with the distance from the calibrated speed.
* **The day.** Temperature, load and wear move all four tires together, by up to ±0.3 Hz. That
  *common mode* cannot be told from a slow loss in all four tires, so the absolute test (wheel vs
  its calibrated value) allows it: it warns only beyond `common_drift_hz` plus the calibration's
  own uncertainty, which still leaves a 20 % loss (-2 Hz) far outside.
* **One tire.** A loss in one (or two) tires moves only those wheels: the *differential*
  (wheel vs the mean of the others, at the same moment) cancels the day and most of the speed
  effect, so the relative test can hunt for much smaller losses (10 %, a slow leak) with a small
  allowance. It is blind to equal losses on all wheels, which is the absolute test's job.
* **Wheel radius.** A softer tire rolls on a smaller radius and so turns faster (5.1). The
  comparison of eq. (5.2), ``eps = w_FL / w_FR - w_RL / w_RR``, cancels curves (both axles see the
  same left/right ratio) and traction slip (both driven wheels slip alike), but also equal losses
  on an axle, a side or all four wheels, and it cannot tell FL from RR (or FR from RL). It is
  therefore fused as a confirmation: it adds to a wheel's relative evidence at most as much as
  the resonance already gives, never more, and never on its own (section 5.3.6's closing advice to
  combine both, made safe for a signal that cannot isolate).

Each test is Page's CUSUM (Gustafsson 2000, ch. 3) on the Gaussian log-likelihood ratio between
"the deviation is at the allowance" and "it is `shift` beyond it": with x the deviation, s its
standard error, A the allowance and d the shift, the step is ``(d / s^2) (-x - A - d / 2)``,
clipped to ``±max_step_sigma * d / s`` so one wild estimate cannot raise an alarm alone. A wheel
warns when either its absolute or its (fused) relative statistic reaches `threshold`. Drives
judged together (a vehicle's drives since calibration) run as one cumulative drive, as a car's
detector carries its state across ignition cycles; a warning, once raised, stays until the next
calibration, as in a car.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.vehicle import WHEELS, speed_kmh

# The sign with which each wheel's loss moves eq. (5.2)'s eps: a soft FL or RR raises it.
RADIUS_SIGN = {"FL": 1.0, "FR": -1.0, "RL": -1.0, "RR": 1.0}


# Per wheel of one calibration drive: its resonance estimates (Hz), their std (Hz), speeds.
_Selection = dict[str, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]


class Status(StrEnum):
    """A wheel's (or a drive's) judgement; the API and the pages use these strings."""

    OK = "ok"
    WARNING = "warning"
    UNKNOWN = "unknown"  # too few estimates to judge
    UNCALIBRATED = "uncalibrated"  # nothing to judge against


OK, WARNING, UNKNOWN, UNCALIBRATED = Status.OK, Status.WARNING, Status.UNKNOWN, Status.UNCALIBRATED


@dataclass(frozen=True)
class WheelTrack:
    """What the detector reads of one wheel of one drive (all stored by the worker).

    Attributes
    ----------
    t_s, resonance_hz, std_hz, speed_rad_s : ndarray, shape (n,)
        The resonance track: window centres (s since the drive's start), estimates, their
        standard errors and the mean wheel speed of each window.
    profile_t_s, profile_speed_rad_s : ndarray, shape (m,)
        The wheel's speed profile (10 Hz, valid driving only), for the wheel-radius indicator.
    """

    t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    std_hz: NDArray[np.float64]
    speed_rad_s: NDArray[np.float64]
    profile_t_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    profile_speed_rad_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = np.asarray(self.t_s).size
        for name in ("resonance_hz", "std_hz", "speed_rad_s"):
            if np.asarray(getattr(self, name)).size != n:
                raise ValueError(f"WheelTrack.{name} must have as many entries as t_s ({n})")
        if np.asarray(self.profile_t_s).size != np.asarray(self.profile_speed_rad_s).size:
            raise ValueError("WheelTrack.profile_t_s and profile_speed_rad_s differ in length")

    @property
    def end_s(self) -> float:
        ends = [float(self.t_s[-1]) if self.t_s.size else 0.0]
        if self.profile_t_s.size:
            ends.append(float(self.profile_t_s[-1]))
        return max(ends)


DriveTracks = Mapping[str, WheelTrack]


# ----------------------------------------------------------------------------------------------
# Calibration
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationConfig:
    """What a calibration needs of its drives.

    Attributes
    ----------
    min_speed_kmh : float
        Estimates below this speed are not used: little road excitation, few teeth per sample.
    min_driving_s : float
        Each wheel of each drive needs this much driving with estimates above `min_speed_kmh`:
        two minutes give a nominal good to ~0.05 Hz (150 blocks of ~0.45 Hz each).
    min_speed_spread_kmh : float
        The speed slope is fitted only when the drives' speeds (within each drive) spread at
        least this much; otherwise the data does not show one.
    slope_min_t : float
        A fitted slope is kept only when it is this many standard errors from zero.
    wheel_tolerance_hz : float
        Two drives may disagree this much about a wheel *relative to the other wheels* (plus 3
        standard errors) before one of them is refused as not at nominal pressure.
    common_tolerance_hz : float
        ...and this much about all wheels together: two days' drift (±0.3 Hz each) and margin.
    block_s, estimates_per_window : float
        The track's block spacing and window / block (`TrackConfig`), for the correlation of
        neighbouring estimates.
    """

    min_speed_kmh: float = 30.0
    min_driving_s: float = 120.0
    min_speed_spread_kmh: float = 10.0
    slope_min_t: float = 2.0
    wheel_tolerance_hz: float = 0.3
    common_tolerance_hz: float = 0.8
    block_s: float = 2.0
    estimates_per_window: float = 5.0


class CalibrationError(ValueError):
    """A calibration refused; `drive_index` points at the drive to blame, when one is."""

    def __init__(self, message: str, drive_index: int | None = None) -> None:
        super().__init__(message)
        self.drive_index = drive_index


@dataclass(frozen=True)
class WheelNominal:
    """One wheel's learned nominal.

    Attributes
    ----------
    resonance_hz : float
        Nominal resonance at `reference_speed_kmh`.
    resonance_hz_std : float
        Spread of single estimates about the nominal line (what one estimate scatters by).
    resonance_hz_se : float
        Standard error of `resonance_hz` itself (within-drive noise, correlation, and the scatter
        between drives when there are several).
    speed_slope_hz_per_kmh : float
        dF/dv used (0 when the data showed none); `speed_slope_se` its standard error (None when
        the speeds did not spread enough to fit one).
    reference_speed_kmh : float
    noise_scale : float
        RMS of the residuals in units of their reported standard errors: > 1 means the track's
        standard errors are optimistic for this wheel, and the detector widens them.
    driving_s : float
        Driving behind the nominal (estimates above the minimum speed x block length).
    speed_range_kmh : (float, float)
        5th and 95th percentile of the speeds behind it.
    """

    resonance_hz: float
    resonance_hz_std: float
    resonance_hz_se: float
    speed_slope_hz_per_kmh: float
    speed_slope_se: float | None
    reference_speed_kmh: float
    noise_scale: float
    driving_s: float
    n_estimates: int
    speed_range_kmh: tuple[float, float]


@dataclass(frozen=True)
class RadiusNominal:
    """Eq. (5.2)'s eps at nominal pressure, its scatter per 2-s block and its standard error."""

    epsilon: float
    epsilon_std: float
    epsilon_se: float
    n_blocks: int


@dataclass(frozen=True)
class Nominal:
    """A calibration's learned values, for every wheel it saw."""

    wheels: dict[str, WheelNominal]
    radius: RadiusNominal | None
    rolling_radius_m: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "wheels": {w: asdict(n) for w, n in self.wheels.items()},
            "radius": asdict(self.radius) if self.radius is not None else None,
            "rolling_radius_m": self.rolling_radius_m,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Nominal:
        wheels = {}
        for w, n in data["wheels"].items():
            values = dict(n)
            values["speed_range_kmh"] = tuple(values["speed_range_kmh"])
            wheels[w] = WheelNominal(**values)
        radius = RadiusNominal(**data["radius"]) if data.get("radius") else None
        return cls(wheels=wheels, radius=radius, rolling_radius_m=float(data["rolling_radius_m"]))


@dataclass(frozen=True)
class _DriveWheelFit:
    nominal_hz: float  # at the pooled reference speed
    se_hz: float


def learn_nominal(
    drives: Sequence[DriveTracks],
    *,
    names: Sequence[str],
    rolling_radius_m: float,
    config: CalibrationConfig | None = None,
) -> Nominal:
    """Learn each wheel's nominal resonance, its spread and speed slope from drives at nominal.

    Parameters
    ----------
    drives : sequence of dict wheel -> WheelTrack
        Drives taken at nominal pressure.
    names : sequence of str
        How to name each drive in an error ("drive 7").
    rolling_radius_m : float
        Converts wheel speeds to km/h; stored with the result, which is in its km/h.
    config : CalibrationConfig, optional

    Returns
    -------
    Nominal

    Raises
    ------
    CalibrationError
        When a drive has too little driving above the minimum speed on a wheel, or the drives
        disagree with each other beyond what noise and the day-to-day drift allow; the message
        names the drive and the wheel.
    """
    config = config or CalibrationConfig()
    rolling_radius_m = check.positive(rolling_radius_m, "rolling_radius_m")
    if not drives:
        raise CalibrationError("a calibration needs at least one drive")
    if len(names) != len(drives):
        raise ValueError("names must name every drive")
    overlap = config.estimates_per_window
    selected: list[_Selection] = []
    for index, drive in enumerate(drives):
        if not drive:
            raise CalibrationError(f"{names[index]} has no processed wheel", index)
        per_wheel = {}
        for wheel, track in drive.items():
            v = speed_kmh(track.speed_rad_s, rolling_radius_m)
            keep = (v >= config.min_speed_kmh) & np.isfinite(track.resonance_hz)
            driving_s = int(keep.sum()) * config.block_s
            if driving_s < config.min_driving_s:
                raise CalibrationError(
                    f"{names[index]}: {wheel} has only {driving_s:.0f} s of resonance estimates "
                    f"above {config.min_speed_kmh:g} km/h; a stable nominal needs "
                    f"{config.min_driving_s:g} s",
                    index,
                )
            per_wheel[wheel] = (track.resonance_hz[keep], track.std_hz[keep], v[keep])
        selected.append(per_wheel)

    wheels = sorted({w for d in selected for w in d}, key=WHEELS.index)
    nominals: dict[str, WheelNominal] = {}
    fits: dict[str, dict[int, _DriveWheelFit]] = {}
    data = {wheel: _WheelData.of(wheel, selected) for wheel in wheels}
    slopes = _speed_slopes(data, config, overlap)
    for wheel in wheels:
        nominals[wheel], fits[wheel] = _fit_wheel(data[wheel], *slopes[wheel], config, overlap)
    _check_consistency(fits, names, config)
    return Nominal(
        wheels=nominals,
        radius=_learn_radius(drives, rolling_radius_m, config),
        rolling_radius_m=rolling_radius_m,
    )


@dataclass(frozen=True)
class _WheelData:
    """One wheel's calibration estimates, per drive, with their weighted within-drive sums."""

    drives: list[int]
    f: list[NDArray[np.float64]]
    s: list[NDArray[np.float64]]
    v: list[NDArray[np.float64]]
    means_f: list[float]
    means_v: list[float]
    v_ref: float
    sxx: float
    sxy: float
    spread_kmh: float

    @classmethod
    def of(cls, wheel: str, selected: list[_Selection]) -> _WheelData:
        idx = [d for d, per in enumerate(selected) if wheel in per]
        f = [selected[d][wheel][0] for d in idx]
        s = [np.maximum(selected[d][wheel][1], 1e-3) for d in idx]
        v = [selected[d][wheel][2] for d in idx]
        w = [1.0 / si**2 for si in s]
        w_total = float(sum(wi.sum() for wi in w))
        means_v = [float(np.sum(wi * vi) / wi.sum()) for wi, vi in zip(w, v, strict=True)]
        means_f = [float(np.sum(wi * fi) / wi.sum()) for wi, fi in zip(w, f, strict=True)]
        sxx = sum(
            float(np.sum(wi * (vi - mv) ** 2)) for wi, vi, mv in zip(w, v, means_v, strict=True)
        )
        sxy = sum(
            float(np.sum(wi * (vi - mv) * (fi - mf)))
            for wi, vi, fi, mv, mf in zip(w, v, f, means_v, means_f, strict=True)
        )
        v_ref = float(sum(np.sum(wi * vi) for wi, vi in zip(w, v, strict=True)) / w_total)
        return cls(idx, f, s, v, means_f, means_v, v_ref, sxx, sxy, float(np.sqrt(sxx / w_total)))


def _speed_slopes(
    data: dict[str, _WheelData], config: CalibrationConfig, overlap: float
) -> dict[str, tuple[float, float | None]]:
    """Each wheel's speed slope and its standard error (before the noise scale).

    The slope is a property of the tire type, so one slope pooled over all wheels is fitted
    first; a wheel keeps its own only when it differs from the pooled one by more than 3
    standard errors (a different tire). Slopes fitted wheel by wheel scatter by their noise, and
    that scatter would be a differential error at speeds far from the calibration's.
    """
    fitted = {w: d for w, d in data.items() if d.spread_kmh >= config.min_speed_spread_kmh}
    if not fitted:
        return {w: (0.0, None) for w in data}
    pooled = sum(d.sxy for d in fitted.values()) / sum(d.sxx for d in fitted.values())
    pooled_se = float(np.sqrt(overlap / sum(d.sxx for d in fitted.values())))
    out: dict[str, tuple[float, float | None]] = {}
    for wheel, d in data.items():
        if wheel not in fitted:
            out[wheel] = (0.0, None)
            continue
        own, own_se = d.sxy / d.sxx, float(np.sqrt(overlap / d.sxx))
        if abs(own - pooled) > 3 * np.hypot(own_se, pooled_se):
            out[wheel] = (own, own_se)
        else:
            out[wheel] = (pooled, pooled_se)
    return out


def _fit_wheel(
    d: _WheelData,
    slope: float,
    slope_se: float | None,
    config: CalibrationConfig,
    overlap: float,
) -> tuple[WheelNominal, dict[int, _DriveWheelFit]]:
    """One intercept per drive (its day) with the given speed slope; the noise scale from the
    residuals; the nominal as the precision-weighted mean of the drives'."""
    residuals = [
        fi - mf - slope * (vi - mv)
        for fi, vi, mf, mv in zip(d.f, d.v, d.means_f, d.means_v, strict=True)
    ]
    n = sum(fi.size for fi in d.f)
    dof = max(n - len(d.drives) - (slope_se is not None), 1)
    chi2 = sum(float(np.sum((r / si) ** 2)) for r, si in zip(residuals, d.s, strict=True))
    noise_scale = float(np.sqrt(chi2 / dof))
    inflate = max(noise_scale, 1.0)
    if slope_se is not None:
        slope_se *= inflate
        if abs(slope) < config.slope_min_t * slope_se:
            slope = 0.0  # no slope the data can vouch for; its uncertainty stays in slope_se
            residuals = [fi - mf for fi, mf in zip(d.f, d.means_f, strict=True)]
    per_drive = {}
    for index, si, mf, mv in zip(d.drives, d.s, d.means_f, d.means_v, strict=True):
        per_drive[index] = _DriveWheelFit(
            nominal_hz=mf - slope * (mv - d.v_ref),
            se_hz=float(inflate * np.sqrt(overlap / np.sum(1.0 / si**2))),
        )
    values = np.array([p.nominal_hz for p in per_drive.values()])
    ses = np.array([p.se_hz for p in per_drive.values()])
    weights = 1.0 / ses**2
    nominal = float(np.sum(weights * values) / weights.sum())
    se2 = 1.0 / weights.sum()
    if values.size > 1:
        # Drives on different days scatter more than their noise: the day's drift.
        between = float(np.var(values, ddof=1)) - float(np.mean(ses**2))
        se2 += max(between, 0.0) / values.size
    all_v = np.concatenate(d.v)
    all_r = np.concatenate(residuals)
    return (
        WheelNominal(
            resonance_hz=round(nominal, 4),
            resonance_hz_std=round(float(np.sqrt(np.sum(all_r**2) / dof)), 4),
            resonance_hz_se=round(float(np.sqrt(se2)), 4),
            speed_slope_hz_per_kmh=round(float(slope), 6),
            speed_slope_se=None if slope_se is None else round(slope_se, 6),
            reference_speed_kmh=round(d.v_ref, 2),
            noise_scale=round(noise_scale, 3),
            driving_s=float(n * config.block_s),
            n_estimates=int(n),
            speed_range_kmh=(
                round(float(np.percentile(all_v, 5)), 1),
                round(float(np.percentile(all_v, 95)), 1),
            ),
        ),
        per_drive,
    )


def _check_consistency(
    fits: dict[str, dict[int, _DriveWheelFit]],
    names: Sequence[str],
    config: CalibrationConfig,
) -> None:
    """Refuse drives that cannot all have been at nominal pressure."""
    drives = sorted({d for per in fits.values() for d in per})
    if len(drives) < 2:
        return
    # Common mode: each drive's mean over its wheels.
    common = {}
    for d in drives:
        vals = [fits[w][d].nominal_hz for w in fits if d in fits[w]]
        ses = [fits[w][d].se_hz for w in fits if d in fits[w]]
        common[d] = (float(np.mean(vals)), float(np.sqrt(np.sum(np.square(ses)))) / len(ses))
    lo = min(drives, key=lambda d: common[d][0])
    hi = max(drives, key=lambda d: common[d][0])
    gap = common[hi][0] - common[lo][0]
    allowed = config.common_tolerance_hz + 3 * np.hypot(common[hi][1], common[lo][1])
    if gap > allowed:
        blame = lo  # a loss lowers the resonance: the lower drive is the suspect
        raise CalibrationError(
            f"{names[lo]} and {names[hi]} disagree by {gap:.2f} Hz on all wheels together "
            f"(day-to-day drift allows {allowed:.2f} Hz): were all tires of {names[blame]} at "
            "nominal pressure, and the same tires?",
            blame,
        )
    # Differential: each wheel against its drive's other wheels. One soft tire also shifts the
    # others' differentials (by a third of its own), so the worst disagreement is reported.
    worst_case: tuple[float, str, int] | None = None
    for wheel, per in fits.items():
        others = [w for w in fits if w != wheel]
        diffs = {}
        for d, fit in per.items():
            ref = [fits[o][d].nominal_hz for o in others if d in fits[o]]
            if not ref:
                continue
            ref_se = [fits[o][d].se_hz for o in others if d in fits[o]]
            se = float(np.hypot(fit.se_hz, np.sqrt(np.sum(np.square(ref_se))) / len(ref_se)))
            diffs[d] = (fit.nominal_hz - float(np.mean(ref)), se)
        if len(diffs) < 2:
            continue
        keys = list(diffs)
        if len(keys) == 2:
            a, b = keys
            gap = abs(diffs[a][0] - diffs[b][0])
            allowed = config.wheel_tolerance_hz + 3 * np.hypot(diffs[a][1], diffs[b][1])
            blame = a if diffs[a][0] < diffs[b][0] else b
            message = (
                f"{names[a]} and {names[b]} disagree on {wheel} by {gap:.2f} Hz relative to "
                f"the other wheels (allowed {allowed:.2f} Hz): was {wheel} of {names[blame]} "
                "at nominal pressure?"
            )
        else:
            values = np.array([x for x, _ in diffs.values()])
            centre = float(np.median(values))
            blame = keys[int(np.argmax(np.abs(values - centre)))]
            gap = abs(diffs[blame][0] - centre)
            allowed = config.wheel_tolerance_hz + 3 * diffs[blame][1]
            message = (
                f"{names[blame]}: {wheel} sits {diffs[blame][0] - centre:+.2f} Hz from the "
                f"other drives relative to the other wheels (allowed ±{allowed:.2f} Hz): was it "
                "at nominal pressure?"
            )
        if gap > allowed and (worst_case is None or gap / allowed > worst_case[0]):
            worst_case = (gap / allowed, message, blame)
    if worst_case is not None:
        raise CalibrationError(worst_case[1], worst_case[2])


# ----------------------------------------------------------------------------------------------
# The wheel-radius indicator, eq. (5.2)
# ----------------------------------------------------------------------------------------------


def radius_epsilon(
    drive: DriveTracks, *, block_s: float = 2.0, min_speed_rad_s: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. (5.2) per block of `block_s`: ``w_FL / w_FR - w_RL / w_RR`` from mean wheel speeds.

    Returns block centres (s) and eps, for blocks that all four wheels cover fully (a profile
    sample every 0.1 s) at `min_speed_rad_s` or faster; empty arrays without all four wheels.
    """
    if any(w not in drive or drive[w].profile_t_s.size == 0 for w in WHEELS):
        return np.zeros(0), np.zeros(0)
    end = min(drive[w].profile_t_s[-1] for w in WHEELS)
    n_blocks = int(end // block_s) + 1  # a partial last block fails the coverage test below
    if n_blocks <= 0:
        return np.zeros(0), np.zeros(0)
    means = np.empty((4, n_blocks))
    full = np.ones(n_blocks, dtype=bool)
    for i, w in enumerate(WHEELS):
        t = drive[w].profile_t_s
        b = np.floor(t / block_s).astype(np.int64)
        inside = b < n_blocks
        counts = np.bincount(b[inside], minlength=n_blocks)
        sums = np.bincount(
            b[inside], weights=drive[w].profile_speed_rad_s[inside], minlength=n_blocks
        )
        step = float(np.median(np.diff(t))) if t.size > 1 else block_s
        full &= counts >= 0.9 * block_s / step
        means[i] = sums / np.maximum(counts, 1)
    full &= means.min(axis=0) >= max(min_speed_rad_s, 1e-6)
    fl, fr, rl, rr = means[:, full]
    t_s = np.asarray((np.flatnonzero(full) + 0.5) * block_s, dtype=np.float64)
    return t_s, fl / fr - rl / rr


def _learn_radius(
    drives: Sequence[DriveTracks], rolling_radius_m: float, config: CalibrationConfig
) -> RadiusNominal | None:
    min_rad_s = config.min_speed_kmh / 3.6 / rolling_radius_m
    per_drive = [
        radius_epsilon(d, block_s=config.block_s, min_speed_rad_s=min_rad_s)[1] for d in drives
    ]
    per_drive = [e for e in per_drive if e.size >= 10]
    if not per_drive:
        return None
    means = np.array([e.mean() for e in per_drive])
    within = np.concatenate([e - e.mean() for e in per_drive])
    std = float(np.sqrt(np.mean(within**2)))
    se = std / np.sqrt(within.size)
    if means.size > 1:
        se = float(np.hypot(se, np.std(means, ddof=1) / np.sqrt(means.size)))
    return RadiusNominal(
        epsilon=float(means.mean()), epsilon_std=std, epsilon_se=se, n_blocks=int(within.size)
    )


# ----------------------------------------------------------------------------------------------
# Assessment
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DetectionConfig:
    """The change detector's allowances, design shifts and threshold.

    Attributes
    ----------
    common_drift_hz : float
        Day-to-day drift of all tires together that must never warn (±0.3 Hz measured, plus
        margin). The absolute test's allowance.
    wheel_drift_hz : float
        How far one wheel may wander from the others without a loss. The relative test's
        allowance; with `relative_shift_hz` it puts the relative test's reference at ~0.6 Hz
        (about 6 % of pressure at -0.1 Hz / %): a 5 % leak stays below it, 10 % is well above.
    absolute_shift_hz, relative_shift_hz : float
        The shift beyond the allowance each test is tuned to find fastest.
    threshold : float
        CUSUM alarm level (a log-likelihood ratio): e^10 is the odds against a false alarm
        in each independent stretch the statistic starts over from.
    estimates_per_window : float
        window / block of the track: the number of estimates that share each block's data.
    window_s : float
        The data behind each estimate; an estimate's information is complete half a window
        after its centre time, which is when an alarm it raises is dated.
    block_s : float
        Spacing of the estimates (and of the wheel-radius blocks).
    max_step_sigma : float
        Each step is clipped to this many standard errors of evidence...
    min_alarm_steps : int
        ...and to ``threshold / min_alarm_steps``, so an alarm always needs at least this many
        supporting steps (10 s of driving), however precise each one claims to be.
    min_std_hz : float
        Floor of an estimate's standard error.
    slope_uncertainty_hz_per_kmh : float
        Speed slope uncertainty assumed when the calibration could not fit one.
    recent_s : float
        `deviation_hz` is the mean over the last this-many seconds of driving.
    min_estimates : int
        Fewer estimates than this on a wheel: its status is "unknown".
    radius_drift, radius_shift : float
        The wheel-radius test's allowance (eps moves with load and tire temperature) and design
        shift (a 20 % loss changes the rolling radius by ~0.2 %, eps by ~2e-3).
    min_speed_kmh : float
        Wheel-radius blocks slower than this are skipped.
    fuse_radius : bool
        Fuse the wheel-radius evidence into the relative test (it is reported either way).
    """

    common_drift_hz: float = 0.35
    wheel_drift_hz: float = 0.25
    absolute_shift_hz: float = 0.8
    relative_shift_hz: float = 0.5
    threshold: float = 10.0
    estimates_per_window: float = 5.0
    window_s: float = 10.0
    block_s: float = 2.0
    max_step_sigma: float = 3.0
    min_alarm_steps: int = 5
    min_std_hz: float = 0.05
    slope_uncertainty_hz_per_kmh: float = 0.004
    recent_s: float = 300.0
    min_estimates: int = 5
    radius_drift: float = 5e-4
    radius_shift: float = 1e-3
    min_speed_kmh: float = 30.0
    fuse_radius: bool = True

    def __post_init__(self) -> None:
        for name in (
            "common_drift_hz",
            "wheel_drift_hz",
            "absolute_shift_hz",
            "relative_shift_hz",
            "threshold",
            "estimates_per_window",
            "window_s",
            "block_s",
            "max_step_sigma",
            "min_std_hz",
            "recent_s",
            "radius_shift",
        ):
            check.positive(getattr(self, name), name)


@dataclass(frozen=True)
class Alarm:
    """When a test first reached its threshold: the drive (index in the judged sequence),
    seconds into that drive, and seconds of the whole sequence."""

    drive_index: int
    at_s: float
    cumulative_s: float


@dataclass(frozen=True)
class Test:
    """One sequential test of one wheel: its deviation over the recent driving (Hz, or eps for
    the radius), that deviation's standard error, the CUSUM statistic at the end and its peak,
    and the alarm, if any."""

    deviation: float | None
    deviation_std: float | None
    statistic: float
    peak: float
    alarm: Alarm | None
    n: int

    @classmethod
    def empty(cls) -> Test:
        return cls(None, None, 0.0, 0.0, None, 0)


@dataclass(frozen=True)
class WheelVerdict:
    """A wheel's judgement.

    `deviation_hz` is the absolute deviation from the calibrated nominal (speed-adjusted) over
    the recent driving; `warning` the earlier of the absolute and the (fused) relative alarm.
    `radius_only` is what the wheel-radius test would say alone (informational: it cannot tell
    FL from RR).
    """

    status: Status
    deviation_hz: float | None
    deviation_std_hz: float | None
    warning: Alarm | None
    absolute: Test
    relative: Test
    radius: Test | None
    n_estimates: int


@dataclass(frozen=True)
class Assessment:
    status: Status
    wheels: dict[str, WheelVerdict]
    driving_s: float
    common_mode_hz: float | None
    threshold: float


@dataclass
class _Series:
    """One test's steps in time order, with their time stamps."""

    t_cum: list[NDArray[np.float64]] = field(default_factory=list)
    drive: list[NDArray[np.int64]] = field(default_factory=list)
    t_drive: list[NDArray[np.float64]] = field(default_factory=list)
    step: list[NDArray[np.float64]] = field(default_factory=list)
    deviation: list[NDArray[np.float64]] = field(default_factory=list)
    variance: list[NDArray[np.float64]] = field(default_factory=list)

    def add(
        self, d: int, offset: float, t: NDArray, step: NDArray, dev: NDArray, var: NDArray
    ) -> None:
        self.t_cum.append(offset + t)
        self.drive.append(np.full(t.size, d, dtype=np.int64))
        self.t_drive.append(t)
        self.step.append(step)
        self.deviation.append(dev)
        self.variance.append(var)

    def test(self, threshold: float, recent_s: float, overlap: float, end_s: float) -> Test:
        if not self.t_cum or sum(x.size for x in self.t_cum) == 0:
            return Test.empty()
        t = np.concatenate(self.t_cum)
        order = np.argsort(t, kind="stable")
        t = t[order]
        step = np.concatenate(self.step)[order]
        stat = cusum(step)
        alarm = None
        hit = np.flatnonzero(stat >= threshold)
        if hit.size:
            k = order[hit[0]]
            alarm = Alarm(
                drive_index=int(np.concatenate(self.drive)[k]),
                at_s=round(float(np.concatenate(self.t_drive)[k]), 1),
                cumulative_s=round(float(t[hit[0]]), 1),
            )
        dev = np.concatenate(self.deviation)[order]
        var = np.concatenate(self.variance)[order]
        recent = t >= min(end_s, t[-1]) - recent_s
        n = int(recent.sum())
        mean = float(np.mean(dev[recent]))
        std = float(np.sqrt(np.mean(var[recent]) * min(1.0, overlap / n)))
        return Test(mean, std, float(stat[-1]), float(stat.max()), alarm, int(t.size))


def cusum(steps: NDArray[np.float64]) -> NDArray[np.float64]:
    """Page's one-sided CUSUM, ``g_k = max(0, g_{k-1} + z_k)``, ``g_0 = 0``, for all k at once.

    With ``C_k`` the cumulative sum, ``g_k = C_k - min(0, min_{j<=k} C_j)``.

    >>> cusum(np.array([1.0, -3.0, 2.0, 2.0])).tolist()
    [1.0, 0.0, 2.0, 4.0]
    """
    c = np.cumsum(np.asarray(steps, dtype=np.float64))
    return c - np.minimum(np.minimum.accumulate(c), 0.0)


def _llr_step(
    deviation: NDArray[np.float64],
    std: NDArray[np.float64],
    allowance: NDArray[np.float64] | float,
    shift: float,
    config: DetectionConfig,
    weight: float,
) -> NDArray[np.float64]:
    """Log-likelihood ratio of "deviation = -(allowance + shift)" vs "= -allowance", clipped."""
    step = weight * shift / std**2 * (-deviation - allowance - shift / 2)
    # However precise an estimate, it may not carry more than 1 / min_alarm_steps of an alarm.
    limit = np.minimum(
        weight * config.max_step_sigma * shift / std, config.threshold / config.min_alarm_steps
    )
    return np.clip(step, -limit, limit)


def assess(
    drives: Sequence[DriveTracks],
    nominal: Nominal,
    *,
    config: DetectionConfig | None = None,
) -> Assessment:
    """Judge drives, in order, as one cumulative drive against a calibration.

    Parameters
    ----------
    drives : sequence of dict wheel -> WheelTrack
        One drive, or a vehicle's drives since its calibration in time order.
    nominal : Nominal
        The calibration to judge against.
    config : DetectionConfig, optional

    Returns
    -------
    Assessment
        Per wheel: status ("ok", "warning", "unknown" without enough estimates, "uncalibrated"
        for a wheel the calibration does not know), the deviation and the alarm with the drive
        and time it started, and the three tests behind it.
    """
    config = config or DetectionConfig()
    weight = 1.0 / config.estimates_per_window
    radius_m = nominal.rolling_radius_m
    present = sorted({w for d in drives for w in d}, key=WHEELS.index)
    absolute = {w: _Series() for w in present}
    relative = {w: _Series() for w in present}
    radius = {w: _Series() for w in present}
    offset = 0.0
    half_window = config.window_s / 2
    for d, drive in enumerate(drives):
        grid: dict[str, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]] = {}
        for wheel, track in drive.items():
            cal = nominal.wheels.get(wheel)
            if cal is None or track.t_s.size == 0:
                continue
            dev, std, allowance = _deviation(track, cal, radius_m, config)
            info_t = track.t_s + half_window  # when the estimate's data is all in
            step = _llr_step(dev, std, allowance, config.absolute_shift_hz, config, weight)
            absolute[wheel].add(d, offset, info_t, step, dev, std**2)
            grid[wheel] = (
                np.rint((track.t_s - config.block_s / 2) / config.block_s).astype(np.int64),
                dev,
                std**2,
            )
        rel_steps = _relative(grid, nominal, config, weight)
        rad = _radius_steps(drive, nominal, config)
        for wheel, (bins, dev, var, step) in rel_steps.items():
            info_t = np.asarray((bins + 0.5) * config.block_s + half_window, dtype=np.float64)
            extra = np.zeros(step.size)
            if rad is not None and config.fuse_radius:
                rad_bins, rad_step = rad[0], rad[1][wheel]
                pos = np.clip(np.searchsorted(rad_bins, bins), 0, rad_bins.size - 1)
                r = np.where(rad_bins[pos] == bins, rad_step[pos], 0.0)
                # Confirmation only: never more than the resonance evidence, never alone.
                extra = np.clip(r, 0.0, np.maximum(step, 0.0))
            relative[wheel].add(d, offset, info_t, step + extra, dev, var)
        if rad is not None:
            rad_bins, rad_steps, eps_dev, eps_var = rad
            for wheel in present:
                if wheel in rad_steps:
                    t = (rad_bins + 0.5) * config.block_s
                    radius[wheel].add(
                        d, offset, t, rad_steps[wheel], RADIUS_SIGN[wheel] * eps_dev, eps_var
                    )
        offset += max((t.end_s for t in drive.values()), default=0.0)

    h = config.threshold
    verdicts = {}
    for wheel in present:
        if wheel not in nominal.wheels:
            empty = Test.empty()
            verdicts[wheel] = WheelVerdict(UNCALIBRATED, None, None, None, empty, empty, None, 0)
            continue
        a = absolute[wheel].test(h, config.recent_s, config.estimates_per_window, offset)
        rel = relative[wheel].test(h, config.recent_s, config.estimates_per_window, offset)
        rad_test = (
            radius[wheel].test(h, config.recent_s, 1.0, offset) if radius[wheel].t_cum else None
        )
        alarms = [x for x in (a.alarm, rel.alarm) if x is not None]
        warning = min(alarms, key=lambda x: x.cumulative_s) if alarms else None
        if warning is not None:
            status = WARNING
        elif a.n < config.min_estimates:
            status = UNKNOWN
        else:
            status = OK
        verdicts[wheel] = WheelVerdict(
            status=status,
            deviation_hz=None if a.deviation is None else round(a.deviation, 3),
            deviation_std_hz=None if a.deviation_std is None else round(a.deviation_std, 3),
            warning=warning,
            absolute=a,
            relative=rel,
            radius=rad_test,
            n_estimates=a.n,
        )
    statuses = [v.status for v in verdicts.values()]
    if not verdicts:
        overall = UNKNOWN
    elif WARNING in statuses:
        overall = WARNING
    elif UNKNOWN in statuses or UNCALIBRATED in statuses:
        overall = UNKNOWN
    else:
        overall = OK
    devs = [v.deviation_hz for v in verdicts.values() if v.deviation_hz is not None]
    return Assessment(
        status=overall,
        wheels=verdicts,
        driving_s=round(offset, 1),
        common_mode_hz=round(float(np.mean(devs)), 3) if devs else None,
        threshold=h,
    )


def _deviation(
    track: WheelTrack, cal: WheelNominal, radius_m: float, config: DetectionConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Deviation from the speed-adjusted nominal, its standard error, and the absolute allowance."""
    v = speed_kmh(track.speed_rad_s, radius_m)
    expected = cal.resonance_hz + cal.speed_slope_hz_per_kmh * (v - cal.reference_speed_kmh)
    dev = track.resonance_hz - expected
    std = np.maximum(track.std_hz, config.min_std_hz) * max(cal.noise_scale, 1.0)
    slope_unc = (
        2 * cal.speed_slope_se
        if cal.speed_slope_se is not None
        else config.slope_uncertainty_hz_per_kmh
    )
    allowance = (
        config.common_drift_hz
        + 2 * cal.resonance_hz_se
        + slope_unc * np.abs(v - cal.reference_speed_kmh)
    )
    return dev, std, allowance


def _relative(
    grid: dict[str, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]],
    nominal: Nominal,
    config: DetectionConfig,
    weight: float,
) -> dict[str, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray]]:
    """Each wheel's deviation minus the mean of the other wheels' in the same 2-s block."""
    if len(grid) < 2:
        return {}
    lo = min(int(b.min()) for b, _, _ in grid.values())
    hi = max(int(b.max()) for b, _, _ in grid.values())
    n = hi - lo + 1
    wheels = list(grid)
    dev = np.full((len(wheels), n), np.nan)
    var = np.full((len(wheels), n), np.nan)
    for i, w in enumerate(wheels):
        b, x, v = grid[w]
        dev[i, b - lo] = x  # a later estimate in the same block wins; blocks are 2 s apart
        var[i, b - lo] = v
    have = np.isfinite(dev)
    out = {}
    for i, w in enumerate(wheels):
        others = [j for j in range(len(wheels)) if j != i]
        m = have[others].sum(axis=0)
        ok = have[i] & (m > 0)
        if not ok.any():
            continue
        other_mean = np.nansum(dev[others], axis=0)[ok] / m[ok]
        other_var = np.nansum(var[others], axis=0)[ok] / m[ok] ** 2
        y = dev[i, ok] - other_mean
        y_var = var[i, ok] + other_var
        se_i = nominal.wheels[w].resonance_hz_se
        se_others = np.mean([nominal.wheels[wheels[j]].resonance_hz_se ** 2 for j in others])
        allowance = config.wheel_drift_hz + 2 * np.sqrt(se_i**2 + se_others / len(others))
        step = _llr_step(y, np.sqrt(y_var), allowance, config.relative_shift_hz, config, weight)
        out[w] = (np.flatnonzero(ok) + lo, y, y_var, step)
    return out


def _radius_steps(
    drive: DriveTracks, nominal: Nominal, config: DetectionConfig
) -> tuple[NDArray[np.int64], dict[str, NDArray[np.float64]], NDArray, NDArray] | None:
    """Per 2-s block: the LLR step each wheel's loss would get from eq. (5.2)'s eps."""
    if nominal.radius is None:
        return None
    min_rad_s = config.min_speed_kmh / 3.6 / nominal.rolling_radius_m
    t, eps = radius_epsilon(drive, block_s=config.block_s, min_speed_rad_s=min_rad_s)
    if t.size == 0:
        return None
    cal = nominal.radius
    dev = eps - cal.epsilon
    std = np.full(dev.size, max(cal.epsilon_std, 1e-5))
    allowance = config.radius_drift + 2 * cal.epsilon_se
    bins = np.rint((t - config.block_s / 2) / config.block_s).astype(np.int64)
    steps = {}
    for wheel in WHEELS:
        # The loss hypothesis for this wheel moves eps with its sign; deviation as -sign * eps.
        steps[wheel] = _llr_step(
            -RADIUS_SIGN[wheel] * dev, std, allowance, config.radius_shift, config, 1.0
        )
    return bins, steps, dev, std**2
