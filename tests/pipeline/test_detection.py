from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.detection import (
    OK,
    UNCALIBRATED,
    UNKNOWN,
    WARNING,
    CalibrationError,
    DetectionConfig,
    Nominal,
    WheelTrack,
    _llr_step,
    assess,
    cusum,
    learn_nominal,
    radius_epsilon,
)
from app.pipeline.vehicle import WHEELS

RADIUS_M = 0.31
NOMINAL = {"FL": 45.2, "FR": 44.9, "RL": 45.5, "RR": 45.0}


def kmh_to_rad_s(v_kmh):
    return np.asarray(v_kmh, dtype=float) / 3.6 / RADIUS_M


def track(
    f_hz,
    seconds=300.0,
    seed=0,
    std_hz=0.2,
    speed_kmh=80.0,
    speed_factor=1.0,
    block_s=2.0,
    window=5,
):
    """A track like the pipeline's: one estimate per 2-s block, each the mean of the window's
    5 blocks (so neighbours share 4/5 of their noise), with its standard error; and a 10 Hz
    speed profile. `f_hz` and `speed_kmh` may be functions of time."""
    rng = np.random.default_rng(seed)
    n = int(seconds / block_s)
    t = (np.arange(n) + 0.5) * block_s
    blocks = rng.normal(0.0, std_hz * np.sqrt(window), n + window - 1)
    noise = np.convolve(blocks, np.ones(window) / window, mode="valid")
    v = speed_kmh(t) if callable(speed_kmh) else np.full(n, speed_kmh)
    f = (f_hz(t) if callable(f_hz) else np.full(n, f_hz)) + noise
    profile_t = np.arange(0.05, seconds, 0.1)
    profile_v = speed_kmh(profile_t) if callable(speed_kmh) else np.full(profile_t.size, speed_kmh)
    return WheelTrack(
        t_s=t,
        resonance_hz=f,
        std_hz=np.full(n, std_hz),
        speed_rad_s=kmh_to_rad_s(v),
        profile_t_s=profile_t,
        profile_speed_rad_s=kmh_to_rad_s(profile_v) * speed_factor,
    )


def drive(seed=0, shift=None, drift=0.0, seconds=300.0, slope=-0.005, speed_kmh=None, **kw):
    """Four wheels at their nominal (+ the day's drift, + a speed slope), `shift` per wheel."""
    shift = shift or {}
    speed = speed_kmh or (lambda t: 80 + 25 * np.sin(2 * np.pi * t / 200))
    out = {}
    for i, wheel in enumerate(WHEELS):
        base = NOMINAL[wheel] + drift

        def f(t, base=base, wheel=wheel):
            s = shift.get(wheel, 0.0)
            change = s(t) if callable(s) else s
            v = speed(t) if callable(speed) else speed
            return base + slope * (v - 80) + change

        out[wheel] = track(f, seconds=seconds, seed=seed * 10 + i, speed_kmh=speed, **kw)
    return out


@pytest.fixture(scope="module")
def nominal():
    return learn_nominal([drive(seed=1)], names=["drive 1"], rolling_radius_m=RADIUS_M)


def test_cusum_is_pages_recursion():
    assert cusum(np.array([1.0, -3.0, 2.0, 2.0])).tolist() == [1.0, 0.0, 2.0, 4.0]
    steps = np.random.default_rng(0).normal(-0.1, 1.0, 1000)
    g, expected = 0.0, []
    for z in steps:
        g = max(0.0, g + z)
        expected.append(g)
    assert_allclose(cusum(steps), expected, atol=1e-9, err_msg="g_k = max(0, g_k-1 + z_k)")
    assert (cusum(steps) >= 0).all()


def test_llr_step_known_answer_and_clipping():
    config = DetectionConfig(threshold=10.0, min_alarm_steps=5, max_step_sigma=3.0)
    # d / s^2 (-x - A - d / 2) = 1 / 1 (1.5 - 0 - 0.5) = 1, weighted 0.5
    step = _llr_step(np.array([-1.5]), np.array([1.0]), 0.0, 1.0, config, weight=0.5)
    assert step[0] == pytest.approx(0.5)
    # A wild estimate carries at most 3 standard errors of evidence...
    lenient = DetectionConfig(threshold=100.0, min_alarm_steps=5, max_step_sigma=3.0)
    wild = _llr_step(np.array([-100.0]), np.array([1.0]), 0.0, 1.0, lenient, weight=1.0)
    assert wild[0] == pytest.approx(3.0)
    # ...and however precise it claims to be, at most threshold / min_alarm_steps.
    precise = _llr_step(np.array([-100.0]), np.array([1e-3]), 0.0, 1.0, config, weight=1.0)
    assert precise[0] == pytest.approx(2.0)


def test_calibration_learns_nominal_spread_and_slope(nominal):
    for wheel, cal in nominal.wheels.items():
        at_ref = NOMINAL[wheel] - 0.005 * (cal.reference_speed_kmh - 80)
        assert abs(cal.resonance_hz - at_ref) < 3 * cal.resonance_hz_se + 1e-3, wheel
        assert 0.02 < cal.resonance_hz_se < 0.1, "5 min: good to ~0.05 Hz"
        assert cal.speed_slope_se is not None
        assert abs(cal.speed_slope_hz_per_kmh + 0.005) < 3 * cal.speed_slope_se, wheel
        assert 0.7 < cal.noise_scale < 1.3, "standard errors honest: scale ~1"
        assert cal.resonance_hz_std == pytest.approx(0.2, rel=0.3), "the single-estimate spread"
        assert cal.driving_s == pytest.approx(300.0, abs=2.0)
    assert nominal.radius is not None and abs(nominal.radius.epsilon) < 1e-9


def test_a_constant_speed_shows_no_slope():
    flat = learn_nominal([drive(seed=2, speed_kmh=90.0)], names=["d"], rolling_radius_m=RADIUS_M)
    for cal in flat.wheels.values():
        assert cal.speed_slope_hz_per_kmh == 0.0 and cal.speed_slope_se is None
        assert cal.reference_speed_kmh == pytest.approx(90.0)


def test_calibration_refusals_name_the_drive_and_wheel():
    short = drive(seed=3, seconds=60.0)
    with pytest.raises(CalibrationError, match=r"drive 8: FL has only 60 s .* needs 120 s") as e:
        learn_nominal([drive(seed=1), short], names=["drive 7", "drive 8"], rolling_radius_m=0.31)
    assert e.value.drive_index == 1
    slow = drive(seed=3, speed_kmh=20.0)
    with pytest.raises(CalibrationError, match="above 30 km/h"):
        learn_nominal([slow], names=["drive 9"], rolling_radius_m=RADIUS_M)
    soft = drive(seed=4, shift={"RL": -2.0})  # RL was at 80 %
    with pytest.raises(CalibrationError, match=r"disagree on RL by 2\.\d\d Hz") as e:
        learn_nominal([drive(seed=1), soft], names=["drive 7", "drive 8"], rolling_radius_m=0.31)
    assert "was RL of drive 8 at nominal pressure" in str(e.value)
    three = [drive(seed=1), drive(seed=5), drive(seed=6, shift={"FR": -1.5})]
    with pytest.raises(CalibrationError, match=r"drive 6: FR sits -1\.\d\d Hz") as e:
        learn_nominal(three, names=["drive 4", "drive 5", "drive 6"], rolling_radius_m=0.31)
    assert e.value.drive_index == 2
    low_day = drive(seed=4, drift=-1.5)  # all four tires low: a drift no day explains
    with pytest.raises(CalibrationError, match="on all wheels together"):
        learn_nominal([drive(seed=1), low_day], names=["a", "b"], rolling_radius_m=RADIUS_M)
    with pytest.raises(CalibrationError, match="at least one drive"):
        learn_nominal([], names=[], rolling_radius_m=RADIUS_M)
    with pytest.raises(ValueError, match="rolling_radius_m"):
        learn_nominal([drive(seed=1)], names=["a"], rolling_radius_m=0.0)


def test_two_days_calibrate_together_and_average_the_day(nominal):
    days = [drive(seed=1, drift=0.25), drive(seed=7, drift=-0.25)]
    both = learn_nominal(days, names=["a", "b"], rolling_radius_m=RADIUS_M)
    for wheel, cal in both.wheels.items():
        assert abs(cal.resonance_hz - nominal.wheels[wheel].resonance_hz) < 0.15
        assert cal.resonance_hz_se > 0.1, "the day-to-day scatter is part of its uncertainty"


def test_nominal_round_trips_through_a_dict(nominal):
    assert Nominal.from_dict(nominal.to_dict()) == nominal


def test_nominal_days_do_not_warn(nominal):
    for drift in (-0.3, 0.0, 0.3):
        for seed in (11, 12, 13):
            result = assess([drive(seed=seed, drift=drift, seconds=900)], nominal)
            assert result.status == OK, (
                drift,
                seed,
                {w: v.warning for w, v in result.wheels.items()},
            )
            assert result.common_mode_hz == pytest.approx(drift, abs=0.15)
            for v in result.wheels.values():
                assert v.absolute.peak < 0.5 * result.threshold
                assert v.relative.peak < 0.5 * result.threshold


def test_a_loss_in_one_tire_warns_that_tire_only(nominal):
    # -2 Hz (20 %) from 100 s on; the day +0.3 Hz. The deviation is the last 5 minutes'.
    step = {"RL": lambda t: np.where(t >= 100, -2.0, 0.0)}
    result = assess([drive(seed=21, shift=step, drift=0.3, seconds=600.0)], nominal)
    assert result.status == WARNING
    warned = {w for w, v in result.wheels.items() if v.status == WARNING}
    assert warned == {"RL"}
    alarm = result.wheels["RL"].warning
    assert 100 < alarm.at_s < 130, "a 2 Hz step is found within a window and a few estimates"
    assert result.wheels["RL"].deviation_hz == pytest.approx(-1.7, abs=0.25)


def test_a_loss_in_all_four_tires_warns_all_four(nominal):
    result = assess([drive(seed=22, shift=dict.fromkeys(WHEELS, -2.0), drift=-0.3)], nominal)
    assert {w for w, v in result.wheels.items() if v.status == WARNING} == set(WHEELS)
    for v in result.wheels.values():
        assert v.absolute.alarm is not None, "the absolute test sees a common loss"
        assert v.relative.alarm is None, "the relative one cannot"
        assert v.warning.at_s < 30


def test_ten_percent_in_one_tire_is_found_by_the_relative_test(nominal):
    result = assess([drive(seed=23, shift={"FR": -1.0}, drift=0.3)], nominal)
    assert {w for w, v in result.wheels.items() if v.status == WARNING} == {"FR"}
    fr = result.wheels["FR"]
    assert fr.absolute.alarm is None, "-1 Hz + 0.3 Hz day: within the absolute allowance"
    assert fr.relative.alarm is not None and fr.warning.at_s < 120


def test_too_few_estimates_is_unknown_and_unknown_wheels_are_uncalibrated(nominal):
    short = drive(seed=24, seconds=6.0)
    result = assess([short], nominal)
    assert result.status == UNKNOWN and {v.status for v in result.wheels.values()} == {UNKNOWN}
    partial = Nominal(
        wheels={w: n for w, n in nominal.wheels.items() if w != "RR"},
        radius=None,
        rolling_radius_m=RADIUS_M,
    )
    result = assess([drive(seed=25)], partial)
    assert result.wheels["RR"].status == UNCALIBRATED and result.status == UNKNOWN
    assert result.wheels["FL"].status == OK


def faster(track, factor):
    """The same track on a wheel that turns `factor` times faster (a smaller rolling radius)."""
    return replace(track, profile_speed_rad_s=track.profile_speed_rad_s * factor)


def test_the_wheel_radius_never_warns_alone(nominal):
    # FL rolls 0.3 % faster (a softer tire's smaller radius) but its resonance is nominal.
    tracks = drive(seed=26)
    tracks["FL"] = faster(tracks["FL"], 1.003)
    result = assess([tracks], nominal)
    assert result.status == OK
    radius = result.wheels["FL"].radius
    assert radius is not None and radius.alarm is not None, "alone it would call FL (or RR) low"
    assert radius.deviation == pytest.approx(0.003, rel=0.05)
    assert result.wheels["RR"].radius.alarm is not None, "it cannot tell FL from RR"


def test_the_wheel_radius_speeds_up_a_resonance_warning(nominal):
    tracks = drive(seed=27, shift={"FL": -0.9})
    fused = assess([tracks], nominal)
    tracks["FL"] = faster(tracks["FL"], 1.002)
    both = assess([tracks], nominal)
    alone = assess([tracks], nominal, config=DetectionConfig(fuse_radius=False))
    assert both.wheels["FL"].warning.at_s < alone.wheels["FL"].warning.at_s
    assert fused.wheels["FL"].warning.at_s == alone.wheels["FL"].warning.at_s
    assert {w for w, v in both.wheels.items() if v.status == WARNING} == {"FL"}, "RR not blamed"


def test_drives_judged_together_carry_the_evidence_over(nominal):
    first = drive(seed=31, seconds=120.0)
    second = drive(seed=32, seconds=200.0, shift={"RR": -2.0})
    result = assess([first, second], nominal)
    alarm = result.wheels["RR"].warning
    assert alarm is not None and alarm.drive_index == 1
    assert alarm.at_s < 30 and alarm.cumulative_s == pytest.approx(120.0 + alarm.at_s, abs=0.2)
    assert result.driving_s == pytest.approx(320.0, abs=1.0)


def test_radius_epsilon_is_eq_5_2_exactly():
    tracks = {
        w: track(45.0, seconds=20.0, speed_factor=factor)
        for w, factor in zip(WHEELS, (1.002, 1.0, 0.999, 1.0), strict=True)
    }
    t, eps = radius_epsilon(tracks)
    assert t.size == 10
    assert_allclose(eps, 1.002 - 0.999, rtol=1e-9, err_msg="w_FL/w_FR - w_RL/w_RR")
    del tracks["RR"]
    assert radius_epsilon(tracks)[1].size == 0, "needs all four wheels"


def test_bad_configs_and_tracks():
    with pytest.raises(ValueError, match="threshold"):
        DetectionConfig(threshold=0.0)
    with pytest.raises(ValueError, match="std_hz must have as many entries"):
        WheelTrack(np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="names must name every drive"):
        learn_nominal([drive(seed=1)], names=[], rolling_radius_m=RADIUS_M)
