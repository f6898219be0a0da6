"""Does the declared ABS spec fit the data? The tooth count from the data itself, and the clock.

A drive processed with the wrong spec does not fail: it just gives wrong numbers. A ring declared
with 43 teeth that has 48 leaves its tooth-error harmonics in the "corrected" speed, and a clock
period 4x too long shrinks every frequency 4x, so the resonance leaves the band. Both can be seen
in the data:

* **Teeth.** The tooth-error pattern repeats once per revolution (section 2.2.3), so the tooth
  intervals repeat with a period of L events whatever the speed and the clock. Folding the
  log-intervals at each candidate period and measuring the share of their variance the folded
  pattern explains finds L (and its multiples; the smallest strong one is L).
* **Clock.** A clock period that is wrong by a factor c scales every speed by 1/c and every
  frequency by 1/c. No single number in the data pins the clock, but the tire does: its torsional
  mode sits near 40-50 Hz on every car. So when the declared spec gives (almost) no resonance
  estimates, or speeds no car drives, the chain is run again on a slice of the drive with other
  candidate specs (Table 5.2, the lab's other vehicles, the tooth count found in the data), and
  the one that finds a tire at plausible speeds is named.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.events import EventTimeline
from app.pipeline.tracking import TrackConfig
from app.pipeline.vehicle import KNOWN_SPECS, AbsSpec, speed_kmh
from app.pipeline.wheel import WheelResult, process_wheel


# Table 5.2: the specs every lab has seen; the service adds its own vehicles' specs.
@dataclass(frozen=True)
class SpecCheckConfig:
    """When a spec is called wrong.

    Attributes
    ----------
    max_teeth : int
        Largest tooth count searched (rings have 29-100 teeth).
    max_intervals : int
        Intervals of the longest valid segment used for the tooth count (a few hundred
        revolutions are plenty).
    min_pattern_strength : float
        Share of the interval variance the best period must explain, beyond chance, to count as
        a pattern at all (tooth errors explain ~0.9 of it at steady speed).
    declared_share : float
        The declared tooth count is called wrong when its period explains less than this share
        of what the best period explains.
    min_estimate_fraction : float
        Below this share of valid driving with a resonance estimate (and at speeds where there
        should be one), the clock is suspect.
    plausible_speed_kmh : (float, float)
        Median speed of a test drive's valid driving that any clock may give.
    slice_s : float
        Seconds of valid driving each candidate spec is tried on.
    """

    max_teeth: int = 120
    max_intervals: int = 30_000
    min_pattern_strength: float = 0.2
    declared_share: float = 0.5
    min_estimate_fraction: float = 0.2
    plausible_speed_kmh: tuple[float, float] = (5.0, 250.0)
    slice_s: float = 60.0


@dataclass(frozen=True)
class ToothPattern:
    """How strongly the tooth intervals of one wheel repeat.

    `teeth` is the smallest period whose folded pattern explains nearly as much as the best one
    (None when nothing repeats beyond chance); `strength[p]` is the share of the log-interval
    variance explained by period p, less the share chance alone would explain.
    """

    teeth: int | None
    strength: NDArray[np.float64]

    def strength_at(self, teeth: int) -> float:
        return float(self.strength[teeth]) if 0 <= teeth < self.strength.size else 0.0


def tooth_pattern(
    timeline: EventTimeline, *, config: SpecCheckConfig | None = None
) -> ToothPattern:
    """Find the period (in tooth events) at which a wheel's tooth intervals repeat.

    Parameters
    ----------
    timeline : EventTimeline
        One wheel's events; only its longest valid segment is used, where the numbering is sure.
    config : SpecCheckConfig, optional

    Returns
    -------
    ToothPattern
    """
    config = config or SpecCheckConfig()
    max_teeth = check.integer_at_least(config.max_teeth, "config.max_teeth", 3)
    strength = np.zeros(max_teeth + 1)
    if not timeline.segments:
        return ToothPattern(None, strength)
    seg = max(timeline.segments, key=lambda s: s.n_events)
    t = timeline.t_s[seg.start : seg.stop][: config.max_intervals + 1]
    dt = np.diff(t)
    window = 2 * max_teeth + 1  # wider than any period, so the trend removal keeps the pattern
    if dt.size < 4 * window or (dt <= 0).any():
        return ToothPattern(None, strength)
    log_dt = np.log(dt)
    # Remove the speed's slow changes: a centred moving average over `window` intervals.
    c = np.concatenate(([0.0], np.cumsum(log_dt)))
    half = window // 2
    u = log_dt[half : dt.size - half] - (c[window:] - c[:-window]) / window
    total = float(np.dot(u, u))
    if total == 0:
        return ToothPattern(None, strength)
    n = u.size
    for period in range(2, max_teeth + 1):
        # Sum of u at each phase (event index mod period): whole rows of a reshape, plus the
        # remainder's phases; as np.bincount by phase, without building the phase index.
        rows, rest = divmod(n, period)
        sums = u[: rows * period].reshape(rows, period).sum(axis=0)
        sums[:rest] += u[rows * period :]
        counts = np.full(period, float(rows))
        counts[:rest] += 1.0
        explained = float(np.sum(sums**2 / counts)) / total
        strength[period] = explained - (period - 1) / n  # minus what chance explains
    best = float(strength.max())
    if best < config.min_pattern_strength:
        return ToothPattern(None, strength)
    # Multiples of the true period explain as much (and a little more noise): take the smallest.
    teeth = int(np.flatnonzero(strength >= 0.9 * best)[0])
    return ToothPattern(teeth, strength)


def estimate_fraction(result: WheelResult) -> float:
    """Share of a wheel's valid driving (in track blocks) that gave a resonance estimate."""
    blocks = max(result.timeline.valid_duration_s / TrackConfig().block_s, 1.0)
    return min(result.resonance_hz.size / blocks, 1.0)


def median_speed_kmh(result: WheelResult, rolling_radius_m: float) -> float:
    """Median speed of a wheel's valid driving; NaN without any."""
    if not result.speed_rad_s.size:
        return float("nan")
    return float(np.median(speed_kmh(result.speed_rad_s, rolling_radius_m)))


@dataclass(frozen=True)
class SpecTrial:
    """One candidate spec run on a slice of the drive: the share of its 2-s blocks that gave a
    resonance estimate, and the median speed it implies."""

    label: str
    spec: AbsSpec
    estimate_fraction: float
    median_speed_kmh: float


def try_specs(
    counter: NDArray[np.int64],
    candidates: Mapping[str, AbsSpec],
    *,
    rolling_radius_m: float,
    config: SpecCheckConfig | None = None,
) -> list[SpecTrial]:
    """Run the chain with each candidate spec on the first `slice_s` of valid driving.

    Candidates whose counter width cannot hold the data, or that find no valid stretch, score
    zero. Best first (most estimates, then closest to a typical 80 km/h).
    """
    config = config or SpecCheckConfig()
    trials = []
    for label, spec in candidates.items():
        # Events in the slice: slice_s at the spec's own implied event rate is unknown before
        # the run, so take generously (a tooth per ms is 160 km/h on a 48-tooth ring).
        events = counter[: int(config.slice_s * 2000)]
        fraction, median = 0.0, float("nan")
        if int(events.max(initial=0)) < 2**spec.counter_bits:
            try:
                result = process_wheel(
                    events,
                    teeth=spec.teeth,
                    clock_period_s=spec.clock_period_s,
                    counter_bits=spec.counter_bits,
                )
            except ValueError:
                result = None
            if result is not None:
                fraction = estimate_fraction(result)
                median = median_speed_kmh(result, rolling_radius_m)
        trials.append(SpecTrial(label, spec, fraction, median))
    return sorted(
        trials,
        key=lambda s: (-round(s.estimate_fraction, 2), abs(np.nan_to_num(s.median_speed_kmh) - 80)),
    )


@dataclass(frozen=True)
class SpecCheck:
    """Verdict on a drive's declared spec.

    Attributes
    ----------
    pattern_teeth : dict wheel -> int or None
        Tooth count found in each wheel's data.
    warnings : tuple of str
        Plain sentences for the user; empty when the spec fits.
    suggested : SpecTrial or None
        The candidate spec that fits the data, when the declared one does not.
    """

    pattern_teeth: dict[str, int | None] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    suggested: SpecTrial | None = None


def check_drive_spec(
    results: Mapping[str, WheelResult],
    *,
    declared: AbsSpec,
    rolling_radius_m: float,
    counters: Mapping[str, NDArray[np.int64]] | None = None,
    candidates: Mapping[str, AbsSpec] | None = None,
    config: SpecCheckConfig | None = None,
) -> SpecCheck:
    """Check a processed drive's declared spec against its own data.

    Parameters
    ----------
    results : dict wheel -> WheelResult
        The drive's wheels as processed with the declared spec.
    declared : AbsSpec
        The spec the drive was processed with.
    rolling_radius_m : float
        Turns wheel speeds into the km/h the plausibility check needs.
    counters : dict wheel -> ndarray, optional
        Raw counters; without them (logs of times in seconds) only the tooth count is checked.
    candidates : dict label -> AbsSpec, optional
        Specs to try when the declared one does not fit; `KNOWN_SPECS` when omitted.
    config : SpecCheckConfig, optional

    Returns
    -------
    SpecCheck
    """
    config = config or SpecCheckConfig()
    patterns = {w: tooth_pattern(r.timeline, config=config) for w, r in results.items()}
    found = {w: p.teeth for w, p in patterns.items()}
    warnings: list[str] = []
    wrong_teeth = sorted(
        w
        for w, p in patterns.items()
        if p.teeth is not None
        and p.teeth != declared.teeth
        and p.strength_at(declared.teeth) < config.declared_share * p.strength_at(p.teeth)
    )
    likely_teeth = None
    if wrong_teeth:
        counts = np.bincount([p for w in wrong_teeth if (p := found[w]) is not None])
        likely_teeth = int(np.argmax(counts))
        warnings.append(
            f"The tooth-error pattern of {', '.join(wrong_teeth)} repeats every {likely_teeth} "
            f"tooth events, not every {declared.teeth}: the ring has {likely_teeth} teeth, not "
            f"the {declared.teeth} declared. Its tooth errors were not corrected, and peaks on "
            "their harmonic lines are not a resonance."
        )
    low, high = config.plausible_speed_kmh
    speeds = [median_speed_kmh(r, rolling_radius_m) for r in results.values()]
    speeds = [v for v in speeds if np.isfinite(v)]
    median = float(np.median(speeds)) if speeds else float("nan")
    fractions = [estimate_fraction(r) for r in results.values()]
    few_estimates = bool(fractions) and max(fractions) < config.min_estimate_fraction
    implausible = np.isfinite(median) and not low <= median <= high
    suggested = None
    if counters and (wrong_teeth or few_estimates or implausible):
        pool = dict(candidates if candidates is not None else KNOWN_SPECS)
        if likely_teeth is not None:
            recounted = AbsSpec(likely_teeth, declared.clock_period_s, declared.counter_bits)
            if recounted not in pool.values():
                pool[f"the declared clock with {likely_teeth} teeth"] = recounted
        pool = {k: v for k, v in pool.items() if v != declared}
        wheel = max(counters, key=lambda w: counters[w].size)
        trials = try_specs(counters[wheel], pool, rolling_radius_m=rolling_radius_m, config=config)
        best = trials[0] if trials else None
        # A candidate must find the tire where the declared spec did not: on most blocks, at a
        # plausible speed, and with the tooth count the data shows (when it shows one).
        if (
            best is not None
            and best.estimate_fraction >= 2 * config.min_estimate_fraction
            and (
                best.spec.teeth == likely_teeth
                if likely_teeth is not None
                else best.estimate_fraction > 2 * max(fractions, default=0.0)
            )
            and low <= best.median_speed_kmh <= high
        ):
            suggested = best
    clock_differs = suggested is not None and (
        suggested.spec.clock_period_s != declared.clock_period_s
    )
    if few_estimates or implausible or clock_differs:
        if implausible:
            why = f"a median speed of {median:.0f} km/h"
        elif few_estimates:
            why = "almost no resonance estimates"
            if np.isfinite(median):
                why += f" at a median speed of {median:.0f} km/h"
        else:
            why = f"a median speed of {median:.0f} km/h"
        if suggested is not None and clock_differs:
            warnings.append(
                f"The declared clock of {declared.clock_period_s * 1e6:g} µs gives {why}; "
                f"with {suggested.spec.clock_period_s * 1e6:g} µs the tire's resonance appears, "
                f"at a median speed of {suggested.median_speed_kmh:.0f} km/h."
            )
        elif implausible:
            warnings.append(
                f"The declared clock of {declared.clock_period_s * 1e6:g} µs gives {why}, "
                "which no test drive reaches: check the clock period."
            )
    if suggested is not None:
        warnings.append(
            f"The data fits {suggested.spec.describe()} ({suggested.label}): check the "
            "vehicle's ABS spec, or whether the drive was uploaded to the wrong vehicle, then "
            "reprocess."
        )
    return SpecCheck(pattern_teeth=found, warnings=tuple(warnings), suggested=suggested)
