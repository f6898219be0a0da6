"""Learning a vehicle's tires by itself: how much learnable driving a drive holds, and the
reasons never to finish learning (thesis section 5.3.4: calibration without driver input).

After a reset (the driver's button) or a tire change, a production indirect TPMS learns the new
tires' nominal from the next minutes of driving. Its one unforgivable mistake is to learn a low
tire as nominal: it would then stay silent about that tire until the next reset. So learning is
refused while

* a wheel's learned resonance sits below the other wheels' by more than a set of tires of one
  type scatters (`low_wheel`; the fleet's own calibrations measure that scatter,
  `tire_spread_limit_hz`), or, where the vehicle had tires before, has dropped against the
  others by more than that since; a 20 % low tire is about 2 Hz low, a set scatters by tenths;
* the gauge readings that came with the drives say a tire is low (`measured_low`).

Pure: the service reads the drives and the fleet's records and stores the outcome.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence

import numpy as np

from app.pipeline import _validation as check
from app.pipeline.nominal import Nominal
from app.pipeline.tracks import DriveTracks
from app.pipeline.vehicle import speed_kmh

# Without enough of the fleet's calibrations to measure the scatter of one set of tires, a
# wheel more than this below the others is taken for a low tire: about a 10 % loss (-0.1 Hz
# per % of pressure), the smallest loss the detector is asked to find.
DEFAULT_LOW_WHEEL_HZ = 1.0
# The limit is this many standard deviations of the fleet's scatter, within these bounds: never
# so tight that ordinary sets are refused, never so loose that a 15 % low tire is learned.
SPREAD_SIGMAS = 4.0
LOW_WHEEL_BOUNDS_HZ = (0.6, 1.2)
MIN_OFFSETS_FOR_SPREAD = 8
# A gauge reading this far below the vehicle's nominal (or below the other tires' median) is a
# low tire: the tolerance a manual calibration's drives are held to.
PRESSURE_TOLERANCE = 0.05


def learnable_driving_s(
    drive: DriveTracks, *, rolling_radius_m: float, min_speed_kmh: float, block_s: float
) -> float:
    """The drive's driving a nominal can be learned from: resonance estimates above
    `min_speed_kmh` (one per `block_s`, as `learn_nominal` counts them), on its wheel that has
    the fewest; 0 without wheels."""
    check.positive(rolling_radius_m, "rolling_radius_m")
    check.positive(block_s, "block_s")
    per_wheel = []
    for track in drive.values():
        v = speed_kmh(track.speed_rad_s, rolling_radius_m)
        keep = (v >= min_speed_kmh) & np.isfinite(track.resonance_hz)
        per_wheel.append(int(keep.sum()) * block_s)
    return float(min(per_wheel)) if per_wheel else 0.0


def wheel_offsets_hz(nominal: Nominal) -> dict[str, float]:
    """Each wheel's learned resonance minus the median of the other wheels' (Hz); empty with
    fewer than two wheels."""
    hz = {w: n.resonance_hz for w, n in nominal.wheels.items()}
    if len(hz) < 2:
        return {}
    return {
        w: f - statistics.median(v for other, v in hz.items() if other != w) for w, f in hz.items()
    }


def tire_spread_limit_hz(fleet_offsets_hz: Sequence[float]) -> float:
    """How far below the others a wheel of one set of tires may sit: `SPREAD_SIGMAS` robust
    standard deviations of the offsets the fleet's calibrations show (`wheel_offsets_hz` of
    each record), within `LOW_WHEEL_BOUNDS_HZ`; `DEFAULT_LOW_WHEEL_HZ` with too few."""
    offsets = np.asarray([x for x in fleet_offsets_hz if np.isfinite(x)], dtype=np.float64)
    if offsets.size < MIN_OFFSETS_FOR_SPREAD:
        return DEFAULT_LOW_WHEEL_HZ
    sd = 1.4826 * float(np.median(np.abs(offsets - np.median(offsets))))
    return float(np.clip(SPREAD_SIGMAS * sd, *LOW_WHEEL_BOUNDS_HZ))


def low_wheel(nominal: Nominal, limit_hz: float, before: Nominal | None = None) -> str | None:
    """Why this nominal must not be learned, when one of its wheels sits more than
    `limit_hz` below the others; None when none does. With `before` (the tires the vehicle had:
    its previous record), each wheel's offset is compared with its offset then, since a wheel
    position keeps its own load and geometry whatever the tires: a wheel that sat 0.5 Hz above
    the others and now sits 1.2 Hz below them has dropped 1.7 Hz."""
    check.positive(limit_hz, "limit_hz")
    offsets = wheel_offsets_hz(nominal)
    if not offsets:
        return None
    then = wheel_offsets_hz(before) if before is not None else {}
    change = {w: x - then.get(w, 0.0) for w, x in offsets.items()}
    wheel, dropped = min(change.items(), key=lambda kv: kv[1])
    if dropped >= -limit_hz:
        return None
    if wheel in then:
        return (
            f"{wheel} sits {-dropped:.2f} Hz lower against the other wheels than on the tires "
            f"before ({offsets[wheel]:+.2f} Hz now, {then[wheel]:+.2f} Hz then), more than the "
            f"{limit_hz:.2f} Hz a set of tires of one type scatters: probably a low tire, not "
            "learned as nominal; check its pressure"
        )
    return (
        f"{wheel} sits {-dropped:.2f} Hz below the other wheels, more than the {limit_hz:.2f} Hz "
        "a set of tires of one type scatters: probably a low tire, not learned as nominal; "
        "check its pressure"
    )


def measured_low(
    readings: Sequence[tuple[int, Mapping[str, Mapping[str, float]]]],
    nominal_kpa: float | None,
    *,
    tolerance: float = PRESSURE_TOLERANCE,
) -> str | None:
    """Why not to learn, when a gauge reading of these drives ((drive id, {wheel: {"before",
    "after": kPa}})) says a tire is low: below the vehicle's nominal, or (without one) below
    the other tires' median of the same reading, by more than `tolerance`."""
    for drive_id, pressures in readings:
        for when in ("before", "after"):
            kpa = {w: p[when] for w, p in (pressures or {}).items() if when in p}
            for wheel, value in sorted(kpa.items()):
                others = [v for w, v in kpa.items() if w != wheel]
                reference = nominal_kpa or (statistics.median(others) if others else None)
                if reference and value < (1.0 - tolerance) * reference:
                    what = "the nominal" if nominal_kpa else "the other tires' median"
                    return (
                        f"drive {drive_id}: {wheel} was measured at {value:g} kPa ({when}), "
                        f"{100 * value / reference:.0f} % of {what} {reference:g} kPa: a low "
                        "tire is not learned as nominal; inflate it, then drive on"
                    )
    return None
