"""Learning a vehicle's tires by itself (app/pipeline/learning.py): the driving it may learn
from, and each reason never to learn a nominal."""

from dataclasses import replace

import numpy as np
import pytest

from app.pipeline.learning import (
    DEFAULT_LOW_WHEEL_HZ,
    LOW_WHEEL_BOUNDS_HZ,
    learnable_driving_s,
    low_wheel,
    measured_low,
    tire_spread_limit_hz,
    wheel_offsets_hz,
)
from app.pipeline.nominal import learn_nominal
from tests.pipeline.tracks_helpers import NOMINAL, RADIUS_M, drive


def learned(shift=None, seed=1):
    return learn_nominal([drive(seed=seed, shift=shift)], names=["d"], rolling_radius_m=RADIUS_M)


def test_learnable_driving_counts_estimates_above_the_speed_on_the_poorest_wheel():
    # 300 s at 55-105 km/h: 150 estimates of 2 s each above 30 km/h on every wheel.
    tracks = drive(seed=3, seconds=300.0)
    got = learnable_driving_s(tracks, rolling_radius_m=RADIUS_M, min_speed_kmh=30.0, block_s=2.0)
    assert got == pytest.approx(300.0), got
    # 80 + 25 sin(2 pi t / 200 s) is above 80 km/h in 0-100 s and 200-300 s; one wheel's
    # missing estimates (a dropout) make that wheel the poorest.
    half = learnable_driving_s(tracks, rolling_radius_m=RADIUS_M, min_speed_kmh=80.0, block_s=2.0)
    assert half == pytest.approx(200.0), half
    tracks["RL"].resonance_hz[:50] = np.nan
    poorer = learnable_driving_s(tracks, rolling_radius_m=RADIUS_M, min_speed_kmh=30.0, block_s=2.0)
    assert poorer == pytest.approx(200.0), "the wheel with the least sets it"
    assert learnable_driving_s({}, rolling_radius_m=RADIUS_M, min_speed_kmh=30.0, block_s=2.0) == 0
    with pytest.raises(ValueError, match="rolling_radius_m"):
        learnable_driving_s(tracks, rolling_radius_m=0.0, min_speed_kmh=30.0, block_s=2.0)


def at(hz: dict[str, float]):
    """The learned nominal with these exact resonances (known answers, not learning noise)."""
    base = learned()
    wheels = {w: replace(n, resonance_hz=hz[w]) for w, n in base.wheels.items() if w in hz}
    return replace(base, wheels=wheels)


def test_offsets_are_each_wheel_against_the_median_of_the_others():
    offsets = wheel_offsets_hz(at(NOMINAL))
    # FL 45.2 against median(44.9, 45.5, 45.0) = 45.0; FR 44.9 against 45.2; RL 45.5 against
    # 45.0; RR 45.0 against 45.2.
    expected = {"FL": 0.2, "FR": -0.3, "RL": 0.5, "RR": -0.2}
    for wheel, value in expected.items():
        assert offsets[wheel] == pytest.approx(value, abs=1e-9), (wheel, offsets)
    assert wheel_offsets_hz(at({"FL": 45.0})) == {}, "one wheel has no others"


def test_a_low_tire_is_refused_and_an_ordinary_set_is_not():
    limit = DEFAULT_LOW_WHEEL_HZ
    assert low_wheel(at(NOMINAL), limit) is None, "a set that scatters by tenths is learned"
    refusal = low_wheel(at(NOMINAL | {"RL": 43.5}), limit)  # 2 Hz: about 20 % low
    assert refusal is not None and refusal.startswith("RL sits 1.50 Hz below"), refusal
    # FR against the median of 45.2, 45.5, 45.0: 45.2.
    assert low_wheel(at(NOMINAL | {"FR": 44.25}), limit) is None, "0.95 Hz: within 1.0 Hz"
    assert low_wheel(at(NOMINAL | {"FR": 44.15}), limit).startswith("FR sits 1.05 Hz")
    from_tracks = low_wheel(learned(shift={"RR": -2.0}), limit)
    assert from_tracks is not None and from_tracks.startswith("RR sits"), from_tracks


def test_against_the_tires_before_a_wheel_is_judged_by_how_far_it_dropped():
    # RL sat 0.5 Hz above the others; a new set with RL 20 % low puts it 1.2 Hz below them:
    # within a raw 1.2 Hz limit, but 1.7 Hz lower than its place's own pattern.
    before = at(NOMINAL)
    new_set = {"FL": 46.2, "FR": 45.7, "RL": 44.7, "RR": 45.9}
    assert low_wheel(at(new_set), 1.2) is None, "the raw offset alone misses it"
    refusal = low_wheel(at(new_set), 1.0, before)
    assert refusal.startswith(
        "RL sits 1.70 Hz lower against the other wheels than on the "
        "tires before (-1.20 Hz now, +0.50 Hz then)"
    ), refusal
    kept = {w: f + 1.0 for w, f in NOMINAL.items()}  # the same pattern, 1 Hz up
    assert low_wheel(at(kept), 1.0, before) is None
    with pytest.raises(ValueError, match="limit_hz"):
        low_wheel(learned(), 0.0)


def test_the_limit_follows_the_fleets_scatter_within_its_bounds():
    rng = np.random.default_rng(5)
    assert tire_spread_limit_hz([0.1] * 7) == DEFAULT_LOW_WHEEL_HZ, "too few to measure"
    tight = tire_spread_limit_hz(rng.normal(0.0, 0.05, 200))
    loose = tire_spread_limit_hz(rng.normal(0.0, 1.0, 200))
    middle = tire_spread_limit_hz(rng.normal(0.0, 0.2, 2000))
    assert (tight, loose) == LOW_WHEEL_BOUNDS_HZ, (tight, loose)
    assert middle == pytest.approx(0.8, abs=0.05), "4 standard deviations of 0.2 Hz"
    assert tire_spread_limit_hz([*rng.normal(0, 0.2, 2000), *([np.nan] * 10)]) == pytest.approx(
        middle, abs=0.05
    ), "a wheel with no estimate is left out"


def test_a_low_gauge_reading_names_its_drive_wheel_and_reading():
    fine = {"FL": {"before": 221}, "FR": {"before": 219, "after": 218}}
    assert measured_low([(4, fine)], 220.0) is None
    low = {"FL": {"before": 220}, "RL": {"before": 220, "after": 200}}
    refusal = measured_low([(4, fine), (5, low)], 220.0)
    assert refusal.startswith(
        "drive 5: RL was measured at 200 kPa (after), 91 % of the nominal 220 kPa"
    )
    # Without the vehicle's nominal: against the other tires of the same reading.
    alone = measured_low(
        [(6, {"FL": {"before": 230}, "FR": {"before": 230}, "RR": {"before": 200}})], None
    )
    assert "RR was measured at 200 kPa (before), 87 % of the other tires' median 230 kPa" in alone
    assert measured_low([(7, {})], None) is None and measured_low([], 220.0) is None
