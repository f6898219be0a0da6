import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.interpolation import (
    METHODS,
    epanechnikov,
    interpolate,
    interpolate_filter,
    interpolate_kernel,
    interpolate_linear,
    interpolate_speed,
    power_gain,
)
from app.pipeline.simulate import InterpolationSignal, simulate_interpolation_signal
from app.pipeline.tooth_errors import corrected_speed_rad_s


def irregular_events(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1.0e-3, 3.0e-3, n))
    return t


@pytest.mark.parametrize("method", METHODS)
def test_constant_input_gives_constant_output(method):
    # Weights sum to one, eq. (3.3): a constant is reproduced exactly by every method.
    t = irregular_events()
    out = interpolate(t, np.full(t.size, 7.25), fs_hz=240.0, method=method)
    finite = np.isfinite(out.values)
    assert finite.mean() > 0.95, f"{method}: output mostly defined"
    assert_allclose(out.values[finite], 7.25, rtol=1e-12, err_msg=f"{method} on a constant")


@pytest.mark.parametrize("method", METHODS)
def test_output_stays_within_input_range(method):
    # Convex weights: no overshoot for the kernel, linear; the causal filters may ring slightly.
    t = irregular_events(seed=1)
    x = np.random.default_rng(1).standard_normal(t.size)
    out = interpolate(t, x, fs_hz=240.0, method=method)
    v = out.values[np.isfinite(out.values)]
    margin = 0.0 if method in ("linear", "kernel") else 0.5
    assert v.min() >= x.min() - margin and v.max() <= x.max() + margin, method


def test_grid_is_absolute_and_inside_the_data():
    t = irregular_events() + 0.123
    out = interpolate_linear(t, np.sin(t), fs_hz=240.0)
    assert_allclose(
        out.t0_s * 240.0,
        np.round(out.t0_s * 240.0),
        atol=1e-9,
        err_msg="grid points are multiples of 1/fs",
    )
    assert out.t_s[0] >= t[0] and out.t_s[-1] <= t[-1]


def test_linear_interpolation_is_exact_for_a_line():
    t = irregular_events()
    out = interpolate_linear(t, 3.0 * t - 1.0, fs_hz=240.0)
    assert_allclose(out.values, 3.0 * out.t_s - 1.0, atol=1e-12, err_msg="(3.5) on a line")


def test_kernel_matches_a_direct_evaluation_of_eq_3_10():
    t = irregular_events(800, seed=2)
    x = np.random.default_rng(2).standard_normal(t.size)
    for d in (1 / 240, 2.5 / 240):
        out = interpolate_kernel(t, x, fs_hz=240.0, half_width_s=d)
        expected = np.empty(out.values.size)
        for i, g in enumerate(out.t_s):
            near = (t >= g - d) & (t < g + d)  # eq. (3.8)
            w = epanechnikov((t[near] - g) / d)
            expected[i] = np.sum(w * x[near]) / np.sum(w)
        assert_allclose(out.values, expected, rtol=1e-10, err_msg=f"(3.10), d = {d}")


def test_filter_matches_a_direct_evaluation_of_eq_3_19():
    t = irregular_events(600, seed=3)
    x = np.random.default_rng(3).standard_normal(t.size)
    out = interpolate_filter(t, x, fs_hz=240.0, cutoff_hz=55.0, n_weights=10)
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    a = 2 * np.pi * 55.0 / np.sqrt(2)
    for i, g in enumerate(out.t_s):
        k = np.searchsorted(t, g, side="right") - 1
        idx = np.arange(k - 10, k + 1)
        h = np.exp(-a * (g - t[idx])) * np.sin(a * (g - t[idx]))
        expected = np.sum(h * dt[idx] * x[idx]) / np.sum(h * dt[idx])
        assert out.values[i] == pytest.approx(expected, rel=1e-10), f"grid point {i}"


def performance_v(method, realization):
    """Eq. (3.24) with the best lag tau in 0..3 (Table 3.1 reports it)."""
    sig = simulate_interpolation_signal(duration_s=20.5, seed=realization)
    out = interpolate(sig.t_s, sig.x, fs_hz=120.0, method=method)
    desired = InterpolationSignal.desired(out.t_s)
    values = out.values
    best = np.inf
    for tau in range(4):
        d = desired[: desired.size - tau]
        y = values[tau:]
        ok = np.isfinite(y)
        best = min(best, float(np.mean((d[ok] - y[ok]) ** 2)))
    return best


def test_section_3_5_ranking_linear_is_worst_kernel_beats_oversampling():
    # Table 3.1 ranks linear > oversampled > kernel (in V); the absolute values are in
    # docs/reproduction.md. Two realisations suffice for the order.
    v = {m: np.mean([performance_v(m, r) for r in range(2)]) for m in METHODS}
    assert v["linear"] > v["oversampled_linear"] > v["kernel"], v
    assert v["linear"] > v["filter"], v


def test_power_gain_is_one_at_dc_and_falls_in_the_band():
    f = np.array([1e-3, 30.0, 60.0])
    for method in METHODS:
        g = power_gain(method, f, fs_hz=240.0)
        assert g[0] == pytest.approx(1.0, abs=1e-6), method
        assert g[2] <= g[1] <= 1.0 + 1e-9, method
    # The Epanechnikov kernel's transform at x = pi / 2 (60 Hz, d = 1/240): 3 (1 - 0) / x^3.
    x = np.pi / 2
    assert power_gain("kernel", np.array([60.0]), fs_hz=240.0)[0] == pytest.approx((3 / x**3) ** 2)


@pytest.mark.parametrize(("method", "tolerance"), [("kernel", 2e-4), ("oversampled_linear", 2e-3)])
def test_power_gain_is_what_the_interpolator_with_its_settings_does(method, tolerance):
    # Measured: a sine sampled at ~5000 irregular events/s through `interpolate` (the settings
    # the chain uses), its amplitude fitted on the grid. The oversampled method's linear stage
    # adds a roll-off of its own (< 0.2 % at 60 Hz) that `power_gain` leaves out.
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5, 1.5, 200_000) / 5000.0)
    for f_hz in (30.0, 45.0, 60.0):
        out = interpolate(t, np.sin(2 * np.pi * f_hz * t), fs_hz=240.0, method=method)
        inner = slice(200, -200)
        v, grid = out.values[inner], out.t_s[inner]
        basis = np.column_stack([np.sin(2 * np.pi * f_hz * grid), np.cos(2 * np.pi * f_hz * grid)])
        coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
        expected = power_gain(method, np.array([f_hz]), fs_hz=240.0)[0]
        assert_allclose(np.sum(coef**2), expected, atol=tolerance, err_msg=f"{method}, {f_hz} Hz")


@pytest.mark.parametrize(
    ("t", "x", "message"),
    [
        (np.array([0.0, 1.0, 1.0]), np.zeros(3), "strictly increasing"),
        (np.array([0.0, 1.0, 2.0]), np.zeros(2), "same shape"),
        (np.array([0.0, np.inf, 2.0]), np.zeros(3), "t_s must be finite"),
        (np.array([0.0, 1.0, 2.0]), np.array([0.0, np.nan, 1.0]), "x must be finite"),
        (np.array([0.0]), np.array([0.0]), "t_s needs at least 2"),
    ],
)
def test_bad_arguments(t, x, message):
    with pytest.raises(ValueError, match=message):
        interpolate_kernel(t, x, fs_hz=240.0)


def test_bad_method_and_rate():
    t = irregular_events(100)
    with pytest.raises(ValueError, match="method must be one of"):
        interpolate(t, t, fs_hz=240.0, method="spline")
    with pytest.raises(ValueError, match="fs_hz must be a positive"):
        interpolate(t, t, fs_hz=-1.0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("first_tooth", [0, 1, 17, 48 + 5])
def test_speed_on_the_grid_is_the_corrected_speed_interpolated(method, first_tooth):
    # The fused kernel path must be the composed chain to the bit: eq. (2.59) at each
    # interval's midpoint, then the interpolation.
    t = irregular_events(5000, seed=3)
    delta = np.random.default_rng(1).normal(0.0, 2e-3, 48)
    delta -= delta.mean()
    got = interpolate_speed(t, delta, first_tooth=first_tooth, fs_hz=240.0, method=method)
    speed = corrected_speed_rad_s(t, delta, first_tooth=first_tooth)
    want = interpolate(t[:-1] + 0.5 * np.diff(t), speed, fs_hz=240.0, method=method)
    assert got.t0_s == want.t0_s and got.fs_hz == want.fs_hz, (got.t0_s, want.t0_s)
    np.testing.assert_array_equal(got.values, want.values, err_msg=f"{method}, {first_tooth}")


def test_speed_on_the_grid_refuses_times_that_do_not_increase():
    t = irregular_events(200)
    t[120] = t[119]
    with pytest.raises(ValueError, match="t_s must be strictly increasing"):
        interpolate_speed(t, np.zeros(48), first_tooth=1, fs_hz=240.0)
    with pytest.raises(ValueError, match="tooth_errors_rad must be finite"):
        interpolate_speed(irregular_events(200), np.full(48, np.nan), first_tooth=1, fs_hz=240.0)
