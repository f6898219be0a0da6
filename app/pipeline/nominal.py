"""Learning each tire's nominal: its resonance at a known-good pressure, the speed slope, the
noise, and eq. (5.2)'s wheel-radius balance, from drives the user says were at nominal pressure.

This is what the driver's "calibrate" button of an indirect TPMS does (section 5.3.4); a
calibration record of the product stores the `Nominal` learned here with the pooled tooth errors.
(Not to be confused with the tooth-error auto-calibration of chapter 2, `app.pipeline.tooth_errors`,
which runs on every drive.) Judging later drives against it is `app.pipeline.detection`.

What moves a wheel's resonance track, and how the nominal accounts for it:

* **Noise.** Each estimate has a standard error (the Fisher information of its fit, ~0.2 Hz).
  Neighbouring estimates share 4 of their 5 blocks (`TrackConfig`: 2-s blocks, 10-s window), so
  a sum over n estimates carries the information of n / 5 (`estimates_per_window`).
* **Speed.** The resonance depends a little on speed. The nominal fits the slope where its
  drives span enough speeds to show one; otherwise the slope's uncertainty widens the detector's
  allowance with the distance from the calibrated speed.
* **The day.** Drives on different days scatter by the day's drift (temperature, load, wear):
  it enters the nominal's standard error, and drives that disagree beyond it are refused.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.tracks import DriveTracks, radius_epsilon
from app.pipeline.vehicle import WHEELS, speed_kmh

# Per wheel of one calibration drive: its resonance estimates (Hz), their std (Hz), speeds
# (km/h), and their bandwidths (Hz; None when the track has none).
_Selection = dict[
    str,
    tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None
    ],
]


@dataclass(frozen=True)
class NominalConfig:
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


class NominalError(ValueError):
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
    bandwidth_hz : float or None
        Median half-power bandwidth of its estimates, the tire's damping: None when its drives'
        tracks had none, and in records learned before it was kept. A drive's median scatters
        by up to 10 % (docs/damping.md); a set of another type of tire damps differently.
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
    bandwidth_hz: float | None = None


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
    config: NominalConfig | None = None,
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
    config : NominalConfig, optional

    Returns
    -------
    Nominal

    Raises
    ------
    NominalError
        When a drive has too little driving above the minimum speed on a wheel, or the drives
        disagree with each other beyond what noise and the day-to-day drift allow; the message
        names the drive and the wheel.
    """
    config = config or NominalConfig()
    rolling_radius_m = check.positive(rolling_radius_m, "rolling_radius_m")
    if not drives:
        raise NominalError("a calibration needs at least one drive")
    if len(names) != len(drives):
        raise ValueError("names must name every drive")
    overlap = config.estimates_per_window
    selected: list[_Selection] = []
    for index, drive in enumerate(drives):
        if not drive:
            raise NominalError(f"{names[index]} has no processed wheel", index)
        per_wheel = {}
        for wheel, track in drive.items():
            v = speed_kmh(track.speed_rad_s, rolling_radius_m)
            keep = (v >= config.min_speed_kmh) & np.isfinite(track.resonance_hz)
            driving_s = int(keep.sum()) * config.block_s
            if driving_s < config.min_driving_s:
                raise NominalError(
                    f"{names[index]}: {wheel} has only {driving_s:.0f} s of resonance estimates "
                    f"above {config.min_speed_kmh:g} km/h; a stable nominal needs "
                    f"{config.min_driving_s:g} s",
                    index,
                )
            bandwidth = track.bandwidth_hz[keep] if track.bandwidth_hz.size else None
            per_wheel[wheel] = (track.resonance_hz[keep], track.std_hz[keep], v[keep], bandwidth)
        selected.append(per_wheel)

    wheels = sorted({w for d in selected for w in d}, key=WHEELS.index)
    nominals: dict[str, WheelNominal] = {}
    fits: dict[str, dict[int, _DriveWheelFit]] = {}
    data = {wheel: _WheelData.of(wheel, selected) for wheel in wheels}
    slopes = _speed_slopes(data, config, overlap)
    for wheel in wheels:
        nominals[wheel], fits[wheel] = _fit_wheel(data[wheel], *slopes[wheel], config, overlap)
        nominals[wheel] = replace(nominals[wheel], bandwidth_hz=_median_bandwidth(selected, wheel))
    _check_consistency(fits, names, config)
    return Nominal(
        wheels=nominals,
        radius=learn_radius(drives, rolling_radius_m, config),
        rolling_radius_m=rolling_radius_m,
    )


def _median_bandwidth(selected: list[_Selection], wheel: str) -> float | None:
    """The median bandwidth of the wheel's estimates over the drives, when each has them."""
    parts = [per[wheel][3] for per in selected if wheel in per]
    if not parts or any(p is None for p in parts):
        return None
    values = np.concatenate([p for p in parts if p is not None])
    values = values[np.isfinite(values)]
    return round(float(np.median(values)), 4) if values.size else None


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
    data: dict[str, _WheelData], config: NominalConfig, overlap: float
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
    config: NominalConfig,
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
    config: NominalConfig,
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
        raise NominalError(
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
        raise NominalError(worst_case[1], worst_case[2])


def learn_radius(
    drives: Sequence[DriveTracks], rolling_radius_m: float, config: NominalConfig
) -> RadiusNominal | None:
    """Eq. (5.2)'s eps at nominal from these drives (None with fewer than 10 blocks in each):
    a calibration's, or a swapped one's, whose tires' radii moved with them."""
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
