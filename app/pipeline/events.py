"""Tooth counters to timestamps, and the split of a wheel's events into trustworthy segments.

An ABS unit latches a free-running `counter_bits`-bit counter at every tooth edge (Algorithm 2.1);
times follow from eq. (2.13), ``t_k = C_k * T_clock``. Because the counter wraps every
``2**counter_bits`` ticks, an interval is only known modulo that period: below the minimum velocity
of eq. (2.24) the wheel may take a whole wrap or more between two teeth and the elapsed time is
ambiguous. Rather than guess, such stretches are cut out and reported, together with the other
things no later stage can repair (a repeated counter value, a jump no wheel can make, missing tooth
events).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline._kernels import interval_reasons, interval_runs, unwrap_counter

# Reasons a stretch of tooth intervals is dropped, most severe first. Each is a stable string the
# service stores and the dashboard shows.
DUPLICATE_EVENT = "duplicate_event"
BELOW_MINIMUM_SPEED = "below_minimum_speed"
MISSING_TOOTH_EVENTS = "missing_tooth_events"
IMPLAUSIBLE_JUMP = "implausible_jump"
TOO_SHORT = "too_short"


@dataclass(frozen=True)
class SegmentationConfig:
    """How suspicious a tooth interval must look before it is dropped.

    Attributes
    ----------
    max_wrap_fraction : float
        An interval longer than this fraction of the counter period is ambiguous: a speed change of
        a factor ``1 / max_wrap_fraction`` within a tooth would already hide a whole wrap. 0.5 means
        the data is trusted down to twice the minimum velocity of eq. (2.24).
    max_relative_change : float
        An interval that differs from *both* neighbours by more than this fraction is implausible.
        Tooth errors (< 1 % of the tooth angle) and torsional vibration (a few %) stay far below;
        no wheel decelerates by 30 % within one tooth (> 10^4 rad/s^2 at highway speed).
    missing_tooth_tolerance : float
        An implausible interval, between two good ones, within this relative distance of n = 2 ..
        ``max_missing_teeth + 1`` times its neighbours is read as n - 1 missing tooth events,
        which shifts the tooth numbering. Tooth errors and vibration keep a true multiple within
        ~3 %; a wrapped reading after a sudden stop can land there by chance, which is why the
        tooth-error estimate re-checks every segment's numbering against the others.
    max_missing_teeth : int
        More consecutive lost events than this are not believed (the interval is implausible).
        At most 1000 (a ring has far fewer teeth; the count is kept in 16 bits).
    min_segment_revolutions : float
        Shorter valid stretches are dropped: the centred revolution of eq. (2.37) needs a
        revolution of context on either side.
    """

    max_wrap_fraction: float = 0.5
    max_relative_change: float = 0.3
    missing_tooth_tolerance: float = 0.05
    max_missing_teeth: int = 3
    min_segment_revolutions: float = 4.0

    def __post_init__(self) -> None:
        check.in_open_interval(self.max_wrap_fraction, "max_wrap_fraction", 0.0, 1.0)
        check.in_open_interval(self.max_relative_change, "max_relative_change", 0.0, 1.0)
        check.in_open_interval(self.missing_tooth_tolerance, "missing_tooth_tolerance", 0.0, 0.5)
        check.integer_at_least(self.max_missing_teeth, "max_missing_teeth", 1)
        if self.max_missing_teeth > 1000:
            raise ValueError(
                f"max_missing_teeth must be at most 1000, got {self.max_missing_teeth}"
            )
        check.positive(self.min_segment_revolutions, "min_segment_revolutions")


@dataclass(frozen=True)
class Segment:
    """Events ``start .. stop - 1`` of the input, with no dropped interval between them.

    ``tooth_offset`` counts the tooth events found missing before this segment, so the physical
    tooth of the interval that ends at input event ``k`` is ``(k + tooth_offset) % teeth``.
    """

    start: int
    stop: int
    tooth_offset: int

    @property
    def n_events(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class DroppedStretch:
    """Tooth intervals ending at events ``first_event .. last_event`` (inclusive) were dropped.

    ``duration_s`` is a lower bound where the counter may have wrapped unseen.
    """

    first_event: int
    last_event: int
    reason: str
    duration_s: float


@dataclass(frozen=True)
class EventTimeline:
    """Per-event times and the valid segments of one wheel.

    ``t_s[k]`` is the time of input event k since event 0. Across an ambiguous stretch it advances
    by the smallest interval consistent with the counter, so later times are lower bounds of the
    true elapsed time; within a segment all differences are exact up to the clock quantization
    of eq. (2.16).
    """

    t_s: NDArray[np.float64]
    segments: tuple[Segment, ...]
    dropped: tuple[DroppedStretch, ...]

    @property
    def n_events(self) -> int:
        return int(self.t_s.size)

    @property
    def valid_duration_s(self) -> float:
        return float(sum(self.t_s[s.stop - 1] - self.t_s[s.start] for s in self.segments))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0

    @property
    def valid_fraction(self) -> float:
        """Share of the drive's (lower-bound) duration covered by valid segments."""
        total = self.duration_s
        return self.valid_duration_s / total if total > 0 else 0.0


def minimum_speed_rad_s(*, teeth: int, clock_period_s: float, counter_bits: int) -> float:
    """Minimum angular velocity for an unambiguous counter, eq. (2.24).

    >>> round(minimum_speed_rad_s(teeth=48, clock_period_s=0.4e-6, counter_bits=16), 2)
    4.99
    """
    teeth = check.integer_at_least(teeth, "teeth", 2)
    clock_period_s = check.positive(clock_period_s, "clock_period_s")
    counter_bits = check.integer_at_least(counter_bits, "counter_bits", 2)
    return 2 * np.pi / (teeth * 2.0**counter_bits * clock_period_s)


def timeline_from_counter(
    counter: Any,
    *,
    teeth: int,
    clock_period_s: float,
    counter_bits: int = 16,
    config: SegmentationConfig | None = None,
) -> EventTimeline:
    """Unwrap raw tooth counters into times, eq. (2.13), and find the valid segments.

    Parameters
    ----------
    counter : array_like of int, shape (n_events,)
        Latched counter value at each tooth event, in logging order; ``0 <= c < 2**counter_bits``.
    teeth : int
        Teeth on the toothed ring, L (>= 2).
    clock_period_s : float
        Counter clock period T_clock, seconds.
    counter_bits : int
        Counter width; the counter wraps at ``2**counter_bits`` (eq. 2.23).
    config : SegmentationConfig, optional

    Returns
    -------
    EventTimeline

    Raises
    ------
    ValueError
        If any argument is malformed or a counter value is outside ``[0, 2**counter_bits)``.
    """
    config = config or SegmentationConfig()
    teeth = check.integer_at_least(teeth, "teeth", 2)
    clock_period_s = check.positive(clock_period_s, "clock_period_s")
    counter_bits = check.integer_at_least(counter_bits, "counter_bits", 2)
    if counter_bits > 62:
        raise ValueError(f"counter_bits must be <= 62, got {counter_bits}")
    counter = check.as_int_1d(counter, "counter", min_length=2)
    period = 1 << counter_bits
    low, high = int(counter.min()), int(counter.max())
    if low < 0 or high >= period:
        bad = int(np.flatnonzero((counter < 0) | (counter >= period))[0])
        raise ValueError(
            f"counter must lie in [0, 2**counter_bits) = [0, {period}); "
            f"event {bad} has {int(counter[bad])}"
        )

    t_s, interval_ticks = unwrap_counter(counter, period, clock_period_s)
    segments, dropped = _segment(
        interval_ticks,
        t_s,
        teeth=teeth,
        max_interval=config.max_wrap_fraction * period,
        config=config,
    )
    return EventTimeline(t_s=t_s, segments=segments, dropped=dropped)


def timeline_from_times(
    time_s: Any,
    *,
    teeth: int,
    min_speed_rad_s: float = 1.0,
    config: SegmentationConfig | None = None,
) -> EventTimeline:
    """The same as `timeline_from_counter` for loggers that already write times in seconds.

    Without a counter there is no wrap ambiguity; an interval slower than `min_speed_rad_s` is a
    standstill and is dropped with the same reason, so both inputs give comparable segments.
    """
    config = config or SegmentationConfig()
    teeth = check.integer_at_least(teeth, "teeth", 2)
    min_speed_rad_s = check.positive(min_speed_rad_s, "min_speed_rad_s")
    t_in = check.as_float_1d(time_s, "time_s", min_length=2)
    intervals = np.diff(t_in)
    if (intervals < 0).any():
        bad = int(np.flatnonzero(intervals < 0)[0]) + 1
        raise ValueError(f"time_s must be non-decreasing; event {bad} goes back in time")
    t_s = t_in - t_in[0]
    segments, dropped = _segment(
        intervals,
        t_s,
        teeth=teeth,
        max_interval=2 * np.pi / teeth / min_speed_rad_s,
        config=config,
    )
    return EventTimeline(t_s=t_s, segments=segments, dropped=dropped)


def _segment(
    intervals: NDArray[Any],
    t_s: NDArray[np.float64],
    *,
    teeth: int,
    max_interval: float,
    config: SegmentationConfig,
) -> tuple[tuple[Segment, ...], tuple[DroppedStretch, ...]]:
    """Flag bad intervals, then cut the events into runs of good ones."""
    # One reason code per interval: 0 good, then the module-level reasons in severity order.
    reason, missing_teeth = interval_reasons(
        intervals,
        float(max_interval),
        config.max_relative_change,
        config.missing_tooth_tolerance,
        config.max_missing_teeth,
    )
    codes = (None, DUPLICATE_EVENT, BELOW_MINIMUM_SPEED, MISSING_TOOTH_EVENTS, IMPLAUSIBLE_JUMP)

    # Interval j ends at event j + 1. A run of good intervals [j0, j1) spans events [j0, j1 + 1).
    starts, stops, missing_before, worst = interval_runs(reason, missing_teeth)
    min_events = max(int(np.ceil(config.min_segment_revolutions * teeth)), 2 * teeth + 2)
    dropped: list[DroppedStretch] = []
    segments: list[Segment] = []
    for j0, j1, offset, code in zip(
        starts.tolist(), stops.tolist(), missing_before.tolist(), worst.tolist(), strict=True
    ):
        if code > 0:
            dropped.append(
                DroppedStretch(
                    first_event=j0 + 1,
                    last_event=j1,
                    reason=codes[code] or "",
                    duration_s=float(t_s[j1] - t_s[j0]),
                )
            )
            continue
        start, stop = j0, j1 + 1
        if stop - start < min_events:
            dropped.append(
                DroppedStretch(
                    first_event=start + 1,
                    last_event=stop - 1,
                    reason=TOO_SHORT,
                    duration_s=float(t_s[stop - 1] - t_s[start]),
                )
            )
            continue
        segments.append(Segment(start=start, stop=stop, tooth_offset=offset))
    dropped.sort(key=lambda d: d.first_event)
    return tuple(segments), tuple(dropped)
