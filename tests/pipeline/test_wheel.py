import numpy as np
import pytest

from app.pipeline import PIPELINE_VERSION, WheelConfig, process_wheel, process_wheel_times
from app.pipeline.simulate import (
    TESTVEHICLE_1,
    TESTVEHICLE_2,
    DriveScenario,
    Leg,
    WheelSetup,
    simulate_drive,
)


def run(wheel, spec, **config):
    return process_wheel(
        wheel.counter,
        teeth=spec.teeth,
        clock_period_s=spec.clock_period_s,
        counter_bits=spec.counter_bits,
        config=WheelConfig(**config),
    )


def truth_at_track(result, wheel):
    # Without stops the lower-bound time axis is exact: the drive's time minus the first event.
    return wheel.resonance_at(result.resonance_t_s + wheel.event_t_s[0])


@pytest.mark.parametrize("spec", [TESTVEHICLE_1, TESTVEHICLE_2], ids=["V70", "V40"])
@pytest.mark.parametrize(("kmh", "f_hz"), [(40, 50.0), (80, 44.0), (130, 38.0)])
def test_track_is_unbiased_across_speed_and_resonance(spec, kmh, f_hz):
    wheels = {"FL": WheelSetup(nominal_resonance_hz=f_hz)}
    drive = simulate_drive(
        DriveScenario(legs=[Leg(60, kmh)], wheels=wheels, abs_spec=spec), seed=kmh
    )
    res = run(drive.wheels["FL"], spec)
    truth = truth_at_track(res, drive.wheels["FL"])
    err = res.resonance_hz - truth
    assert res.resonance_t_s.size >= 25, "an estimate every 2 s"
    # Goal: unbiased to 0.2 Hz. 60 s gives ~0.1 Hz standard error of the mean track.
    assert abs(err.mean()) < 0.2, f"{kmh} km/h, {f_hz} Hz: bias {err.mean():.3f}"
    assert (res.resonance_std_hz > 0).all()


def test_result_shapes_and_bookkeeping():
    drive = simulate_drive(DriveScenario(legs=[Leg(30, 80)], wheels={"FL": WheelSetup()}), seed=1)
    wheel = drive.wheels["FL"]
    res = run(wheel, TESTVEHICLE_1)
    assert res.tooth_errors_rad.shape == (48,)
    assert res.resonance_t_s.shape == res.resonance_hz.shape == res.resonance_std_hz.shape
    assert res.n_events == wheel.counter.size
    assert res.valid_fraction == pytest.approx(1.0, abs=0.01)
    assert res.pipeline_version == PIPELINE_VERSION
    assert res.speed_rad_s.mean() == pytest.approx(80 / 3.6 / 0.31, rel=0.01)
    assert len(res.uniform) == 1 and res.uniform[0].fs_hz == 240.0


def test_pressure_difference_separates_the_wheels():
    wheels = {"FL": WheelSetup(), "RL": WheelSetup(start_pressure=0.7)}
    drive = simulate_drive(DriveScenario(legs=[Leg(60, 90)], wheels=wheels), seed=2)
    means = {n: run(w, TESTVEHICLE_1).resonance_hz.mean() for n, w in drive.wheels.items()}
    assert means["FL"] - means["RL"] == pytest.approx(3.0, abs=0.3), means


def test_slow_deflation_is_tracked_downwards():
    wheels = {"FR": WheelSetup(start_pressure=1.0, end_pressure=0.6)}
    drive = simulate_drive(DriveScenario(legs=[Leg(150, 75)], wheels=wheels), seed=3)
    res = run(drive.wheels["FR"], TESTVEHICLE_1)
    slope, _ = np.polyfit(res.resonance_t_s, res.resonance_hz, 1)
    assert slope * 150 == pytest.approx(-4.0, abs=0.6), "40 % lost over the drive: -4 Hz"


def test_stops_and_lost_teeth_are_survived_and_reported():
    wheels = {"FL": WheelSetup(nominal_resonance_hz=46.0)}
    scenario = DriveScenario(
        legs=[Leg(40, 70), Leg(25, 0), Leg(40, 90)], wheels=wheels, missing_tooth_rate=2e-5
    )
    drive = simulate_drive(scenario, seed=4)
    wheel = drive.wheels["FL"]
    res = run(wheel, TESTVEHICLE_1)
    reasons = {d.reason for d in res.timeline.dropped}
    assert "below_minimum_speed" in reasons
    assert len(res.timeline.segments) >= 2
    rel = np.linalg.norm(res.tooth_errors_rad - wheel.tooth_errors_rad) / np.linalg.norm(
        wheel.tooth_errors_rad
    )
    assert rel < 0.03, f"tooth errors after stops and lost teeth: {rel:.2%}"
    assert abs(res.resonance_hz.mean() - 46.0) < 0.25
    assert 0.5 < res.valid_fraction < 1.0


def test_times_input_matches_counter_input():
    drive = simulate_drive(DriveScenario(legs=[Leg(30, 80)], wheels={"FL": WheelSetup()}), seed=5)
    wheel = drive.wheels["FL"]
    from_counter = run(wheel, TESTVEHICLE_1)
    ticks = np.diff(wheel.counter.astype(np.int64)) % 2**16
    times = np.concatenate(([0.0], np.cumsum(ticks) * 0.4e-6))
    from_times = process_wheel_times(times, teeth=48)
    np.testing.assert_allclose(
        from_times.resonance_hz,
        from_counter.resonance_hz,
        atol=1e-9,
        err_msg="the same events give the same track",
    )


@pytest.mark.parametrize(
    ("counter", "kwargs", "message"),
    [
        (np.linspace(0, 1000, 500), {}, "counter must be an integer array"),
        (np.arange(500), dict(teeth=1), "teeth must be >= 2"),
        (np.arange(500), dict(counter_bits=8), r"counter must lie in \[0, 2\*\*counter_bits\)"),
        (np.arange(10), {}, "counter has 10 tooth events; at least 192"),
        (np.arange(500) * 0, {}, "no valid stretch of driving"),
        (np.arange(500), dict(clock_period_s=-1.0), "clock_period_s must be a positive"),
    ],
)
def test_bad_input_raises_a_clear_value_error(counter, kwargs, message):
    with pytest.raises(ValueError, match=message):
        process_wheel(counter, **kwargs)


def test_bad_config():
    with pytest.raises(ValueError, match="interpolation must be one of"):
        WheelConfig(interpolation="cubic")
    with pytest.raises(ValueError, match="tooth_error_method must be one of"):
        WheelConfig(tooth_error_method="kalman")


def test_a_calibrated_ring_is_the_start_of_a_later_drive():
    from app.pipeline.tooth_errors import ToothErrorPrior

    ring = {"FL": WheelSetup(ring_seed=9)}
    first = simulate_drive(DriveScenario(legs=[Leg(120, 70), Leg(120, 100)], wheels=ring), seed=1)
    calibrated = run(first.wheels["FL"], TESTVEHICLE_1)
    prior = ToothErrorPrior(calibrated.tooth_errors_rad, calibrated.tooth_error_std_rad)
    later = simulate_drive(DriveScenario(legs=[Leg(20, 90)], wheels=ring), seed=2).wheels["FL"]
    own = process_wheel(later.counter, teeth=48)
    helped = process_wheel(later.counter, teeth=48, tooth_error_prior=prior)
    assert own.tooth_error_prior_shift is None and helped.tooth_error_prior_shift is not None
    err = [np.linalg.norm(r.tooth_errors_rad - later.tooth_errors_rad) for r in (own, helped)]
    assert err[1] < err[0], f"the prior helps a 20 s drive: {err}"
    with pytest.raises(ValueError, match="but teeth is 43"):
        process_wheel(later.counter, teeth=43, tooth_error_prior=prior)


def test_a_few_events_hours_apart_are_refused_before_the_grid_is_allocated():
    """Issue 9, defect 4: a tiny counter file on a vehicle with a long clock period (here 400
    events 3000 ticks of 10 ms apart) sized the uniform grid by its 3.3 hours: 2.9 M samples
    for 400 events. The limit is per event, so normal drives pass."""
    counter = (np.arange(400) * 3000) % 2**16
    with pytest.raises(ValueError, match=r"only 400 tooth events: 7,1\d\d uniform samples"):
        process_wheel(counter, teeth=48, clock_period_s=0.01)
    with pytest.raises(ValueError, match="max_grid_samples_per_event must be a positive"):
        WheelConfig(max_grid_samples_per_event=0)
    drive = simulate_drive(DriveScenario(legs=[Leg(20, 5)], wheels={"FL": WheelSetup()}), seed=6)
    slow = run(drive.wheels["FL"], TESTVEHICLE_1)  # 5 km/h: a walk still passes
    assert slow.n_events == drive.wheels["FL"].counter.size, "a slow drive is not refused"
