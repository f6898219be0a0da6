import numpy as np
import pytest

from app.pipeline import process_wheel
from app.pipeline.events import timeline_from_times
from app.pipeline.simulate import DriveScenario, Leg, simulate_drive
from app.pipeline.speccheck import SpecCheckConfig, check_drive_spec, tooth_pattern
from app.pipeline.vehicle import TESTVEHICLE_1, TESTVEHICLE_2, AbsSpec
from tests.pipeline.helpers import event_times_constant_speed, ring_errors


@pytest.mark.parametrize("teeth", [29, 43, 48, 100])
def test_the_tooth_count_is_read_off_exact_event_times(teeth):
    t = event_times_constant_speed(60.0, 300 * teeth, ring_errors(teeth, seed=teeth))
    timeline = timeline_from_times(t, teeth=teeth)
    pattern = tooth_pattern(timeline)
    assert pattern.teeth == teeth, "the smallest period of the pattern, not a multiple"
    assert pattern.strength_at(teeth) > 0.99, "exact times: the pattern is all the variance"
    assert pattern.strength_at(teeth + 1) < 0.05


def test_pattern_strength_equals_the_bincount_definition():
    """Phase sums by reshape equal, to rounding, the direct definition: for each period, the
    variance share explained by the mean of each phase (event index mod period), minus chance."""
    teeth = 43
    t = event_times_constant_speed(60.0, 200 * teeth + 17, ring_errors(teeth, seed=3))
    t = t + np.random.default_rng(3).normal(0, 2e-7, t.size)
    config = SpecCheckConfig()
    got = tooth_pattern(timeline_from_times(np.sort(t), teeth=teeth), config=config).strength
    log_dt = np.log(np.diff(np.sort(t)))
    window = 2 * config.max_teeth + 1
    c = np.concatenate(([0.0], np.cumsum(log_dt)))
    u = log_dt[window // 2 : log_dt.size - window // 2] - (c[window:] - c[:-window]) / window
    expected = np.zeros(config.max_teeth + 1)
    for period in range(2, config.max_teeth + 1):
        phase = np.arange(u.size) % period
        sums = np.bincount(phase, weights=u, minlength=period)
        counts = np.bincount(phase, minlength=period)
        expected[period] = np.sum(sums**2 / counts) / np.dot(u, u) - (period - 1) / u.size
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg="pattern strength")
    assert int(np.argmax(got)) % teeth == 0, "the ring's period (or a multiple) explains most"


def test_no_pattern_no_tooth_count():
    t = event_times_constant_speed(60.0, 20000, np.zeros(48))  # a perfect ring
    rng = np.random.default_rng(1)
    t = t + rng.normal(0, 2e-7, t.size)  # only clock noise left
    assert tooth_pattern(timeline_from_times(np.sort(t), teeth=48)).teeth is None
    empty = timeline_from_times(np.arange(10) * 1e-3, teeth=48)
    assert tooth_pattern(empty).teeth is None, "too short: nothing to say"
    with pytest.raises(ValueError, match=r"config\.max_teeth"):
        tooth_pattern(empty, config=SpecCheckConfig(max_teeth=2))


def check(sim_spec, declared, speed_kmh_=80.0, seconds=120.0):
    drive = simulate_drive(
        DriveScenario(legs=[Leg(seconds, speed_kmh_)], abs_spec=sim_spec), seed=3
    )
    results, counters = {}, {}
    for wheel, w in drive.wheels.items():
        counters[wheel] = w.counter.astype(np.int64)
        results[wheel] = process_wheel(
            counters[wheel], teeth=declared.teeth, clock_period_s=declared.clock_period_s
        )
    verdict = check_drive_spec(results, declared=declared, rolling_radius_m=0.31, counters=counters)
    return verdict, results


@pytest.mark.parametrize("spec", [TESTVEHICLE_1, TESTVEHICLE_2])
def test_a_fitting_spec_raises_nothing(spec):
    verdict, _ = check(spec, spec)
    assert verdict.warnings == () and verdict.suggested is None
    assert set(verdict.pattern_teeth.values()) == {spec.teeth}


def test_wrong_teeth_and_clock_are_named_with_the_spec_that_fits():
    # The issue's case: a V70 drive (48 teeth, 0.4 us) processed with the V40's spec.
    verdict, results = check(TESTVEHICLE_1, TESTVEHICLE_2, seconds=180.0)
    assert results["FL"].duration_s > 700, "the 180 s drive 'lasts' 746 s under the wrong clock"
    assert all(r.resonance_hz.size == 0 for r in results.values())
    text = " ".join(verdict.warnings)
    assert "repeats every 48 tooth events, not every 43" in text
    assert "with 0.4 µs the tire's resonance appears, at a median speed of 80 km/h" in text
    assert verdict.suggested is not None and verdict.suggested.spec == TESTVEHICLE_1


def test_wrong_teeth_alone_is_caught_although_it_looks_like_a_resonance():
    verdict, results = check(TESTVEHICLE_1, AbsSpec(43, 0.4e-6, 16))
    assert "the ring has 48 teeth, not the 43 declared" in " ".join(verdict.warnings)
    assert verdict.suggested is not None and verdict.suggested.spec.teeth == 48
    # The narrow-line check already keeps most tooth-harmonic peaks out of the tracks.
    assert min(r.n_line_estimates for r in results.values()) > 0


def test_a_slow_drive_is_not_called_a_wrong_clock():
    # 20 km/h gives no resonance estimates (too few teeth per second) with the right spec too.
    verdict, results = check(TESTVEHICLE_2, TESTVEHICLE_2, speed_kmh_=20.0)
    assert all(r.resonance_hz.size == 0 for r in results.values())
    assert verdict.warnings == (), verdict.warnings


def test_implausible_speed_without_a_candidate_still_warns():
    # A 0.1 us clock on a V40 log: 4x the speed, and no candidate given to fit it.
    drive = simulate_drive(DriveScenario(legs=[Leg(60, 80)], abs_spec=TESTVEHICLE_2), seed=2)
    w = drive.wheels["FL"]
    declared = AbsSpec(43, 0.1e-6, 16)
    r = process_wheel(w.counter.astype(np.int64), teeth=43, clock_period_s=0.1e-6)
    verdict = check_drive_spec(
        {"FL": r},
        declared=declared,
        rolling_radius_m=0.31,
        counters={"FL": w.counter.astype(np.int64)},
        candidates={},
    )
    assert any("which no test drive reaches" in x for x in verdict.warnings), verdict.warnings
