import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.events import Segment, timeline_from_counter
from app.pipeline.interpolation import interpolate_kernel
from app.pipeline.simulate import DriveScenario, Leg, Nuisances, WheelSetup, simulate_drive
from app.pipeline.spectra import periodogram
from app.pipeline.tooth_errors import (
    ToothErrorPrior,
    circular_correlation,
    corrected_speed_rad_s,
    estimate_tooth_errors,
    fourier_series_correction,
    pool_tooth_errors,
    revolution_speed_rad_s,
)
from tests.pipeline.helpers import (
    event_times_constant_acceleration,
    event_times_constant_speed,
    ring_errors,
)

TEETH = 48


@pytest.mark.parametrize("teeth", [43, 48])
@pytest.mark.parametrize("centred", [True, False])
def test_revolution_speed_is_exact_at_constant_speed(teeth, centred):
    delta = ring_errors(teeth)
    t = event_times_constant_speed(80.0, 20 * teeth, delta)
    speed = revolution_speed_rad_s(t, teeth=teeth, centred=centred)
    finite = np.isfinite(speed)
    assert finite.sum() >= t.size - 1 - teeth, "at most one revolution of context is lost"
    assert_allclose(speed[finite], 80.0, rtol=1e-12, err_msg="eq. (2.37): errors cancel over a rev")


def test_centred_revolution_cancels_acceleration_better_than_causal():
    # Section 2.3.1 / Figure 2.10: the causal revolution's error is ~10x the centred one's.
    delta = np.zeros(TEETH)
    t = event_times_constant_acceleration(70.0, 6.0, 40 * TEETH, delta)
    mid = t[:-1] + 0.5 * np.diff(t)
    true_speed = 70.0 + 6.0 * mid
    errors = {}
    for centred in (True, False):
        est = revolution_speed_rad_s(t, teeth=TEETH, centred=centred)
        errors[centred] = np.nanmax(np.abs(est - true_speed))
    assert errors[True] * 10 < errors[False], errors


@pytest.mark.parametrize("method", ["batch", "rls", "lms"])
def test_exact_tooth_errors_at_constant_speed(method):
    # No noise and constant speed: y_k = -delta exactly (2.44), so every method recovers delta.
    delta = ring_errors(TEETH, seed=1)
    t = event_times_constant_speed(90.0, 400 * TEETH, delta)
    est = estimate_tooth_errors(t, teeth=TEETH, method=method, step=0.5)
    assert_allclose(
        est.tooth_errors_rad,
        delta,
        rtol=0,
        atol=1e-10,
        err_msg=f"{method}: tooth errors at constant speed",
    )
    assert abs(est.tooth_errors_rad.sum()) < 1e-15, "eq. (2.39): errors sum to zero"


def test_constrained_least_squares_with_unequal_counts():
    # Teeth seen a different number of times: the constrained solution still sums to zero and,
    # for noise-free data, is exact.
    delta = ring_errors(TEETH, seed=2)
    t = event_times_constant_speed(60.0, 30 * TEETH + 17, delta)
    est = estimate_tooth_errors(t, teeth=TEETH)
    assert len(set(est.samples_per_tooth.tolist())) == 2, "the counts really are unequal"
    assert_allclose(est.tooth_errors_rad, delta, atol=1e-10, err_msg="unequal counts")
    assert abs(est.tooth_errors_rad.sum()) < 1e-15


def rls_loop_reference(measurements, forgetting, p0=1e12):
    """Textbook scalar RLS per tooth (phi = 1 on the sign-flipped measurement)."""
    theta = np.zeros(measurements.shape[1])
    p = np.full(measurements.shape[1], p0)
    for row in measurements:
        gain = p / (forgetting + p)
        theta = theta + gain * (row - theta)
        p = (p - gain * p) / forgetting
    return theta - theta.mean()


@pytest.mark.parametrize("forgetting", [1.0, 0.99])
def test_recursive_estimate_equals_an_rls_loop(forgetting):
    rng = np.random.default_rng(3)
    delta = ring_errors(TEETH, seed=3)
    t = event_times_constant_speed(80.0, 200 * TEETH + 1, delta)
    t = t + rng.normal(0, 2e-7, t.size)  # timing noise
    est = estimate_tooth_errors(t, teeth=TEETH, method="rls", forgetting=forgetting)
    # Rebuild the same measurements: y = alpha - omega0 dt, whole revolutions from tooth 0.
    omega0 = revolution_speed_rad_s(t, teeth=TEETH)
    ok = np.flatnonzero(np.isfinite(omega0))
    y = 2 * np.pi / TEETH - omega0[ok] * np.diff(t)[ok]
    first = (ok[0] + 1) % TEETH
    skip = (-first) % TEETH
    rows = y[skip : skip + (y.size - skip) // TEETH * TEETH].reshape(-1, TEETH)
    reference = rls_loop_reference(-rows, forgetting)
    assert_allclose(
        est.tooth_errors_rad,
        reference,
        rtol=1e-6,
        atol=1e-12,
        err_msg="lfilter form of RLS equals the recursion",
    )
    assert est.history_rad.shape == rows.shape


def test_lms_with_unit_step_keeps_only_the_last_revolution():
    delta = ring_errors(TEETH, seed=4)
    t = event_times_constant_speed(80.0, 50 * TEETH, delta)
    with pytest.raises(ValueError, match="step must lie in"):
        estimate_tooth_errors(t, teeth=TEETH, method="lms", step=1.0)
    est = estimate_tooth_errors(t, teeth=TEETH, method="lms", step=0.999999)
    assert_allclose(est.tooth_errors_rad, delta, atol=1e-9, err_msg="LMS step ~1")


def test_simulated_drive_tooth_errors_within_two_percent_after_two_minutes():
    scenario = DriveScenario(
        legs=[Leg(40, 60), Leg(40, 100), Leg(40, 80)], wheels={"FL": WheelSetup()}
    )
    drive = simulate_drive(scenario, seed=11)
    wheel = drive.wheels["FL"]
    tl = timeline_from_counter(wheel.counter, teeth=TEETH, clock_period_s=0.4e-6)
    est = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments)
    rel = np.linalg.norm(est.tooth_errors_rad - wheel.tooth_errors_rad) / np.linalg.norm(
        wheel.tooth_errors_rad
    )
    assert rel < 0.02, f"tooth errors off by {rel:.2%} after 2 minutes"
    # The reported standard errors are honest: the errors are within ~4 sigma.
    z = (est.tooth_errors_rad - wheel.tooth_errors_rad) / est.tooth_error_std_rad
    assert np.abs(z).max() < 5, np.abs(z).max()


def test_misnumbered_segment_is_realigned_by_its_error_pattern():
    delta = ring_errors(TEETH, seed=5)
    t1 = event_times_constant_speed(80.0, 100 * TEETH, delta)
    # The second stretch starts 7 teeth later than the count says (a stop hid 7 events).
    t_all = event_times_constant_speed(80.0, 210 * TEETH + 7, delta)
    t2 = t_all[100 * TEETH + 7 :] + 30.0
    t = np.concatenate([t1, t2])
    segs = [Segment(0, t1.size, 0), Segment(t1.size, t.size, 0)]
    est = estimate_tooth_errors(t, teeth=TEETH, segments=segs)
    assert est.tooth_offsets == (0, 7)
    assert_allclose(est.tooth_errors_rad, delta, atol=1e-10, err_msg="pooled after realigning")


def test_corrected_speed_invariants():
    delta = ring_errors(TEETH, seed=6)
    t = event_times_constant_speed(75.0, 10 * TEETH, delta)
    raw = corrected_speed_rad_s(t, np.zeros(TEETH))
    assert_allclose(raw, (2 * np.pi / TEETH) / np.diff(t), rtol=1e-14, err_msg="(2.15)")
    fixed = corrected_speed_rad_s(t, delta, first_tooth=1)
    assert_allclose(fixed, 75.0, rtol=1e-12, err_msg="(2.59) removes the periodic error")
    assert np.std(raw) > 0.1, "the raw speed does carry the periodic error"


def test_fourier_series_removes_only_the_harmonics_in_the_band():
    # Thesis example: at 70 rad/s the orders 3, 4, 5 (33, 45, 56 Hz) fall into 30-60 Hz.
    delta = ring_errors(TEETH, seed=7)
    rng = np.random.default_rng(7)
    t = event_times_constant_speed(70.0, 3000 * TEETH, delta) + rng.normal(0, 1e-7, 3000 * TEETH)
    fs = fourier_series_correction(t, teeth=TEETH, band_hz=(30.0, 60.0))
    assert fs.harmonics.tolist() == [3, 4, 5]
    raw = corrected_speed_rad_s(t, np.zeros(TEETH))
    mid = t[:-1] + 0.5 * np.diff(t)
    rev_hz = 70.0 / (2 * np.pi)

    def harmonic_power(speed, order):
        u = interpolate_kernel(mid, speed, fs_hz=240.0)
        f, p = periodogram(u.values - u.values.mean(), 240.0)
        near = np.abs(f - order * rev_hz) < 0.05
        return p[near].sum()

    for order in (3, 4, 5):
        drop_db = 10 * np.log10(harmonic_power(raw, order) / harmonic_power(fs.speed_rad_s, order))
        assert drop_db > 30, f"order {order} attenuated by only {drop_db:.1f} dB"
    for order in (1, 2, 6):
        ratio = harmonic_power(fs.speed_rad_s, order) / harmonic_power(raw, order)
        assert 0.9 < ratio < 1.1, f"order {order} outside the band must stay, ratio {ratio:.2f}"


def test_auto_calibration_attenuates_error_harmonics_by_30_db_on_a_drive():
    scenario = DriveScenario(legs=[Leg(120, 80)], wheels={"FL": WheelSetup()})
    wheel = simulate_drive(scenario, seed=12).wheels["FL"]
    tl = timeline_from_counter(wheel.counter, teeth=TEETH, clock_period_s=0.4e-6)
    est = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments)
    seg = tl.segments[0]
    t = tl.t_s[seg.start : seg.stop]
    mid = t[:-1] + 0.5 * np.diff(t)
    first = (seg.start + 1) % TEETH
    ideal = corrected_speed_rad_s(t, wheel.tooth_errors_rad, first_tooth=first)
    rev_hz = np.median(ideal) / (2 * np.pi)

    def harmonic_power(tooth_errors):
        # The speed error left by imperfect tooth errors, (delta - estimate) / dt, is exactly the
        # periodic error; its periodogram has lines at the revolution harmonics (2.32) and
        # nothing else, so no floor needs subtracting.
        error = corrected_speed_rad_s(t, tooth_errors, first_tooth=first) - ideal
        u = interpolate_kernel(mid, error, fs_hz=240.0)
        f, p = periodogram(u.values, 240.0)
        lines = np.zeros(f.size, dtype=bool)
        for m in range(1, int(110 / rev_hz) + 1):
            lines |= np.abs(f - m * rev_hz) < 0.1
        return p[lines].sum()

    drop_db = 10 * np.log10(harmonic_power(np.zeros(TEETH)) / harmonic_power(est.tooth_errors_rad))
    assert drop_db >= 30, f"tooth-error harmonics attenuated by only {drop_db:.1f} dB"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(method="kalman"), "method must be one of"),
        (dict(forgetting=0.0), "forgetting must lie in"),
        (dict(step=0.0), "step must lie in"),
        (dict(teeth=1), "teeth must be >= 2"),
    ],
)
def test_bad_arguments(kwargs, message):
    t = event_times_constant_speed(80.0, 10 * TEETH, np.zeros(TEETH))
    args = dict(teeth=TEETH) | kwargs
    with pytest.raises(ValueError, match=message):
        estimate_tooth_errors(t, **args)


def test_bad_times():
    with pytest.raises(ValueError, match="t_s must be finite"):
        estimate_tooth_errors(np.array([0.0, np.nan, 1.0]), teeth=TEETH)
    with pytest.raises(ValueError, match="no full revolution"):
        estimate_tooth_errors(np.linspace(0, 1, TEETH), teeth=TEETH)
    with pytest.raises(ValueError, match="strictly increasing"):
        corrected_speed_rad_s(np.array([0.0, 1.0, 1.0]), np.zeros(TEETH))


def test_circular_correlation_finds_the_shift():
    ref = ring_errors(TEETH, seed=4)
    for k in (0, 1, 17, 47):
        corr = circular_correlation(np.roll(ref, k), ref)
        # np.roll(ref, k)[i + k] == ref[i]: the shift that lines it up is k
        assert int(np.argmax(corr)) == k
        assert corr.max() == pytest.approx(1.0, abs=1e-12)
    assert not circular_correlation(np.zeros(TEETH), ref).any(), "a flat pattern matches nothing"
    with pytest.raises(ValueError, match="differ in length"):
        circular_correlation(ref[:-1], ref)


def ring_drive(seconds, seed, speed_kmh=130.0, resonance_hz=38.0, legs=None):
    """One wheel on ring 5, the log starting at a random tooth of it."""
    setup = WheelSetup(ring_seed=5, nominal_resonance_hz=resonance_hz)
    scenario = DriveScenario(legs=legs or [Leg(seconds, speed_kmh)], wheels={"FL": setup})
    wheel = simulate_drive(scenario, seed=seed).wheels["FL"]
    timeline = timeline_from_counter(
        wheel.counter.astype(np.int64), teeth=TEETH, clock_period_s=0.4e-6
    )
    return wheel, timeline


def relative_error(estimate, truth):
    return np.linalg.norm(estimate - truth) / np.linalg.norm(truth)


def test_a_prior_makes_a_short_drive_as_good_as_a_long_one():
    # The thesis' worst case (section 2.3.1): constant 130 km/h with a 38 Hz resonance, whose
    # harmonics fold near DC per tooth, so a short drive's own estimate stays biased.
    long_wheel, long_tl = ring_drive(0, 1, legs=[Leg(100, 60), Leg(100, 100), Leg(100, 80)])
    calibration = estimate_tooth_errors(long_tl.t_s, teeth=TEETH, segments=long_tl.segments)
    long_error = relative_error(calibration.tooth_errors_rad, long_wheel.tooth_errors_rad)
    prior = ToothErrorPrior(calibration.tooth_errors_rad, calibration.tooth_error_std_rad)
    wheel, tl = ring_drive(15.0, 4)
    own = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments)
    helped = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments, prior=prior)
    own_error = relative_error(own.tooth_errors_rad, wheel.tooth_errors_rad)
    helped_error = relative_error(helped.tooth_errors_rad, wheel.tooth_errors_rad)
    assert own.prior_shift is None and helped.prior_shift is not None
    assert helped_error < 0.5 * own_error, (own_error, helped_error)
    assert helped_error < 2 * long_error + 0.005, "about as good as the long calibration drive"
    assert abs(helped.tooth_errors_rad.sum()) < 1e-15, "sum(delta) == 0 (2.39) still holds"
    assert (helped.tooth_error_std_rad < own.tooth_error_std_rad).all()


def test_a_long_drive_overrules_a_prior_that_is_wrong():
    wheel, tl = ring_drive(120.0, 6, speed_kmh=80.0, resonance_hz=45.0)
    own = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments)
    # The right pattern with a 20 % error on every tooth: the prior is found and used, but the
    # drive's own two minutes carry more weight than a prior wrong beyond its stated accuracy.
    skewed = ToothErrorPrior(
        np.roll(wheel.tooth_errors_rad, 3) * 1.2, np.full(TEETH, 1e-7), floor_rad=1e-5
    )
    mixed = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments, prior=skewed)
    assert mixed.prior_shift == 3, "np.roll(truth, 3) lines up with a shift of 3"
    assert relative_error(mixed.tooth_errors_rad, wheel.tooth_errors_rad) < 0.1
    unrelated = ToothErrorPrior(ring_errors(TEETH, seed=99), np.full(TEETH, 1e-6))
    ignored = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments, prior=unrelated)
    assert ignored.prior_shift is None, "another ring's pattern is not found, so not used"
    assert_allclose(ignored.tooth_errors_rad, own.tooth_errors_rad, err_msg="own estimate kept")


def test_prior_bad_arguments():
    t = event_times_constant_speed(80.0, 20 * TEETH, ring_errors(TEETH))
    good = ToothErrorPrior(ring_errors(TEETH), np.full(TEETH, 1e-6))
    with pytest.raises(ValueError, match="but teeth is 43"):
        estimate_tooth_errors(t, teeth=43, prior=good)
    with pytest.raises(ValueError, match="prior needs method='batch'"):
        estimate_tooth_errors(t, teeth=TEETH, method="rls", prior=good)
    with pytest.raises(ValueError, match="differ in length"):
        ToothErrorPrior(np.zeros(TEETH), np.zeros(TEETH - 1))
    with pytest.raises(ValueError, match="prior standard errors"):
        ToothErrorPrior(np.zeros(TEETH), np.full(TEETH, -1.0))


def test_pooling_lines_drives_up_and_weights_them():
    truth = ring_errors(TEETH, seed=7)
    rng = np.random.default_rng(3)
    noisy = [
        (np.roll(truth, k) + rng.normal(0, s, TEETH), np.full(TEETH, s))
        for k, s in ((0, 1e-6), (5, 4e-6), (30, 4e-6))
    ]
    pooled, std = pool_tooth_errors(noisy)
    assert relative_error(pooled, truth) < 0.01, "in the most precise drive's numbering"
    assert_allclose(std, 1 / np.sqrt(1 / 1e-6**2 + 2 / 4e-6**2), rtol=1e-9)
    assert abs(pooled.sum()) < 1e-15
    with pytest.raises(ValueError, match="does not match"):
        pool_tooth_errors([noisy[0], (ring_errors(TEETH, seed=8), np.full(TEETH, 1e-6))])
    with pytest.raises(ValueError, match="same number of teeth"):
        pool_tooth_errors([noisy[0], (np.zeros(43), np.ones(43))])
    with pytest.raises(ValueError, match="at least one"):
        pool_tooth_errors([])


def test_realistic_nuisances_leave_the_tooth_errors_readable():
    scenario = DriveScenario(
        legs=[Leg(120, 70), Leg(120, 110)],
        wheels={"FL": WheelSetup(ring_seed=2)},
        nuisances=Nuisances.realistic(),
    )
    wheel = simulate_drive(scenario, seed=3).wheels["FL"]
    tl = timeline_from_counter(wheel.counter.astype(np.int64), teeth=TEETH, clock_period_s=0.4e-6)
    est = estimate_tooth_errors(tl.t_s, teeth=TEETH, segments=tl.segments)
    # Imbalance is a once-per-revolution ripple that grows with speed: it biases the estimate a
    # little (thesis section 6.2), but the ring's pattern dominates.
    assert relative_error(est.tooth_errors_rad, wheel.tooth_errors_rad) < 0.1
