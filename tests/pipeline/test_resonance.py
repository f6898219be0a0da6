import numpy as np
import pytest
import scipy.optimize
import scipy.signal
from numpy.testing import assert_allclose

from app.pipeline import estimate_resonance, fit_resonance
from app.pipeline.resonance import (
    METHODS,
    ar2_pole_frequency_hz,
    fft_peak_hz,
    fit_arma22,
    forgetting_filter,
    rls_ar2_track,
    yule_walker_ar2,
)
from app.pipeline.simulate import M1, M2, simulate_ar_model
from tests.pipeline.references import statsmodels_reference

FS = 240.0
N = 8192
TRUE_SEPARATION_HZ = M1.resonance_hz(FS) - M2.resonance_hz(FS)


def realisations(model, count, lambda_v=20.0, seed=0):
    return [
        simulate_ar_model(model, n_samples=N, lambda_v=lambda_v, seed=[seed, i])
        for i in range(count)
    ]


@pytest.fixture(scope="module")
def mc_data():
    # 40 realisations per model: the standard error of a mean is ~0.14/sqrt(40) = 0.022 Hz.
    return {"M1": realisations(M1, 40, seed=1), "M2": realisations(M2, 40, seed=2)}


def test_pole_frequency_equation_4_15():
    assert ar2_pole_frequency_hz(-0.7, 0.93, FS) == pytest.approx(45.81, abs=0.005)
    assert ar2_pole_frequency_hz(-0.85, 0.93, FS) == pytest.approx(42.57, abs=0.005)
    assert np.isnan(ar2_pole_frequency_hz(-2.0, 0.5, FS)), "real poles: no resonance"
    th = 2 * np.pi * 44.0 / FS
    assert ar2_pole_frequency_hz(-2 * 0.9 * np.cos(th), 0.81, FS) == pytest.approx(44.0, rel=1e-12)


def test_yule_walker_on_a_noiseless_tone_finds_the_tone():
    y = np.cos(2 * np.pi * 44.0 * np.arange(24000) / FS)
    a1, a2 = yule_walker_ar2(y)
    assert ar2_pole_frequency_hz(a1, a2, FS) == pytest.approx(44.0, abs=0.01)
    assert a2 == pytest.approx(1.0, abs=1e-3), "a pure tone has poles on the unit circle"


def test_yule_walker_equals_statsmodels():
    ref = statsmodels_reference.stored()["yule_walker"]
    y = statsmodels_reference.signal(ref)
    assert_allclose(yule_walker_ar2(y), -np.array(ref["rho"]), rtol=1e-10, err_msg="(4.21)")


def test_raw_ar2_matches_the_analytic_bias_of_figure_4_5(mc_data):
    # (4.19)-(4.21) with the true covariance of e/A + v gives the asymptotic estimate.
    for name, model in (("M1", M1), ("M2", M2)):
        ar = scipy.signal.lfilter(
            [1.0], [1.0, model.a1, model.a2], np.r_[1.0, np.zeros(4000)]
        )  # impulse response
        r = [np.dot(ar[: ar.size - i], ar[i:]) for i in range(3)]
        r[0] += 20.0
        det = r[0] ** 2 - r[1] ** 2
        analytic = ar2_pole_frequency_hz(
            r[1] * (r[2] - r[0]) / det, (r[1] ** 2 - r[0] * r[2]) / det, FS
        )
        estimates = [estimate_resonance(y, fs_hz=FS, method="ar2") for y in mc_data[name]]
        assert np.mean(estimates) == pytest.approx(analytic, abs=0.3), name
        assert abs(analytic - model.resonance_hz(FS)) > 2.0, "the raw AR(2) bias is large"


def test_fft_peak_is_exact_on_a_bin_centred_tone():
    f0 = 180 * FS / N  # 5.27 Hz... times 8 below: put it in the band
    f0 = 1536 * FS / N  # 45.0 Hz exactly on a bin
    y = np.sin(2 * np.pi * f0 * np.arange(N) / FS)
    assert fft_peak_hz(y, fs_hz=FS) == pytest.approx(f0, abs=1e-12)


# Thesis Tables 4.1, 4.3 and 4.4 (means, and the "RMSE" column, which is the sample standard
# deviation per the thesis' notation). Tolerances: 4 standard errors of 40 realisations.
THESIS = {
    "fft_peak": {"M1": (45.81, 0.59), "M2": (42.56, 0.58)},
    "ar2_bandpass": {"M1": (45.68, 0.13), "M2": (43.76, 0.14)},
    "ar2_downsampled": {"M1": (45.33, 0.15), "M2": (43.52, 0.14)},
}


@pytest.mark.parametrize("method", sorted(THESIS))
def test_thesis_tables_at_lambda_v_20(method, mc_data):
    for name in ("M1", "M2"):
        est = np.array([estimate_resonance(y, fs_hz=FS, method=method) for y in mc_data[name]])
        mean, std = THESIS[method][name]
        tol = 4 * std / np.sqrt(est.size)
        assert est.mean() == pytest.approx(mean, abs=tol), f"{method} {name} mean"
        assert est.std(ddof=1) == pytest.approx(std, rel=0.35), f"{method} {name} spread"


def test_auto_is_unbiased_and_keeps_the_m1_m2_separation(mc_data):
    means = {}
    for name, model in (("M1", M1), ("M2", M2)):
        est = np.array([estimate_resonance(y, fs_hz=FS) for y in mc_data[name]])
        bias = est.mean() - model.resonance_hz(FS)
        assert abs(bias) < 4 * 0.15 / np.sqrt(est.size), f"auto {name} bias {bias:.3f}"
        rmse = np.sqrt(np.mean((est - model.resonance_hz(FS)) ** 2))
        assert rmse < 0.19, f"auto {name} RMSE {rmse:.3f} (goal 0.15 at 300 realisations)"
        means[name] = est.mean()
    separation = means["M1"] - means["M2"]
    assert separation == pytest.approx(TRUE_SEPARATION_HZ, rel=0.05), "M1-M2 separation"


def test_auto_standard_error_is_calibrated(mc_data):
    fits = [fit_resonance(y, fs_hz=FS) for y in mc_data["M1"]]
    est = np.array([float(f.resonance_hz) for f in fits])
    predicted = np.mean([float(f.std_hz) for f in fits])
    assert est.std(ddof=1) == pytest.approx(predicted, rel=0.3), "Fisher std vs spread"


def test_arma22_matches_statsmodels():
    ref = statsmodels_reference.stored()["arma22"]
    ours = fit_arma22(statsmodels_reference.signal(ref), fs_hz=FS)
    # Prediction-error fit vs statsmodels' exact maximum likelihood on the same 4096 samples.
    assert ours.resonance_hz == pytest.approx(ref["resonance_hz"], abs=0.05), "PEM vs exact ML"
    # The first MA coefficient: statsmodels' theta_1 and our b_1 share one sign convention.
    assert ours.b[0] == pytest.approx(ref["maparams"][0], abs=0.05)


@pytest.mark.slow
def test_the_stored_statsmodels_references_are_what_statsmodels_computes():
    fresh, stored = statsmodels_reference.compute(), statsmodels_reference.stored()
    for case in ("yule_walker", "arma22"):
        for key, value in stored[case].items():
            if isinstance(value, list):
                assert_allclose(fresh[case][key], value, rtol=1e-6, err_msg=f"{case}.{key}")
            elif isinstance(value, str):
                assert fresh[case][key] == value, (case, key)
            else:
                assert fresh[case][key] == pytest.approx(value, rel=1e-6), (case, key)


def test_arma22_is_unbiased_table_4_2():
    est = [estimate_resonance(y, fs_hz=FS, method="arma22") for y in realisations(M1, 8, seed=6)]
    assert np.mean(est) == pytest.approx(45.81, abs=4 * 0.15 / np.sqrt(8)), "Table 4.2"


def test_forgetting_filter_equation_4_11():
    rng = np.random.default_rng(7)
    raw = 45.0 + rng.standard_normal(200000)
    smooth = forgetting_filter(raw, gamma=0.97)
    expected = np.sqrt((1 - 0.97) / (1 + 0.97))
    assert np.std(smooth[1000:]) == pytest.approx(expected, rel=0.05), "(4.11)"
    assert_allclose(forgetting_filter(np.full(10, 3.0), gamma=0.5), 3.0, err_msg="constant")


def rls_loop(z, forgetting, p0):
    theta = np.zeros(2)
    p = p0 * np.eye(2)
    out = []
    for t in range(2, z.size):
        phi = np.array([-z[t - 1], -z[t - 2]])
        k = p @ phi / (forgetting + phi @ p @ phi)
        theta = theta + k * (z[t] - phi @ theta)
        p = (p - np.outer(k, phi @ p)) / forgetting
        out.append(theta.copy())
    return np.array(out)


def test_vectorised_rls_equals_the_recursion():
    y = simulate_ar_model(M1, n_samples=3000, lambda_v=20.0, seed=8)
    track = rls_ar2_track(y, fs_hz=FS, forgetting=0.99, initial_p=100.0, downsample=False)
    ref = rls_loop(y - y.mean(), 0.99, 100.0)
    assert_allclose(track.a1, ref[:, 0], rtol=1e-7, atol=1e-9, err_msg="a1")
    assert_allclose(track.a2, ref[:, 1], rtol=1e-7, atol=1e-9, err_msg="a2")


def test_rls_track_settles_near_the_downsampled_estimate():
    y = simulate_ar_model(M1, n_samples=60 * 240, lambda_v=20.0, seed=9)
    track = rls_ar2_track(y, fs_hz=FS, forgetting=0.999)
    batch = estimate_resonance(y, fs_hz=FS, method="ar2_downsampled")
    assert track.t_s[-1] == pytest.approx(60.0, abs=0.1)
    assert track.resonance_hz[-1] == pytest.approx(batch, abs=0.3), "RLS ends near batch"


@pytest.mark.parametrize("method", METHODS)
def test_bad_input_names_y(method):
    with pytest.raises(ValueError, match="y must be finite"):
        estimate_resonance(np.r_[np.zeros(100), np.nan], fs_hz=FS, method=method)
    with pytest.raises(ValueError, match="y must be 1-D"):
        estimate_resonance(np.zeros((100, 2)), fs_hz=FS, method=method)
    with pytest.raises(ValueError, match="y needs at least"):
        estimate_resonance(np.zeros(10), fs_hz=FS, method=method)
    with pytest.raises(ValueError, match="y must be a numeric array"):
        estimate_resonance(np.array(["a"] * 100), fs_hz=FS, method=method)


def test_bad_method_rate_and_band():
    y = simulate_ar_model(M1, n_samples=1024, lambda_v=20.0, seed=10)
    with pytest.raises(ValueError, match="method must be one of"):
        estimate_resonance(y, fs_hz=FS, method="music")
    with pytest.raises(ValueError, match="fs_hz must be a positive"):
        estimate_resonance(y, fs_hz=0.0)
    with pytest.raises(ValueError, match="band_hz must satisfy"):
        estimate_resonance(y, fs_hz=FS, band_hz=(60.0, 30.0))
    with pytest.raises(ValueError, match="band_hz must satisfy"):
        estimate_resonance(y, fs_hz=FS, band_hz=(30.0, 130.0))
