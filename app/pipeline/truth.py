"""A tire's true pressure over a drive, from what the test engineer measured and noted.

The product never measures pressure; to say whether its warnings were right, a campaign needs
the truth from outside: the pressures measured with a gauge before and after the drive, and the
*pressure events* noted on the drive's timeline ("RL deflated to 176 kPa at 120 s"). From them:

* Before a wheel's first event its pressure is the measured "before"; between two events it is
  linear (a valve opened at 120 s, at 230 kPa, and closed at 130 s, at 176 kPa, is two events
  and a ramp); after the last event it holds that event's value. A single event is a step.
* Without events, the truth is "constant at before" when the "after" reading shows no loss.
  A tire warms up while driving, and its pressure with it, by up to ~10 % on a motorway, so an
  "after" above "before" is no change; one below by more than the gauge's tolerance is a change
  at an **unknown time**, which is judged as such (its loss known, its start not), never guessed.
* A reading before the drive alone is taken as its pressure throughout, as a test procedure
  measures and then drives; without events or a reading before there is no truth.

The loss is relative to the wheel's nominal pressure (the vehicle's nominal, or what its
calibration drives measured), in per cent: 10 % of 230 kPa is 23 kPa below it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

# A tire gauge's reading is good to about ±1.5 % (EN 12645 class); a drop by more than twice
# that between the readings before and after is a change, not the gauge.
GAUGE_TOLERANCE_FRACTION = 0.03
MAX_PRESSURE_KPA = 2000.0


class TruthKind(StrEnum):
    KNOWN = "known"  # the pressure at every moment of the drive
    UNKNOWN_TIME = "unknown_time"  # it fell from before to after, at a time nobody noted
    NONE = "none"  # not enough was measured


@dataclass(frozen=True)
class PressureEvent:
    """A wheel's pressure from `t_s` seconds into the drive (a pressure marker)."""

    t_s: float
    pressure_kpa: float


@dataclass(frozen=True)
class WheelTruth:
    kind: TruthKind
    before_kpa: float | None
    after_kpa: float | None
    events: tuple[PressureEvent, ...] = ()

    def pressure_kpa(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """The true pressure at each of `t_s`; NaN where it is not known (the whole drive for
        an unknown time or no truth, before the first event when "before" was not measured)."""
        t = np.asarray(t_s, dtype=np.float64)
        if self.kind is not TruthKind.KNOWN:
            return np.full(t.shape, np.nan)
        if not self.events:
            return np.full(t.shape, float(self.before_kpa))  # type: ignore[arg-type]
        event_t = np.array([e.t_s for e in self.events])
        event_p = np.array([e.pressure_kpa for e in self.events])
        before = np.nan if self.before_kpa is None else self.before_kpa
        return np.where(t < event_t[0], before, np.interp(t, event_t, event_p))

    def loss_start_s(self) -> float | None:
        """When the pressure first starts to fall: the first event below the pressure before
        it (a step), or the first event a falling ramp starts from. None without a known fall."""
        if self.kind is not TruthKind.KNOWN:
            return None
        previous = self.before_kpa
        for index, event in enumerate(self.events):
            if previous is not None and event.pressure_kpa < previous:
                # A step down at this event, unless it ends a ramp that began at the one before.
                ramp = index > 0 and self.events[index - 1].pressure_kpa > event.pressure_kpa
                return self.events[index - 1].t_s if ramp else event.t_s
            previous = event.pressure_kpa
        return None

    def lowest_kpa(self) -> float | None:
        """The lowest pressure of the drive (for an unknown time, the reading after)."""
        if self.kind is TruthKind.UNKNOWN_TIME:
            return self.after_kpa
        if self.kind is TruthKind.NONE:
            return None
        known = [e.pressure_kpa for e in self.events]
        if self.before_kpa is not None:
            known.append(self.before_kpa)
        return min(known)  # piecewise linear: its minimum is at a knot


def wheel_truth(
    before_kpa: float | None,
    after_kpa: float | None,
    events: Sequence[PressureEvent] = (),
) -> WheelTruth:
    """One wheel's truth from its readings and its pressure events (in any order)."""
    for name, value in (("before_kpa", before_kpa), ("after_kpa", after_kpa)):
        if value is not None and not 0 < value < MAX_PRESSURE_KPA:
            raise ValueError(f"{name} must be in (0, {MAX_PRESSURE_KPA:g}) kPa, got {value}")
    ordered = tuple(sorted(events, key=lambda e: e.t_s))
    for index, event in enumerate(ordered):
        if not (np.isfinite(event.t_s) and event.t_s >= 0):
            raise ValueError(f"events[{index}].t_s must be a time >= 0 s, got {event.t_s}")
        if not 0 < event.pressure_kpa < MAX_PRESSURE_KPA:
            raise ValueError(
                f"events[{index}].pressure_kpa must be in (0, {MAX_PRESSURE_KPA:g}) kPa, "
                f"got {event.pressure_kpa}"
            )
        if index and event.t_s == ordered[index - 1].t_s:
            raise ValueError(f"two pressure events of one wheel at {event.t_s} s")
    if ordered:
        return WheelTruth(TruthKind.KNOWN, before_kpa, after_kpa, ordered)
    if before_kpa is None:
        return WheelTruth(TruthKind.NONE, before_kpa, after_kpa)
    if after_kpa is None or after_kpa >= before_kpa * (1 - GAUGE_TOLERANCE_FRACTION):
        return WheelTruth(TruthKind.KNOWN, before_kpa, after_kpa)
    return WheelTruth(TruthKind.UNKNOWN_TIME, before_kpa, after_kpa)


def loss_pct(pressure_kpa: ArrayLike, nominal_kpa: float) -> NDArray[np.float64]:
    """Per cent below the nominal (negative above it)."""
    if not 0 < nominal_kpa < MAX_PRESSURE_KPA:
        raise ValueError(f"nominal_kpa must be in (0, {MAX_PRESSURE_KPA:g}) kPa, got {nominal_kpa}")
    return 100.0 * (nominal_kpa - np.asarray(pressure_kpa, dtype=np.float64)) / nominal_kpa
