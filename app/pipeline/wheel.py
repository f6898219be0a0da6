"""One wheel, end to end: counter -> timestamps -> tooth errors -> corrected speed -> uniform
signal -> resonance track (the chain of Figure 5.5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.events import (
    EventTimeline,
    SegmentationConfig,
    timeline_from_counter,
    timeline_from_times,
)
from app.pipeline.interpolation import METHODS as INTERPOLATION_METHODS
from app.pipeline.interpolation import UniformSignal, speed_on_grid
from app.pipeline.interpolation import power_gain as interpolation_power_gain
from app.pipeline.tooth_errors import (
    AC_METHODS,
    ToothErrorPrior,
    estimate_tooth_errors,
)
from app.pipeline.tracking import ResonanceTrack, TrackConfig, resonance_track
from app.pipeline.version import PIPELINE_VERSION


@dataclass(frozen=True)
class WheelConfig:
    """Choices along the chain; the defaults are the product's.

    Attributes
    ----------
    fs_hz : float
        Uniform rate of the interpolated speed (section 5.3.2: 240 Hz).
    interpolation : str
        One of `app.pipeline.interpolation.METHODS`; "kernel" (Epanechnikov, d = 1/fs) as chosen
        in section 5.3.2.
    tooth_error_method : str
        "batch", "rls" or "lms" auto-calibration (the last estimate corrects the whole drive).
    min_event_rate_hz : float
        Resonance blocks need at least this many tooth events per second (speed * L / 2 pi), so
        the events sample the band well above its Nyquist rate.
    speed_profile_hz : float
        Rate of the speed profile in the result (for plots).
    max_grid_samples_per_event : float
        The uniform grid spans the valid stretches' time, so its size follows time, not data: a
        few events hours apart (a clock period typed a million times too long, a hostile file)
        would allocate gigabytes. 50 samples per event at 240 Hz is one event per 0.2 s, a
        48-tooth wheel below 1 km/h, where nothing about a tire can be seen; more is refused.
    """

    fs_hz: float = 240.0
    interpolation: str = "kernel"
    tooth_error_method: str = "batch"
    min_event_rate_hz: float = 200.0
    speed_profile_hz: float = 10.0
    max_grid_samples_per_event: float = 50.0
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    track: TrackConfig = field(default_factory=TrackConfig)

    def __post_init__(self) -> None:
        check.positive(self.fs_hz, "fs_hz")
        check.choice(self.interpolation, "interpolation", INTERPOLATION_METHODS)
        check.choice(self.tooth_error_method, "tooth_error_method", AC_METHODS)
        check.positive(self.min_event_rate_hz, "min_event_rate_hz")
        check.positive(self.speed_profile_hz, "speed_profile_hz")
        check.positive(self.max_grid_samples_per_event, "max_grid_samples_per_event")
        if self.fs_hz % self.speed_profile_hz:
            raise ValueError("speed_profile_hz must divide fs_hz")


@dataclass(frozen=True)
class WheelResult:
    """Everything the service stores and the dashboard plots for one wheel.

    Attributes
    ----------
    tooth_errors_rad, tooth_error_std_rad : ndarray, shape (teeth,)
        Estimated tooth errors (convention in `app.pipeline.tooth_errors`) and standard errors.
    resonance_t_s, resonance_hz, resonance_std_hz, resonance_speed_rad_s : ndarray
        The track: time, estimate, standard error, and mean wheel speed of each estimate.
    resonance_bandwidth_hz : ndarray
        Half-power width of each estimate's fitted peak.
    n_line_estimates : int
        Windows whose fitted peak was a narrow line (a tooth harmonic, an engine order) rather
        than a tire, and so are not in the track (`TrackConfig.min_bandwidth_hz`).
    tooth_error_prior_shift : int or None
        Where a `ToothErrorPrior` was given and found in the data, the shift that lined it up
        (see `ToothErrorEstimate.prior_shift`); None otherwise.
    speed_t_s, speed_rad_s : ndarray
        Corrected wheel speed averaged to `speed_profile_hz`, valid segments only.
    uniform : tuple of UniformSignal
        Corrected speed at `fs_hz`, one per valid segment (spectrograms are computed from it).
    timeline : EventTimeline
        Event times, valid segments and dropped stretches with reasons.
    """

    teeth: int
    tooth_errors_rad: NDArray[np.float64]
    tooth_error_std_rad: NDArray[np.float64]
    resonance_t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    resonance_std_hz: NDArray[np.float64]
    resonance_speed_rad_s: NDArray[np.float64]
    resonance_bandwidth_hz: NDArray[np.float64]
    n_line_estimates: int
    tooth_error_prior_shift: int | None
    speed_t_s: NDArray[np.float64]
    speed_rad_s: NDArray[np.float64]
    uniform: tuple[UniformSignal, ...]
    timeline: EventTimeline
    pipeline_version: str = PIPELINE_VERSION

    @property
    def n_events(self) -> int:
        return self.timeline.n_events

    @property
    def duration_s(self) -> float:
        return self.timeline.duration_s

    @property
    def valid_fraction(self) -> float:
        return self.timeline.valid_fraction


def process_wheel(
    counter: Any,
    *,
    teeth: int = 48,
    clock_period_s: float = 0.4e-6,
    counter_bits: int = 16,
    config: WheelConfig | None = None,
    tooth_error_prior: ToothErrorPrior | None = None,
) -> WheelResult:
    """Run the whole chain on one wheel's raw ABS counter values.

    Parameters
    ----------
    counter : array_like of int, shape (n_events,)
        Counter value latched at each tooth event, in time order, ``0 <= c < 2**counter_bits``.
    teeth : int
        Teeth on the ring (Table 5.2: 48 or 43).
    clock_period_s : float
        Counter clock period, seconds (0.4e-6 or 1.66e-6).
    counter_bits : int
        Counter width (16).
    config : WheelConfig, optional
    tooth_error_prior : ToothErrorPrior, optional
        This ring's tooth errors from a calibration; the estimate starts from them, so a short
        drive is corrected as well as a long one (see `estimate_tooth_errors`).

    Returns
    -------
    WheelResult

    Raises
    ------
    ValueError
        For malformed input (wrong dtype, NaN, out-of-range counter, teeth < 2, too few events)
        or a wheel without a single valid stretch; the message names the parameter.

    Examples
    --------
    >>> from app.pipeline.simulate import DriveScenario, Leg, simulate_drive
    >>> drive = simulate_drive(DriveScenario(legs=[Leg(60.0, 80.0)]), seed=3)
    >>> res = process_wheel(drive.wheels["FL"].counter, teeth=48)
    >>> res.tooth_errors_rad.shape
    (48,)
    """
    config = config or WheelConfig()
    teeth = check.integer_at_least(teeth, "teeth", 2)
    counter = check.as_int_1d(counter, "counter", min_length=2)
    _require_events(counter.size, teeth, config)
    timeline = timeline_from_counter(
        counter,
        teeth=teeth,
        clock_period_s=clock_period_s,
        counter_bits=counter_bits,
        config=config.segmentation,
    )
    return _process_timeline(timeline, teeth=teeth, config=config, prior=tooth_error_prior)


def process_wheel_times(
    time_s: Any,
    *,
    teeth: int = 48,
    config: WheelConfig | None = None,
    tooth_error_prior: ToothErrorPrior | None = None,
) -> WheelResult:
    """`process_wheel` for loggers that record tooth-event times in seconds instead of counters."""
    config = config or WheelConfig()
    teeth = check.integer_at_least(teeth, "teeth", 2)
    times = check.as_float_1d(time_s, "time_s", min_length=2)
    _require_events(times.size, teeth, config)
    timeline = timeline_from_times(times, teeth=teeth, config=config.segmentation)
    return _process_timeline(timeline, teeth=teeth, config=config, prior=tooth_error_prior)


def _require_events(n_events: int, teeth: int, config: WheelConfig) -> None:
    needed = int(np.ceil(config.segmentation.min_segment_revolutions * teeth))
    if n_events < needed:
        raise ValueError(
            f"counter has {n_events} tooth events; at least {needed} "
            f"({config.segmentation.min_segment_revolutions:g} revolutions) are needed"
        )


def _check_grid_size(timeline: EventTimeline, config: WheelConfig) -> None:
    t = timeline.t_s
    span_s = sum(float(t[seg.stop - 1] - t[seg.start]) for seg in timeline.segments)
    events = sum(seg.stop - seg.start for seg in timeline.segments)
    samples = span_s * config.fs_hz
    if samples > config.max_grid_samples_per_event * events:
        raise ValueError(
            f"the valid stretches span {span_s:,.0f} s with only {events:,} tooth events: "
            f"{samples / events:,.0f} uniform samples per event, more than the limit of "
            f"{config.max_grid_samples_per_event:g} (slower than a walk, or a wrong clock period)"
        )


def _process_timeline(
    timeline: EventTimeline,
    *,
    teeth: int,
    config: WheelConfig,
    prior: ToothErrorPrior | None,
) -> WheelResult:
    if not timeline.segments:
        reasons = sorted({d.reason for d in timeline.dropped})
        raise ValueError(
            "counter has no valid stretch of driving to process; dropped for: " + ", ".join(reasons)
        )
    _check_grid_size(timeline, config)
    estimate = estimate_tooth_errors(
        timeline.t_s,
        teeth=teeth,
        segments=timeline.segments,
        method=config.tooth_error_method,
        prior=prior,
    )
    uniform = [
        speed_on_grid(
            timeline.t_s[seg.start : seg.stop],
            estimate.tooth_errors_rad,
            first_tooth=seg.start + 1 + offset,
            fs_hz=config.fs_hz,
            method=config.interpolation,
        )
        for seg, offset in zip(timeline.segments, estimate.tooth_offsets, strict=True)
    ]
    alpha = 2 * np.pi / teeth
    track = resonance_track(
        uniform,
        config=config.track,
        min_speed_rad_s=config.min_event_rate_hz * alpha,
        input_gain=partial(interpolation_power_gain, config.interpolation, fs_hz=config.fs_hz),
    )
    speed_t, speed_v = _speed_profile(uniform, config)
    return WheelResult(
        teeth=teeth,
        tooth_errors_rad=estimate.tooth_errors_rad,
        tooth_error_std_rad=estimate.tooth_error_std_rad,
        resonance_t_s=track.t_s,
        resonance_hz=track.resonance_hz,
        resonance_std_hz=track.std_hz,
        resonance_speed_rad_s=track.speed_rad_s,
        resonance_bandwidth_hz=track.bandwidth_hz,
        n_line_estimates=track.n_lines,
        tooth_error_prior_shift=estimate.prior_shift,
        speed_t_s=speed_t,
        speed_rad_s=speed_v,
        uniform=tuple(uniform),
        timeline=timeline,
    )


def _speed_profile(
    uniform: list[UniformSignal], config: WheelConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    step = round(config.fs_hz / config.speed_profile_hz)
    times, values = [], []
    for sig in uniform:
        n = sig.values.size // step
        if n == 0:
            continue
        blocks = sig.values[: n * step].reshape(n, step)
        with np.errstate(invalid="ignore"):
            values.append(np.nanmean(blocks, axis=1) if np.isnan(blocks).any() else blocks.mean(1))
        times.append(sig.t0_s + (np.arange(n) + 0.5) * step / config.fs_hz)
    if not times:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(times), np.concatenate(values)


# The track type is part of this module's public surface for callers that build their own chain.
__all__ = [
    "PIPELINE_VERSION",
    "ResonanceTrack",
    "WheelConfig",
    "WheelResult",
    "process_wheel",
    "process_wheel_times",
]
