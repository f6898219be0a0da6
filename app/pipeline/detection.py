"""Pressure-loss detection: judge drives against each tire's learned nominal
(`app.pipeline.nominal`), with sequential tests that carry their state from drive to drive.

An indirect TPMS cannot measure pressure; it learns each tire's resonance at a known-good
pressure (the driver's "calibrate" button, section 5.3.4) and warns when a wheel falls away from
it. What moves a wheel's resonance track, and how the detector tells them apart:

* **Noise.** Each estimate has a standard error (the Fisher information of its fit, ~0.2 Hz).
  Neighbouring estimates share 4 of their 5 blocks (`TrackConfig`: 2-s blocks, 10-s window), so
  their errors are correlated: a sum over n estimates carries the information of n / 5. Every
  log-likelihood step is weighted by 1 / `estimates_per_window` for that reason; without it a
  CUSUM counts the same evidence five times and raises false alarms on every mildly bad minute.
* **Speed.** The resonance depends a little on speed. The nominal carries a slope where its
  drives spanned enough speeds to show one; otherwise the slope's uncertainty widens the
  allowance with the distance from the calibrated speed.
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

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from enum import StrEnum
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.nominal import Nominal, WheelNominal
from app.pipeline.tracks import RADIUS_SIGN, DriveTracks, WheelTrack, radius_epsilon
from app.pipeline.vehicle import WHEELS, speed_kmh


class Status(StrEnum):
    """A wheel's (or a drive's) judgement; the API and the pages use these strings."""

    OK = "ok"
    WARNING = "warning"
    UNKNOWN = "unknown"  # too few estimates to judge
    UNCALIBRATED = "uncalibrated"  # nothing to judge against


OK, WARNING, UNKNOWN, UNCALIBRATED = Status.OK, Status.WARNING, Status.UNKNOWN, Status.UNCALIBRATED

# Bumped whenever `DetectorState.after` or its stored arrays change meaning: every stored state
# is then judged again (it is part of `DetectionConfig.key`).
DETECTOR_STATE_VERSION = 2  # 2: the seasonal allowance (`DetectorState.seasonal_hz`)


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
    recovered_fraction : float
        A wheel that warned is said to have recovered when both its statistics are below this
        fraction of `threshold` (the evidence has gone; the warning still stands).
    seasonal_rate_hz_per_day, seasonal_cap_hz : float
        The absolute test's reference follows the common mode of the drives (all four tires
        together: temperature over the seasons) by at most this much per calendar day, and
        this much in all. A season moves it ~1 Hz in 8 weeks (0.02 Hz a day); a slow leak
        loses 1 psi a day or more (3 %, 0.3 Hz a day), six times the rate allowed, and a leak
        in one tire moves the common mode by a quarter of that while the relative test sees
        it whole. The cap keeps the diffusion test's 20 % (2 Hz, all four) warned: 1 Hz
        followed plus the 0.35 Hz allowance leaves it 0.65 Hz beyond. 0: no following.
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
    recovered_fraction: float = 0.1
    seasonal_rate_hz_per_day: float = 0.05
    seasonal_cap_hz: float = 1.0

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
            "recovered_fraction",
        ):
            check.positive(getattr(self, name), name)
        for name in ("seasonal_rate_hz_per_day", "seasonal_cap_hz"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def key(self) -> str:
        """Names these settings and the fold's rules (`DETECTOR_STATE_VERSION`): states stored
        under one key are valid exactly for the detector it names.

        >>> DetectionConfig().key == DetectionConfig().key != DetectionConfig(threshold=9).key
        True
        """
        fields = ",".join(f"{name}={value!r}" for name, value in sorted(asdict(self).items()))
        digest = hashlib.sha256(f"{DETECTOR_STATE_VERSION};{fields}".encode()).hexdigest()
        return f"{DETECTOR_STATE_VERSION}-{digest[:16]}"


@dataclass(frozen=True)
class Alarm:
    """When a test first reached its threshold: the drive (index in the judged sequence),
    seconds into that drive, and seconds of the whole sequence."""

    drive_index: int
    at_s: float
    cumulative_s: float


@dataclass(frozen=True)
class CusumResult:
    """The result of one sequential test of one wheel: its deviation over the recent driving
    (Hz, or eps for the radius), that deviation's standard error, the CUSUM statistic at the end
    and its peak, the alarm (when the statistic first reached the threshold), and the number of
    steps behind it."""

    deviation: float | None
    deviation_std: float | None
    statistic: float
    peak: float
    alarm: Alarm | None
    n: int

    @classmethod
    def empty(cls) -> CusumResult:
        return cls(None, None, 0.0, 0.0, None, 0)


@dataclass(frozen=True)
class WheelVerdict:
    """A wheel's judgement.

    `deviation_hz` is the absolute deviation from the calibrated nominal (speed-adjusted) over
    the recent driving; `warning` the earlier of the absolute and the (fused) relative alarm,
    and `warned_by` which of the two it was. `recovered`: the warning stands (it latches until
    the next calibration) but both statistics have fallen below `recovered_fraction` of the
    threshold, as when the tire was re-inflated. `radius` is the wheel-radius test's evidence
    (eq. 5.2): reported, fused into the relative test as confirmation, never a verdict on its
    own, because it cannot tell FL from RR; its `alarm` says only where it alone would have
    crossed the threshold.
    """

    status: Status
    deviation_hz: float | None
    deviation_std_hz: float | None
    warning: Alarm | None
    absolute: CusumResult
    relative: CusumResult
    radius: CusumResult | None
    n_estimates: int
    warned_by: Literal["absolute", "relative"] | None = None
    recovered: bool = False


@dataclass(frozen=True)
class Assessment:
    status: Status
    wheels: dict[str, WheelVerdict]
    driving_s: float
    common_mode_hz: float | None
    threshold: float
    seasonal_hz: float = 0.0  # the common-mode drift the absolute test follows now


def _empty() -> NDArray[np.float64]:
    return np.zeros(0)


@dataclass(frozen=True, eq=False)
class CusumState:
    """One sequential test of one wheel after the driving judged so far: the CUSUM statistic,
    its peak, its first alarm and its number of steps; and the steps that may still fall in the
    recent driving its deviation is the mean of (their cumulative time, deviation and variance),
    at most `DetectionConfig.recent_s` of them. Small and bounded, whatever the history."""

    statistic: float = 0.0
    peak: float = 0.0
    alarm: Alarm | None = None
    n: int = 0
    recent_t_s: NDArray[np.float64] = field(default_factory=_empty)
    recent_deviation: NDArray[np.float64] = field(default_factory=_empty)
    recent_variance: NDArray[np.float64] = field(default_factory=_empty)

    def after(
        self,
        steps: _DriveSteps,
        *,
        drive_index: int,
        offset_s: float,
        end_s: float,
        config: DetectionConfig,
    ) -> CusumState:
        """The state once drive `drive_index`'s steps (`offset_s` into the judged driving,
        which now ends at `end_s`) have been added, in their time order."""
        if steps.t_s.size == 0:
            return self
        order = np.argsort(steps.t_s, kind="stable")
        t_drive = steps.t_s[order]
        t = offset_s + t_drive
        # Page's recursion from where the last drive left it: g = C - min(0, min C), C = g0 + sum.
        c = self.statistic + np.cumsum(steps.step[order])
        stat = c - np.minimum(np.minimum.accumulate(c), 0.0)
        alarm = self.alarm
        hit = np.flatnonzero(stat >= config.threshold)
        if alarm is None and hit.size:
            alarm = Alarm(
                drive_index=drive_index,
                at_s=round(float(t_drive[hit[0]]), 1),
                cumulative_s=round(float(t[hit[0]]), 1),
            )
        t_all = np.concatenate((self.recent_t_s, t))
        dev_all = np.concatenate((self.recent_deviation, steps.deviation[order]))
        var_all = np.concatenate((self.recent_variance, steps.variance[order]))
        # Later drives only move the cut later, so what is cut now is never recent again.
        keep = t_all >= _recent_from(t_all, end_s, config)
        return CusumState(
            statistic=float(stat[-1]),
            peak=max(self.peak, float(stat.max())),
            alarm=alarm,
            n=self.n + int(t.size),
            recent_t_s=t_all[keep],
            recent_deviation=dev_all[keep],
            recent_variance=var_all[keep],
        )

    def to_arrays(self, prefix: str) -> dict[str, NDArray]:
        alarm = self.alarm
        return {
            f"{prefix}.scalars": np.array([self.statistic, self.peak, float(self.n)]),
            f"{prefix}.alarm": np.array(
                [] if alarm is None else [alarm.drive_index, alarm.at_s, alarm.cumulative_s]
            ),
            f"{prefix}.recent": np.stack(
                (self.recent_t_s, self.recent_deviation, self.recent_variance)
            ),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray], prefix: str) -> CusumState:
        statistic, peak, n = arrays[f"{prefix}.scalars"].tolist()
        alarm = arrays[f"{prefix}.alarm"].tolist()
        t_s, deviation, variance = arrays[f"{prefix}.recent"]
        return cls(
            statistic=statistic,
            peak=peak,
            alarm=Alarm(int(alarm[0]), alarm[1], alarm[2]) if alarm else None,
            n=int(n),
            recent_t_s=t_s.copy(),
            recent_deviation=deviation.copy(),
            recent_variance=variance.copy(),
        )

    def result(self, end_s: float, *, overlap: float, config: DetectionConfig) -> CusumResult:
        """The test's result at the end (`end_s`) of the judged driving."""
        if self.n == 0:
            return CusumResult.empty()
        recent = self.recent_t_s >= _recent_from(self.recent_t_s, end_s, config)
        n = int(recent.sum())
        mean = float(np.mean(self.recent_deviation[recent]))
        std = float(np.sqrt(np.mean(self.recent_variance[recent]) * min(1.0, overlap / n)))
        return CusumResult(mean, std, self.statistic, self.peak, self.alarm, self.n)


def _recent_from(t_s: NDArray[np.float64], end_s: float, config: DetectionConfig) -> float:
    """Where the recent driving starts: `recent_s` before the end (or before the last step,
    where a drive's last estimates are dated after its end)."""
    return min(end_s, float(t_s.max())) - config.recent_s


@dataclass(frozen=True)
class _DriveSteps:
    """One test's steps on one drive: time in the drive (s), LLR step, deviation, variance."""

    t_s: NDArray[np.float64]
    step: NDArray[np.float64]
    deviation: NDArray[np.float64]
    variance: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class WheelState:
    """A wheel's three tests after the driving judged so far; `radius` is None until a drive
    had the four wheels eq. (5.2) needs."""

    absolute: CusumState = field(default_factory=CusumState)
    relative: CusumState = field(default_factory=CusumState)
    radius: CusumState | None = None


@dataclass(frozen=True, eq=False)
class DetectorState:
    """The detector after `drives` drives judged as one cumulative drive of `driving_s` seconds,
    as a car carries it across ignition cycles: fold drives in with `after`, read the verdict
    with `assessment`. `assess` is that fold from the start; a vehicle's stored state after
    each drive lets the next drive continue it without reading any earlier track."""

    drives: int = 0
    driving_s: float = 0.0
    wheels: dict[str, WheelState] = field(default_factory=dict)
    # The common-mode drift the absolute test follows (`DetectionConfig.seasonal_*`), Hz, and
    # the calendar day (days since 1970) of the drive it last followed; None: none dated yet.
    seasonal_hz: float = 0.0
    seasonal_day: float | None = None

    def after(
        self,
        drive: DriveTracks,
        nominal: Nominal,
        config: DetectionConfig | None = None,
        *,
        driven_day: float | None = None,
    ) -> DetectorState:
        """The state once `drive` (the next drive in time order) has been judged. `driven_day`
        (when it was driven, days since 1970) lets the seasonal allowance follow its common
        mode; an undated drive leaves the allowance where it is."""
        config = config or DetectionConfig()
        end_s = self.driving_s + max((t.end_s for t in drive.values()), default=0.0)
        absolute, relative, radius = _drive_steps(
            drive, nominal, config, seasonal_hz=self.seasonal_hz
        )

        def advance(state: CusumState, steps: _DriveSteps | None) -> CusumState:
            if steps is None:
                return state
            return state.after(
                steps,
                drive_index=self.drives,
                offset_s=self.driving_s,
                end_s=end_s,
                config=config,
            )

        wheels = {}
        for wheel in sorted(set(self.wheels) | set(drive), key=WHEELS.index):
            old = self.wheels.get(wheel, WheelState())
            rad = radius.get(wheel)
            wheels[wheel] = WheelState(
                absolute=advance(old.absolute, absolute.get(wheel)),
                relative=advance(old.relative, relative.get(wheel)),
                radius=old.radius if rad is None else advance(old.radius or CusumState(), rad),
            )
        seasonal_hz, seasonal_day = self._seasonal(absolute, wheels, config, driven_day)
        return DetectorState(
            drives=self.drives + 1,
            driving_s=end_s,
            wheels=wheels,
            seasonal_hz=seasonal_hz,
            seasonal_day=seasonal_day,
        )

    def _seasonal(
        self,
        absolute: Mapping[str, _DriveSteps],
        wheels: Mapping[str, WheelState],
        config: DetectionConfig,
        driven_day: float | None,
    ) -> tuple[float, float | None]:
        """The allowance after this drive: toward the drive's common mode (the mean of its
        wheels' mean deviations), at most `seasonal_rate_hz_per_day` per day since the last
        drive it followed, within ±`seasonal_cap_hz`. Only a drive of four wheels judged and
        no warning standing moves it: a loss must never be followed into the allowance."""
        if driven_day is None or config.seasonal_rate_hz_per_day == 0:
            return self.seasonal_hz, self.seasonal_day
        means = [
            float(np.mean(s.deviation))
            for s in absolute.values()
            if s.deviation.size >= config.min_estimates
        ]
        warned = any(w.absolute.alarm or w.relative.alarm for w in wheels.values())
        if len(means) < len(WHEELS) or warned:
            started = self.seasonal_day if self.seasonal_day is not None else driven_day
            return self.seasonal_hz, started
        if self.seasonal_day is None:
            return self.seasonal_hz, driven_day  # the first dated drive: the clock starts
        reach = config.seasonal_rate_hz_per_day * max(driven_day - self.seasonal_day, 0.0)
        move = float(np.clip(np.mean(means) - self.seasonal_hz, -reach, reach))
        cap = config.seasonal_cap_hz
        return float(np.clip(self.seasonal_hz + move, -cap, cap)), driven_day

    def to_arrays(self) -> dict[str, NDArray]:
        """The state as named arrays (to store it; `from_arrays` reads it back exactly)."""
        arrays = {
            "drives": np.array([self.drives, self.driving_s]),
            "seasonal": np.array(
                [self.seasonal_hz] + ([] if self.seasonal_day is None else [self.seasonal_day])
            ),
        }
        for wheel, state in self.wheels.items():
            arrays |= state.absolute.to_arrays(f"{wheel}.absolute")
            arrays |= state.relative.to_arrays(f"{wheel}.relative")
            if state.radius is not None:
                arrays |= state.radius.to_arrays(f"{wheel}.radius")
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray]) -> DetectorState:
        drives, driving_s = arrays["drives"].tolist()
        seasonal = arrays["seasonal"].tolist() if "seasonal" in arrays else [0.0]
        present = {name.split(".")[0] for name in arrays if name not in ("drives", "seasonal")}
        wheels = {
            wheel: WheelState(
                absolute=CusumState.from_arrays(arrays, f"{wheel}.absolute"),
                relative=CusumState.from_arrays(arrays, f"{wheel}.relative"),
                radius=CusumState.from_arrays(arrays, f"{wheel}.radius")
                if f"{wheel}.radius.scalars" in arrays
                else None,
            )
            for wheel in sorted(present, key=WHEELS.index)
        }
        return cls(
            drives=int(drives),
            driving_s=driving_s,
            wheels=wheels,
            seasonal_hz=seasonal[0],
            seasonal_day=seasonal[1] if len(seasonal) > 1 else None,
        )

    def assessment(self, nominal: Nominal, config: DetectionConfig | None = None) -> Assessment:
        """The verdict on the driving judged so far."""
        config = config or DetectionConfig()
        verdicts = {
            w: _verdict(w, state, nominal, config, self.driving_s)
            for w, state in self.wheels.items()
        }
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
            driving_s=round(self.driving_s, 1),
            common_mode_hz=round(float(np.mean(devs)), 3) if devs else None,
            threshold=config.threshold,
            seasonal_hz=round(self.seasonal_hz, 3),
        )


def calendar_day(when: datetime) -> float:
    """Days since 1970 (UTC; a naive time is UTC): the seasonal allowance's clock."""
    aware = when.replace(tzinfo=UTC) if when.tzinfo is None else when
    return aware.timestamp() / 86_400.0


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
    state = DetectorState()
    for drive in drives:
        state = state.after(drive, nominal, config)
    return state.assessment(nominal, config)


def first_warnings_s(
    drive: DriveTracks, nominal: Nominal, configs: Sequence[DetectionConfig]
) -> list[dict[str, float | None]]:
    """When one drive, judged on its own, first warns on each of its wheels (s into the
    drive; None: it does not) under each of `configs`: the times
    ``DetectorState().after(drive, nominal, config).assessment(nominal, config)`` gives, for
    a grid of settings at a fraction of the cost. Eq. (5.2)'s wheel-speed comparison, which
    no tunable setting changes, is made once for all; each setting's steps are its own (the
    threshold caps a step too, `_llr_step`), and only the first crossing of each test is
    looked for, not a whole verdict."""
    for i, config in enumerate(configs):
        if not isinstance(config, DetectionConfig):
            raise TypeError(f"configs[{i}] must be a DetectionConfig, got {type(config).__name__}")
    epsilons: dict[tuple[float, float], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    out = []
    for config in configs:
        absolute, relative, _ = _drive_steps(drive, nominal, config, epsilons)
        warned: dict[str, float | None] = dict.fromkeys(drive)
        for tests in (absolute, relative):
            for wheel, steps in tests.items():
                at = _first_alarm_s(steps, config.threshold)
                earlier = warned[wheel]
                if at is not None and (earlier is None or at < earlier):
                    warned[wheel] = at
        out.append(warned)
    return out


def _first_alarm_s(steps: _DriveSteps, threshold: float) -> float | None:
    """When a test's statistic, from 0, first reaches `threshold`; as `CusumState.after`
    dates an alarm."""
    order = np.argsort(steps.t_s, kind="stable")
    hit = np.flatnonzero(cusum(steps.step[order]) >= threshold)
    return round(float(steps.t_s[order][hit[0]]), 1) if hit.size else None


def _drive_steps(
    drive: DriveTracks,
    nominal: Nominal,
    config: DetectionConfig,
    epsilons: dict[tuple[float, float], tuple[NDArray[np.float64], NDArray[np.float64]]]
    | None = None,
    *,
    seasonal_hz: float = 0.0,
) -> tuple[dict[str, _DriveSteps], dict[str, _DriveSteps], dict[str, _DriveSteps]]:
    """One drive's steps of each wheel's absolute, (fused) relative and wheel-radius test.
    `epsilons` keeps eq. (5.2)'s comparison across calls on the same drive. The absolute test
    judges the deviation beyond the `seasonal_hz` it follows; the deviation it reports is
    from the calibration."""
    weight = 1.0 / config.estimates_per_window
    half_window = config.window_s / 2
    absolute, relative, radius = {}, {}, {}
    grid: dict[str, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]] = {}
    for wheel, track in drive.items():
        cal = nominal.wheels.get(wheel)
        if cal is None or track.t_s.size == 0:
            continue
        dev, std, allowance = _deviation(track, cal, nominal.rolling_radius_m, config)
        info_t = track.t_s + half_window  # when the estimate's data is all in
        step = _llr_step(
            dev - seasonal_hz, std, allowance, config.absolute_shift_hz, config, weight
        )
        absolute[wheel] = _DriveSteps(info_t, step, dev, std**2)
        bins = np.rint((track.t_s - config.block_s / 2) / config.block_s).astype(np.int64)
        grid[wheel] = (bins, dev, std**2)
    rad = _radius_steps(drive, nominal, config, {} if epsilons is None else epsilons)
    for wheel, (bins, dev, var, step) in _relative(grid, nominal, config, weight).items():
        info_t = np.asarray((bins + 0.5) * config.block_s + half_window, dtype=np.float64)
        extra = np.zeros(step.size)
        if rad is not None and config.fuse_radius:
            rad_bins, rad_step = rad[0], rad[1][wheel]
            pos = np.clip(np.searchsorted(rad_bins, bins), 0, rad_bins.size - 1)
            r = np.where(rad_bins[pos] == bins, rad_step[pos], 0.0)
            # Confirmation only: never more than the resonance evidence, never alone.
            extra = np.clip(r, 0.0, np.maximum(step, 0.0))
        relative[wheel] = _DriveSteps(info_t, step + extra, dev, var)
    if rad is not None:
        rad_bins, rad_steps, eps_dev, eps_var = rad
        t = np.asarray((rad_bins + 0.5) * config.block_s, dtype=np.float64)
        for wheel, steps in rad_steps.items():
            signed = np.asarray(RADIUS_SIGN[wheel] * eps_dev, dtype=np.float64)
            radius[wheel] = _DriveSteps(t, steps, signed, eps_var)
    return absolute, relative, radius


def _verdict(
    wheel: str, state: WheelState, nominal: Nominal, config: DetectionConfig, end_s: float
) -> WheelVerdict:
    """A wheel's verdict from its tests at the end of the judged driving."""
    if wheel not in nominal.wheels:
        empty = CusumResult.empty()
        return WheelVerdict(UNCALIBRATED, None, None, None, empty, empty, None, 0)
    h, overlap = config.threshold, config.estimates_per_window
    a = state.absolute.result(end_s, overlap=overlap, config=config)
    rel = state.relative.result(end_s, overlap=overlap, config=config)
    rad_test = (
        None if state.radius is None else state.radius.result(end_s, overlap=1.0, config=config)
    )
    tests: tuple[tuple[Alarm | None, Literal["absolute", "relative"]], ...] = (
        (a.alarm, "absolute"),
        (rel.alarm, "relative"),
    )
    alarms = [(alarm, name) for alarm, name in tests if alarm is not None]
    # The earlier alarm; on a tie the absolute test's (min keeps the first of equals).
    warning, warned_by = (
        min(alarms, key=lambda pair: pair[0].cumulative_s) if alarms else (None, None)
    )
    if warning is not None:
        status = WARNING
    elif a.n < config.min_estimates:
        status = UNKNOWN
    else:
        status = OK
    return WheelVerdict(
        status=status,
        deviation_hz=None if a.deviation is None else round(a.deviation, 3),
        deviation_std_hz=None if a.deviation_std is None else round(a.deviation_std, 3),
        warning=warning,
        absolute=a,
        relative=rel,
        radius=rad_test,
        n_estimates=a.n,
        warned_by=warned_by,
        recovered=warning is not None
        and max(a.statistic, rel.statistic) < config.recovered_fraction * h,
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
    drive: DriveTracks,
    nominal: Nominal,
    config: DetectionConfig,
    epsilons: dict[tuple[float, float], tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> tuple[NDArray[np.int64], dict[str, NDArray[np.float64]], NDArray, NDArray] | None:
    """Per 2-s block: the LLR step each wheel's loss would get from eq. (5.2)'s eps."""
    if nominal.radius is None:
        return None
    min_rad_s = config.min_speed_kmh / 3.6 / nominal.rolling_radius_m
    key = (config.block_s, min_rad_s)
    if key not in epsilons:
        epsilons[key] = radius_epsilon(drive, block_s=config.block_s, min_speed_rad_s=min_rad_s)
    t, eps = epsilons[key]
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
