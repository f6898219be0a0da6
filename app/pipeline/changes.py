"""What a drive says changed since the calibration: a wheel swap, new tires, a tire
re-inflated after a warning, or an ABS ring (or sensor) changed.

A tire's resonance belongs to the tire; the toothed ring and its sensor belong to the hub. So
when tires are swapped or rotated, the four nominal resonances move with them to other wheel
positions, while the tooth-error patterns stay where they are. A drive after a swap then fits
the calibration badly as it is, and well once the calibrated values are permuted: each wheel
now carries the nominal of the wheel its tire came from.

Per drive, each wheel's level is its resonance at the calibration's reference speed (the
drive's estimates above the minimum speed, speed-adjusted by the calibrated slope), with its
standard error. Against the calibration under a permutation `p` (wheel -> the wheel its tire
came from), the misfit is the chi-square of the levels about ``nominal[p[w]] + c``, where `c`
is the drive's common shift (the day: temperature, load), fitted, so 3 degrees of freedom with
four wheels. Each wheel's error is its standard error and the day-to-day scatter of one wheel
against the others (`wheel_scatter_hz`), which no drive averages away.

* A swap: the calibration as it is misfits (`DIFFERENT_CHI2`, p < 0.1 %), a pattern fits
  (`FITS_CHI2`, p > 1 %), and fits much better than the calibration. Swaps between tires of
  nominals closer than the noise cannot be seen, and need not be: they cannot warn either.
* New tires: either all four rose together by more than twice the day's drift
  (`COMMON_RISE_HZ`), or the calibration misfits, no pattern fits, the change is not one wheel
  alone (a leak, which the detector judges) and some wheel rose beyond the noise. A pressure
  loss never raises a resonance.
* New tires of another type: every wheel's bandwidth (the tire's damping, which the AR fit of
  each window measures) moved the same way by `BANDWIDTH_CHANGE` or more. Where the resonances
  held (within the day's drift, `DAY_DRIFT_HZ`) or rose, learning starts by itself. Where they
  fell, it may as well be four tires losing pressure together, whose damping no one has shown
  to stay put: the finding needs an engineer's word (`Finding.confirm`), and meanwhile the
  detector judges, and warns, as before. A set that only fell with its damping unchanged is
  left to the detector alone (an engineer's reset then says it was new tires).

Pure numpy; the service stores what it finds and proposes it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from app.pipeline.detection import DetectionConfig
from app.pipeline.nominal import Nominal
from app.pipeline.tracks import DriveTracks
from app.pipeline.vehicle import WHEELS, speed_kmh

# Chi-square with 3 degrees of freedom: 16.27 is exceeded with p = 0.1 %, 11.34 with 1 %.
DIFFERENT_CHI2 = 16.27
FITS_CHI2 = 11.34
# A pattern must explain the drive this many times better than the calibration as it is.
BETTER_BY = 4.0
# One wheel against the others moves this much from day to day (tread temperature, load);
# what the relative test's allowance covers, in standard-deviation terms.
WHEEL_SCATTER_HZ = 0.08
# All four higher than the calibration by this much: new tires. The day moves them together by
# up to 0.3 Hz (temperature, load); twice that is no day, and no loss raises a resonance.
COMMON_RISE_HZ = 0.6
# A wheel's estimates above the minimum speed a level needs (2-s blocks: 2 min).
MIN_ESTIMATES = 60
# Every wheel's median bandwidth this far (as a fraction) from the record's, the same way:
# another type of tire. On the same tires a wheel's 5-minute median sits within ±10 % of a
# 5-minute calibration's (docs/damping.md: -7 to +9 %), and the four do not all move one way;
# a set damped 30 % otherwise moves its least moved wheel by 24 % or more.
BANDWIDTH_CHANGE = 0.20
# The day moves all four resonances together by up to this much (the absolute test's
# allowance): a set of another type that sits lower than that may be a loss on all four.
DAY_DRIFT_HZ = DetectionConfig().common_drift_hz

Permutation = Mapping[str, str]  # wheel -> the wheel its tire came from

# The patterns a workshop uses: a pair swapped, front and rear, left and right, both diagonals.
SWAP_PATTERNS: dict[str, dict[str, str]] = {
    "FL and RR swapped": {"FL": "RR", "RR": "FL", "FR": "FR", "RL": "RL"},
    "FR and RL swapped": {"FR": "RL", "RL": "FR", "FL": "FL", "RR": "RR"},
    "FL and FR swapped": {"FL": "FR", "FR": "FL", "RL": "RL", "RR": "RR"},
    "RL and RR swapped": {"RL": "RR", "RR": "RL", "FL": "FL", "FR": "FR"},
    "FL and RL swapped": {"FL": "RL", "RL": "FL", "FR": "FR", "RR": "RR"},
    "FR and RR swapped": {"FR": "RR", "RR": "FR", "FL": "FL", "RL": "RL"},
    "front and rear swapped": {"FL": "RL", "RL": "FL", "FR": "RR", "RR": "FR"},
    "left and right swapped": {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"},
    "crossed (both diagonals)": {"FL": "RR", "RR": "FL", "FR": "RL", "RL": "FR"},
}


@dataclass(frozen=True)
class WheelLevel:
    """A wheel's resonance over a drive at the calibration's reference speed."""

    hz: float
    se_hz: float
    n: int
    bandwidth_hz: float | None = None  # median over the same estimates; None: the track had none


@dataclass(frozen=True)
class Finding:
    """What one drive says changed; `kind` None: nothing."""

    kind: Literal["swap", "new_tires"] | None
    name: str | None  # the pattern's ("FL and RR swapped")
    permutation: dict[str, str] | None
    misfit_now: float  # chi-square of the calibration as it is
    misfit_best: float | None  # of the best pattern
    common_hz: float  # the drive's common shift under the calibration as it is
    levels_hz: dict[str, float]
    bandwidth_change: float | None = None  # `bandwidth_change` of the drive
    # New tires an engineer must confirm: their damping says another type, but their resonances
    # fell as four tires losing pressure would.
    confirm: bool = False

    def evidence(self) -> dict:
        change = self.bandwidth_change
        return {
            "misfit_now": round(self.misfit_now, 2),
            "misfit_best": None if self.misfit_best is None else round(self.misfit_best, 2),
            "common_hz": round(self.common_hz, 3),
            "levels_hz": {w: round(v, 3) for w, v in self.levels_hz.items()},
            "bandwidth_change": None if change is None else round(change, 3),
        }


def drive_levels(
    drive: DriveTracks, nominal: Nominal, *, min_speed_kmh: float = 30.0, overlap: float = 5.0
) -> dict[str, WheelLevel]:
    """Each calibrated wheel's level over the drive (wheels with fewer than `MIN_ESTIMATES`
    estimates above `min_speed_kmh` are left out). `overlap`: estimates per window, whose
    noise they share (the standard error counts n / overlap independent ones)."""
    levels = {}
    for wheel, track in drive.items():
        cal = nominal.wheels.get(wheel)
        if cal is None or track.t_s.size == 0:
            continue
        v = speed_kmh(track.speed_rad_s, nominal.rolling_radius_m)
        keep = (v >= min_speed_kmh) & np.isfinite(track.resonance_hz)
        n = int(keep.sum())
        if n < MIN_ESTIMATES:
            continue
        at_reference = track.resonance_hz[keep] - cal.speed_slope_hz_per_kmh * (
            v[keep] - cal.reference_speed_kmh
        )
        spread = float(np.std(at_reference, ddof=1))
        bandwidth = None
        if track.bandwidth_hz.size:
            kept = track.bandwidth_hz[keep]
            kept = kept[np.isfinite(kept)]
            bandwidth = float(np.median(kept)) if kept.size else None
        levels[wheel] = WheelLevel(
            float(np.mean(at_reference)), spread / np.sqrt(n / overlap), n, bandwidth
        )
    return levels


def bandwidth_change(levels: Mapping[str, WheelLevel], nominal: Nominal) -> float | None:
    """How far the set's damping moved from the record's, as a fraction: of the four wheels'
    bandwidth ratios (drive / record), the one nearest 1, minus 1, when all four moved the same
    way, else 0 (one tire is not a set). None unless every wheel has both bandwidths."""
    moves = []
    for wheel in WHEELS:
        level, cal = levels.get(wheel), nominal.wheels.get(wheel)
        if level is None or cal is None or not level.bandwidth_hz or not cal.bandwidth_hz:
            return None
        moves.append(level.bandwidth_hz / cal.bandwidth_hz - 1.0)
    if all(m > 0 for m in moves):
        return min(moves)
    if all(m < 0 for m in moves):
        return max(moves)
    return 0.0


def misfit(
    levels: Mapping[str, WheelLevel],
    nominal: Nominal,
    permutation: Permutation,
    *,
    wheel_scatter_hz: float = WHEEL_SCATTER_HZ,
) -> tuple[float, float]:
    """Chi-square of the levels about the permuted nominal plus a fitted common shift, and
    that shift (Hz)."""
    wheels = [w for w in WHEELS if w in levels and permutation[w] in nominal.wheels]
    x = np.array([levels[w].hz - nominal.wheels[permutation[w]].resonance_hz for w in wheels])
    var = np.array(
        [
            levels[w].se_hz ** 2
            + nominal.wheels[permutation[w]].resonance_hz_se ** 2
            + wheel_scatter_hz**2
            for w in wheels
        ]
    )
    weights = 1.0 / var
    common = float(np.sum(weights * x) / np.sum(weights))
    return float(np.sum(weights * (x - common) ** 2)), common


def find_change(
    levels: Mapping[str, WheelLevel],
    nominal: Nominal,
    *,
    wheel_scatter_hz: float = WHEEL_SCATTER_HZ,
) -> Finding:
    """What the drive's levels say changed against the calibration: a swap (with its
    pattern), new tires, or nothing (too few wheels to tell, or nothing beyond the noise)."""
    identity = {w: w for w in WHEELS}
    levels_hz = {w: lv.hz for w, lv in levels.items()}
    if len([w for w in levels if w in nominal.wheels]) < len(WHEELS):
        return Finding(None, None, None, 0.0, None, 0.0, levels_hz)
    now, common = misfit(levels, nominal, identity, wheel_scatter_hz=wheel_scatter_hz)
    damping = bandwidth_change(levels, nominal)
    other_type = damping is not None and abs(damping) >= BANDWIDTH_CHANGE

    def found(kind: Literal["swap", "new_tires"] | None, best: float | None = None) -> Finding:
        confirm = kind == "new_tires" and other_type and common < -DAY_DRIFT_HZ
        return Finding(kind, None, None, now, best, common, levels_hz, damping, confirm)

    if now <= DIFFERENT_CHI2:
        return found("new_tires" if common > COMMON_RISE_HZ or other_type else None)
    fits = sorted(
        (misfit(levels, nominal, p, wheel_scatter_hz=wheel_scatter_hz)[0], name)
        for name, p in SWAP_PATTERNS.items()
    )
    best, name = fits[0]
    if best <= FITS_CHI2 and best * BETTER_BY <= now:
        return replace(found("swap", best), name=name, permutation=dict(SWAP_PATTERNS[name]))
    if common <= COMMON_RISE_HZ and (
        _one_wheel_alone(levels, nominal, wheel_scatter_hz)
        or not _some_wheel_rose(levels, nominal, wheel_scatter_hz)
    ):
        # Nothing rose: a loss, unless the damping says other tires (and then only an
        # engineer may say which).
        return replace(found("new_tires" if other_type else None, best), confirm=other_type)
    return found("new_tires", best)


def _one_wheel_alone(
    levels: Mapping[str, WheelLevel], nominal: Nominal, wheel_scatter_hz: float
) -> bool:
    """Whether the other three fit the calibration once one wheel is left out (a leak, or
    one tire changed: the detector's to judge, not a new set)."""
    for out in WHEELS:
        rest = {w: lv for w, lv in levels.items() if w != out}
        chi2, _ = misfit(rest, nominal, {w: w for w in WHEELS}, wheel_scatter_hz=wheel_scatter_hz)
        if chi2 <= FITS_CHI2 * 2 / 3:  # 2 degrees of freedom: 9.21 at 1 %; scaled alike
            return True
    return False


def _some_wheel_rose(
    levels: Mapping[str, WheelLevel], nominal: Nominal, wheel_scatter_hz: float
) -> bool:
    """Whether a wheel sits above its calibrated value by more than three standard errors and
    the day's common allowance of a tenth of a hertz: a resonance no pressure loss gives."""
    for wheel, level in levels.items():
        cal = nominal.wheels[wheel]
        sigma = float(np.sqrt(level.se_hz**2 + cal.resonance_hz_se**2 + wheel_scatter_hz**2))
        if level.hz - cal.resonance_hz > 3 * sigma + 0.1:
            return True
    return False


def reinflated(
    levels: Mapping[str, WheelLevel],
    nominal: Nominal,
    *,
    common_allowance_hz: float = DAY_DRIFT_HZ,
    wheel_scatter_hz: float = WHEEL_SCATTER_HZ,
) -> bool:
    """Whether a drive shows the calibration's tires as calibrated again: all four wheels'
    levels fit it as it is (p > 1 %) with a common shift within the day's allowance (the
    absolute test's, 0.35 Hz). After a warning, that is the tire re-inflated (or all four,
    after a cold morning): the warning may end, and the calibration stays."""
    if len([w for w in levels if w in nominal.wheels]) < len(WHEELS):
        return False
    identity = {w: w for w in WHEELS}
    chi2, common = misfit(levels, nominal, identity, wheel_scatter_hz=wheel_scatter_hz)
    return chi2 <= FITS_CHI2 and abs(common) <= common_allowance_hz


# The calibrated ring matches a drive's own pattern at some shift with at least this
# correlation (`tooth_errors._combine_with_prior`'s own test); a well-determined pattern that
# matches none is another ring. Its errors must stand this far above their standard errors.
RING_MATCH = 0.5
RING_MIN_SNR = 3.0


def ring_changed(
    tooth_errors_rad: NDArray[np.float64],
    tooth_error_std_rad: NDArray[np.float64],
    calibrated_rad: NDArray[np.float64],
) -> bool:
    """Whether a drive's tooth-error pattern shows another ABS ring (or sensor) than the
    calibration's: a pattern well determined (RMS `RING_MIN_SNR` times its standard errors)
    that lines up with no shift of the calibrated one. A tire change leaves the ring on its
    hub; this is the hub's own hardware. Another tooth count is another ABS spec, which the
    record was not learned with: not a ring to learn again (False)."""
    # Here: its module loads numba, which the web process need not.
    from app.pipeline.tooth_errors import circular_correlation

    errors = np.asarray(tooth_errors_rad, dtype=np.float64)
    std = np.asarray(tooth_error_std_rad, dtype=np.float64)
    calibrated = np.asarray(calibrated_rad, dtype=np.float64)
    if errors.size != std.size or errors.size < 2:
        raise ValueError("tooth_errors_rad and tooth_error_std_rad must be one pattern")
    if calibrated.size != errors.size:
        return False
    signal = float(np.sqrt(np.mean((errors - errors.mean()) ** 2)))
    noise = float(np.sqrt(np.mean(std**2)))
    if noise > 0 and signal < RING_MIN_SNR * noise:
        return False  # too short a drive to show its own pattern
    return float(np.max(circular_correlation(calibrated, errors))) < RING_MATCH


def permuted(nominal: Nominal, permutation: Permutation) -> Nominal:
    """The calibration after the swap: each wheel carries the nominal of the wheel its tire
    came from (its resonance and spread, its speed slope); the radius comparison (eq. 5.2)
    is not carried, since the tires' radii moved too: the caller learns it again."""
    missing = sorted(set(WHEELS) - set(permutation))
    if missing or sorted(permutation.values()) != sorted(WHEELS):
        raise ValueError(f"permutation must map each of {WHEELS} to a distinct wheel")
    wheels = {w: nominal.wheels[permutation[w]] for w in WHEELS if permutation[w] in nominal.wheels}
    return Nominal(wheels=wheels, radius=None, rolling_radius_m=nominal.rolling_radius_m)
