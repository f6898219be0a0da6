"""Judging drives against a nominal (app/pipeline/detection.py): the CUSUM tests."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.detection import (
    OK,
    UNCALIBRATED,
    UNKNOWN,
    WARNING,
    DetectionConfig,
    DetectorState,
    _drive_steps,
    _llr_step,
    assess,
    cusum,
    first_warnings_s,
)
from app.pipeline.nominal import Nominal, learn_nominal
from app.pipeline.vehicle import WHEELS
from tests.pipeline.tracks_helpers import RADIUS_M, drive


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


def test_the_state_carried_from_drive_to_drive_is_one_pass_over_all_their_steps(nominal):
    """The fold (what a vehicle's stored state continues) against the one-pass recursion over
    every drive's steps laid end to end, each drive's in time order."""
    config = DetectionConfig(recent_s=90.0)
    drives = [drive(seed=60 + i, seconds=70.0, shift={"RL": -0.3 * i}) for i in range(6)]
    state = DetectorState()
    for one in drives:
        state = state.after(one, nominal, config)
    offsets = np.cumsum([0.0] + [max(t.end_s for t in d.values()) for d in drives])
    for wheel in WHEELS:
        for test in ("absolute", "relative"):
            t, step, dev = [], [], []
            for k, one in enumerate(drives):
                steps = _drive_steps(one, nominal, config)[test == "relative"][wheel]
                order = np.argsort(steps.t_s, kind="stable")
                t.append(offsets[k] + steps.t_s[order])
                step.append(steps.step[order])
                dev.append(steps.deviation[order])
            t, step, dev = (np.concatenate(x) for x in (t, step, dev))
            g = cusum(step)
            carried = getattr(state.wheels[wheel], test)
            where = f"{wheel} {test}"
            assert_allclose(carried.statistic, g[-1], rtol=1e-12, err_msg=where)
            assert_allclose(carried.peak, g.max(), rtol=1e-12, err_msg=where)
            assert carried.n == t.size, where
            hit = np.flatnonzero(g >= config.threshold)
            if hit.size:
                assert carried.alarm.cumulative_s == round(float(t[hit[0]]), 1), where
            else:
                assert carried.alarm is None, where
            result = carried.result(state.driving_s, overlap=5.0, config=config)
            recent = t >= min(offsets[-1], t.max()) - config.recent_s
            assert_allclose(result.deviation, dev[recent].mean(), rtol=1e-12, err_msg=where)
    assert state.drives == len(drives) and state.driving_s == pytest.approx(offsets[-1])


def test_the_carried_state_stays_small_however_long_the_history(nominal):
    config = DetectionConfig()
    state = DetectorState()
    for i in range(30):
        state = state.after(drive(seed=90 + i, seconds=100.0), nominal, config)
    # At most `recent_s` of steps (one per 2-s block), plus the last window's late-dated ones.
    most = config.recent_s / config.block_s + config.window_s / config.block_s + 1
    for wheel, wheel_state in state.wheels.items():
        for test in (wheel_state.absolute, wheel_state.relative, wheel_state.radius):
            assert test.recent_t_s.size <= most, (wheel, test.recent_t_s.size)
            assert test.n > 1000, "every step counted, none kept"


def test_a_state_read_back_from_its_arrays_continues_exactly_as_the_original(nominal):
    config = DetectionConfig()
    first = [
        drive(seed=120, shift={"RR": -2.0}),
        {k: v for k, v in drive(seed=121).items() if k != "RL"},
    ]
    later = [drive(seed=122, shift={"FR": -1.5}), drive(seed=123, seconds=40.0)]
    state = DetectorState()
    for one in first:
        state = state.after(one, nominal, config)
    arrays = {name: np.array(a) for name, a in state.to_arrays().items()}  # as stored, copied
    restored = DetectorState.from_arrays(arrays)
    assert restored.to_arrays().keys() == state.to_arrays().keys()
    for one in later:
        state, restored = (s.after(one, nominal, config) for s in (state, restored))
    assert repr(restored.assessment(nominal, config)) == repr(state.assessment(nominal, config))
    verdict = restored.assessment(nominal, config)
    assert verdict.wheels["RR"].warning.drive_index == 0, "the alarm before the store is kept"
    assert verdict.wheels["FR"].warning.drive_index == 2, "and one after it is raised"
    empty = DetectorState.from_arrays(DetectorState().to_arrays())
    assert empty.drives == 0 and empty.wheels == {}


def test_a_grid_of_settings_warns_when_each_setting_judged_alone_does(nominal):
    # Losses the settings disagree on (a slow leak, 1 Hz in one tire, all four a little low),
    # a faster-rolling wheel for the fused radius test, and a nominal drive.
    leak = {"RR": lambda t: -1.5 * np.clip((t - 60.0) / 400.0, 0.0, 1.0)}
    drives = [
        drive(seed=41, shift=leak, seconds=600.0),
        drive(seed=42, shift={"FR": -1.0}, drift=0.3),
        drive(seed=43, shift=dict.fromkeys(WHEELS, -0.9), drift=-0.3),
        drive(seed=44),
    ]
    drives[1]["FR"] = faster(drives[1]["FR"], 1.002)
    base = DetectionConfig()
    grid = [
        replace(
            base,
            threshold=threshold,
            common_drift_hz=base.common_drift_hz * scale,
            wheel_drift_hz=base.wheel_drift_hz * scale,
        )
        for scale in (0.5, 1.0, 1.5)
        for threshold in (4.0, 10.0, 25.0)
    ]
    warned_somewhere = 0
    for k, tracks in enumerate(drives):
        fast = first_warnings_s(tracks, nominal, grid)
        for config, times in zip(grid, fast, strict=True):
            alone = DetectorState().after(tracks, nominal, config).assessment(nominal, config)
            expected = {
                w: None if v.warning is None else v.warning.at_s for w, v in alone.wheels.items()
            }
            assert times == expected, (k, config.threshold, config.common_drift_hz, times)
            warned_somewhere += sum(t is not None for t in times.values())
    assert warned_somewhere > 20, "the grid must hold settings that warn, or it shows nothing"
    with pytest.raises(TypeError, match=r"configs\[1\] must be a DetectionConfig"):
        first_warnings_s(drives[0], nominal, [base, {"threshold": 4.0}])


def test_bad_configs_and_tracks():
    with pytest.raises(ValueError, match="threshold"):
        DetectionConfig(threshold=0.0)
    with pytest.raises(ValueError, match="names must name every drive"):
        learn_nominal([drive(seed=1)], names=[], rolling_radius_m=RADIUS_M)


def season(nominal, days, drift_of_day, *, config=None, seconds=300.0, seed=400, every=2.0):
    """Drives every `every` days for `days`, each with its day's common drift (Hz), folded
    with their dates as the product folds a vehicle's history: the states after each."""
    from app.pipeline.detection import DetectorState

    config = config or DetectionConfig()
    state, states = DetectorState(), []
    for k, day in enumerate(np.arange(0.0, days, every)):
        tracks = drive(seed=seed + k, drift=drift_of_day(day), seconds=seconds)
        state = state.after(tracks, nominal, config, driven_day=20_000.0 + day)
        states.append(state)
    return states


def test_a_season_of_cold_is_followed_by_the_absolute_test_without_a_warning(nominal):
    """Issue 24: the common mode drifts -1.0 Hz over 8 weeks (temperature); the day adds
    ±0.3 Hz. Without following it the absolute test warns all four tires; with it, none."""
    rng = np.random.default_rng(5)
    days = rng.uniform(-0.3, 0.3, 60)
    cold = lambda day: -1.0 * day / 56 + days[int(day)]  # noqa: E731

    def warned(states):
        last = states[-1].assessment(nominal)
        return {w for w, v in last.wheels.items() if v.status == WARNING}

    fixed = season(nominal, 56, cold, config=DetectionConfig(seasonal_rate_hz_per_day=0))
    assert warned(fixed) == set(WHEELS), "a reference that stays put warns the whole car"
    followed = season(nominal, 56, cold)
    assert warned(followed) == set(), [s.seasonal_hz for s in followed]
    final = followed[-1].seasonal_hz
    assert -1.0 <= final < -0.6, f"the allowance followed most of the season: {final}"
    steps = np.diff([0.0] + [s.seasonal_hz for s in followed])
    assert np.all(np.abs(steps) <= 0.05 * 2 + 1e-9), "never faster than 0.05 Hz a day"
    again = type(followed[-1]).from_arrays(followed[-1].to_arrays())
    assert (again.seasonal_hz, again.seasonal_day) == (final, followed[-1].seasonal_day)


def test_a_loss_of_all_four_faster_than_a_season_is_warned_and_never_followed(nominal):
    """A slow leak of all four (0.3 Hz, 3 % a day: six times the allowed rate) is warned
    before 20 % is lost; once warned the allowance stops where it was."""
    states = season(nominal, 20, lambda day: -0.3 * day, every=1.0)
    first = next(k for k, s in enumerate(states) if s.assessment(nominal).status == WARNING)
    lost_hz = 0.3 * first
    # Followed at 0.05 Hz a day, it warns as the fixed reference would (~0.35 Hz allowance plus
    # the day's step); a rate of 0.5 Hz a day would follow it to 1.8 Hz (18 %) first.
    assert lost_hz <= 1.2, f"warned at {lost_hz:.1f} Hz (20 % is 2 Hz)"
    after = [s.seasonal_hz for s in states[first:]]
    assert after == [after[0]] * len(after), "a standing warning freezes the allowance"
    assert after[0] > -0.05 * first - 1e-9


def test_the_allowance_never_passes_its_cap_and_an_undated_drive_leaves_it(nominal):
    """Weeks at -2 Hz (the diffusion test's 20 %, reached slower than the rate): the
    allowance stops at 1 Hz, so the rest of the loss still warns."""
    states = season(nominal, 120, lambda day: max(-2.0, -0.04 * day))
    assert min(s.seasonal_hz for s in states) >= -1.0 - 1e-12
    assert states[-1].assessment(nominal).status == WARNING, "1 Hz beyond the cap warns"
    undated = states[10].after(drive(seed=999, drift=-0.5), nominal, DetectionConfig())
    assert (undated.seasonal_hz, undated.seasonal_day) == (
        states[10].seasonal_hz,
        states[10].seasonal_day,
    )
