import numpy as np
import pytest
from numpy.testing import assert_array_equal

from app.pipeline.simulate import (
    M1,
    M2,
    TESTVEHICLE_2,
    DriveScenario,
    Leg,
    Nuisances,
    WheelSetup,
    simulate_ar_model,
    simulate_drive,
    speed_profile_kmh,
)
from app.pipeline.tooth_errors import circular_correlation


def short_scenario(**kwargs):
    base = dict(legs=[Leg(20, 70), Leg(10, 90)], wheels={"FL": WheelSetup(), "RR": WheelSetup()})
    return DriveScenario(**(base | kwargs))


def test_models_m1_m2_have_the_thesis_resonances():
    assert M1.resonance_hz(240.0) == pytest.approx(45.81, abs=0.005)
    assert M2.resonance_hz(240.0) == pytest.approx(42.57, abs=0.005)


def test_ar_model_variance_matches_theory():
    # Var of 1/A(q) e for AR(2): (1 + a2) / ((1 - a2) ((1 + a2)^2 - a1^2)), plus lambda_v.
    y = simulate_ar_model(M1, n_samples=400000, lambda_v=20.0, seed=1)
    a1, a2 = M1.a1, M1.a2
    expected = (1 + a2) / ((1 - a2) * ((1 + a2) ** 2 - a1**2)) + 20.0
    assert y.var() == pytest.approx(expected, rel=0.02)


def test_drives_are_deterministic_for_a_seed():
    a = simulate_drive(short_scenario(), seed=5)
    b = simulate_drive(short_scenario(), seed=5)
    c = simulate_drive(short_scenario(), seed=6)
    assert_array_equal(a.wheels["FL"].counter, b.wheels["FL"].counter)
    assert not np.array_equal(a.wheels["FL"].counter[:1000], c.wheels["FL"].counter[:1000])


def test_counter_and_event_invariants():
    drive = simulate_drive(short_scenario(abs_spec=TESTVEHICLE_2), seed=2)
    for wheel in drive.wheels.values():
        assert wheel.counter.max() < 2**16 and wheel.counter.min() >= 0
        assert (np.diff(wheel.event_t_s) > 0).all()
        alpha = 2 * np.pi / 43
        assert np.abs(wheel.tooth_errors_rad).max() < alpha / 100, "section 2.2.3: < 1 % of alpha"
        assert abs(wheel.tooth_errors_rad.sum()) < 1e-15
        # Clock quantization (2.16): counter ticks are floor(t / T_clock + offset).
        ticks = np.diff(wheel.counter.astype(np.int64)) % 2**16
        assert np.abs(ticks * 1.66e-6 - np.diff(wheel.event_t_s)).max() < 1.66e-6


def test_event_rate_follows_the_speed():
    drive = simulate_drive(DriveScenario(legs=[Leg(30, 72)], wheels={"FL": WheelSetup()}), seed=3)
    wheel = drive.wheels["FL"]
    omega = 72 / 3.6 / 0.31
    rate = (wheel.event_t_s.size - 1) / (wheel.event_t_s[-1] - wheel.event_t_s[0])
    assert rate == pytest.approx(omega * 48 / (2 * np.pi), rel=0.01)


def test_resonance_truth_follows_pressure_and_speed():
    setup = {"FL": WheelSetup(start_pressure=1.0, end_pressure=0.7, nominal_resonance_hz=45.0)}
    drive = simulate_drive(DriveScenario(legs=[Leg(60, 80)], wheels=setup), seed=4)
    wheel = drive.wheels["FL"]
    assert wheel.resonance_hz[0] == pytest.approx(45.0, abs=0.01)
    assert wheel.resonance_hz[-1] == pytest.approx(42.0, abs=0.01), "-0.1 Hz per % lost"
    assert wheel.pressure_fraction[-1] == pytest.approx(0.7, abs=1e-3)


def test_stop_produces_no_events_and_missing_teeth_are_recorded():
    drive = simulate_drive(
        short_scenario(legs=[Leg(10, 50), Leg(15, 0), Leg(10, 50)], missing_tooth_rate=1e-3), seed=7
    )
    wheel = drive.wheels["FL"]
    gaps = np.diff(wheel.event_t_s)
    assert gaps.max() > 5.0, "the wheel stands still during the stop"
    assert wheel.missing_events.size > 5


def test_speed_profile_is_continuous_and_rate_limited():
    scenario = DriveScenario(legs=[Leg(10, 0), Leg(30, 100)], acceleration_m_s2=2.0)
    _t, v = speed_profile_kmh(scenario, np.random.default_rng(0))
    assert v[0] == 0.0 and v[-1] == pytest.approx(100.0)
    assert np.abs(np.diff(v)).max() <= 2.0 * 3.6 / scenario.sim_rate_hz + 1e-9


def test_bad_scenarios():
    with pytest.raises(ValueError, match="unknown wheel 'XX'"):
        simulate_drive(DriveScenario(wheels={"XX": WheelSetup()}))
    with pytest.raises(ValueError, match=r"legs\[1\] needs duration_s > 0"):
        simulate_drive(DriveScenario(legs=[Leg(10, 50), Leg(-1, 50)]))
    with pytest.raises(ValueError, match="lambda_v must be >= 0"):
        simulate_ar_model(M1, n_samples=10, lambda_v=-1.0)


def test_nuisances_off_by_default_change_nothing():
    base = short_scenario()
    explicit = short_scenario(nuisances=Nuisances())
    assert_array_equal(
        simulate_drive(base, seed=5).wheels["FL"].counter,
        simulate_drive(explicit, seed=5).wheels["FL"].counter,
    )


def test_the_day_drift_moves_every_true_resonance_alike():
    calm = simulate_drive(short_scenario(), seed=5)
    drifted = simulate_drive(short_scenario(nuisances=Nuisances(resonance_drift_hz=-0.3)), seed=5)
    for wheel in calm.wheels:
        diff = drifted.wheels[wheel].resonance_hz - calm.wheels[wheel].resonance_hz
        np.testing.assert_allclose(diff, -0.3, atol=1e-12, err_msg="exactly the drift")


def test_realistic_nuisances_are_deterministic_and_keep_the_invariants():
    scenario = short_scenario(nuisances=Nuisances.realistic(), wheels={"FL": WheelSetup()})
    a = simulate_drive(scenario, seed=7).wheels["FL"]
    b = simulate_drive(scenario, seed=7).wheels["FL"]
    assert_array_equal(a.counter, b.counter)
    assert (np.diff(a.event_t_s) > 0).all()
    with pytest.raises(ValueError, match="driven_axle"):
        simulate_drive(short_scenario(nuisances=Nuisances(driven_axle="middle")), seed=1)


def test_pressure_changes_when_and_as_fast_as_asked():
    t = np.linspace(0, 100, 1001)
    step = WheelSetup(start_pressure=1.0, end_pressure=0.8, change_s=(30.0, 30.0))
    assert step.pressure_at(t)[t < 30].max() == 1.0 and step.pressure_at(t)[t >= 30].max() == 0.8
    ramp = WheelSetup(start_pressure=1.0, end_pressure=0.6, change_s=(20.0, 60.0))
    np.testing.assert_allclose(ramp.pressure_at(np.array([0.0, 40.0, 99.0])), [1.0, 0.8, 0.6])
    whole = WheelSetup(start_pressure=1.0, end_pressure=0.5)
    np.testing.assert_allclose(whole.pressure_at(t)[[0, 500, 1000]], [1.0, 0.75, 0.5])


def test_a_ring_seed_is_one_ring_seen_from_different_teeth():
    wheel = {"FL": WheelSetup(ring_seed=3)}
    a = simulate_drive(short_scenario(wheels=wheel), seed=1).wheels["FL"].tooth_errors_rad
    b = simulate_drive(short_scenario(wheels=wheel), seed=2).wheels["FL"].tooth_errors_rad
    corr = circular_correlation(a, b)
    assert corr.max() == pytest.approx(1.0, abs=1e-12), "the same ring, rotated"
    assert not np.array_equal(a, b), "each log starts at a random tooth"


def test_logging_order_interleaves_the_wheels_by_time():
    drive = simulate_drive(short_scenario(), seed=4)
    names, times = drive.logging_order("time_s")
    assert names.size == sum(w.counter.size for w in drive.wheels.values())
    assert (np.diff(times) >= 0).all()
    for wheel, w in drive.wheels.items():
        assert_array_equal(times[names == wheel], w.event_t_s)
    names, counters = drive.logging_order("counter")
    assert_array_equal(counters[names == "RR"], drive.wheels["RR"].counter.astype(np.int64))
    with pytest.raises(ValueError, match="column"):
        drive.logging_order("speed")
