"""The `auto` estimator's fit (`app.pipeline.whittle`) and its compiled kernel."""

import numpy as np
import pytest
import scipy.optimize
from numpy.testing import assert_allclose

from app.pipeline import _kernels
from app.pipeline.simulate import M1, M2, simulate_ar_model
from app.pipeline.spectra import periodogram
from app.pipeline.whittle import fit_resonance_spectra

FS = 240.0
N = 8192


def whittle_loss(params, power, w, gain):
    theta, log_decay, log_s, log_v, tilt = params
    r = np.exp(-np.exp(log_decay))
    a = (
        np.abs(1 - r * np.exp(1j * (theta - w))) ** 2
        * np.abs(1 - r * np.exp(-1j * (theta + w))) ** 2
    )
    model = gain * (np.exp(log_s) / a + np.exp(log_v + tilt * np.linspace(-1, 1, w.size)))
    return np.sum(np.log(model) + power / model)


def test_batch_fisher_scoring_reaches_the_scipy_minimum():
    y = simulate_ar_model(M2, n_samples=N, lambda_v=20.0, seed=4)
    f, p = periodogram(y - y.mean(), FS)
    band = (f >= 30) & (f <= 60)
    fit = fit_resonance_spectra(p[band], f[band], fs_hz=FS)
    w = 2 * np.pi * f[band] / FS
    start = [
        float(fit.resonance_hz) * 2 * np.pi / FS + 0.01,
        np.log(-np.log(float(fit.pole_radius))) + 0.1,
        np.log(float(fit.resonance_level)) + 0.1,
        np.log(float(fit.floor_level)) - 0.1,
        0.05,
    ]
    ref = scipy.optimize.minimize(
        whittle_loss,
        start,
        args=(p[band], w, 1.0),
        method="Nelder-Mead",
        options=dict(xatol=1e-9, fatol=1e-10, maxiter=20000),
    )
    assert float(fit.resonance_hz) == pytest.approx(ref.x[0] * FS / (2 * np.pi), abs=2e-3)
    ours = whittle_loss(
        [
            float(fit.resonance_hz) * 2 * np.pi / FS,
            np.log(-np.log(float(fit.pole_radius))),
            np.log(float(fit.resonance_level)),
            np.log(float(fit.floor_level)),
            float(fit.floor_tilt),
        ],
        p[band],
        w,
        1.0,
    )
    assert ours <= ref.fun + 1e-6, "Fisher scoring ends at least as low as Nelder-Mead"


@pytest.mark.parametrize("shape", ["discrete", "continuous"])
def test_fit_recovers_the_exact_expected_spectrum(shape):
    # Known answer: the fit of a model's own expected spectrum returns its pole angle.
    f = np.arange(30.0, 60.01, 0.25)
    w = 2 * np.pi * f / FS
    theta, decay = 2 * np.pi * 43.3 / FS, 12.0 / FS
    if shape == "discrete":
        r = np.exp(-decay)
        q = (
            np.abs(1 - r * np.exp(1j * (theta - w))) ** 2
            * np.abs(1 - r * np.exp(-1j * (theta + w))) ** 2
        )
    else:
        q = (decay**2 + (w - theta) ** 2) * (decay**2 + (w + theta) ** 2)
    spectrum = 1e-3 / q + 0.2 * np.exp(0.3 * np.linspace(-1, 1, f.size))
    fit = fit_resonance_spectra(spectrum, f, fs_hz=FS, shape=shape, n_averaged=1e6)
    assert float(fit.resonance_hz) == pytest.approx(43.3, abs=1e-5), shape
    assert float(fit.floor_tilt) == pytest.approx(0.3, abs=1e-4)


def test_continuous_mode_fitted_as_ar2_is_biased_low():
    # Why the track uses the continuous shape: a sampled continuous mode is an ARMA(2,1), eq.
    # (5.18); the AR(2) shape puts its poles 0.1-0.25 Hz low.
    f = np.arange(30.0, 60.01, 0.5)
    w = 2 * np.pi * f / FS
    theta, decay = 2 * np.pi * 45.0 / FS, 15.0 / FS
    q = (decay**2 + (w - theta) ** 2) * (decay**2 + (w + theta) ** 2)
    spectrum = 1e-3 / q + 0.01 * (1e-3 / q).max()
    as_ar2 = float(fit_resonance_spectra(spectrum, f, fs_hz=FS, shape="discrete").resonance_hz)
    assert 45.0 - as_ar2 > 0.05, as_ar2


def band_periodograms(model, count, lambda_v=20.0, seed=0):
    rows = []
    for i in range(count):
        y = simulate_ar_model(model, n_samples=N, lambda_v=lambda_v, seed=[seed, i])
        f, p = periodogram(y - y.mean(), FS)
        band = (f >= 30) & (f <= 60)
        rows.append(p[band])
    return np.array(rows), f[band]


def resonance_without_floor(f):
    # An expected spectrum with no floor at all: the fit's floor sinks towards its bound, and the
    # information matrix becomes ill-conditioned (cond > 1e15) while theta stays well determined.
    w = 2 * np.pi * f / FS
    theta, decay = 2 * np.pi * 44.0 / FS, 10.0 / FS
    return 1e-3 / ((decay**2 + (w - theta) ** 2) * (decay**2 + (w + theta) ** 2))


def test_each_spectrum_is_fitted_as_if_alone():
    # Invariant: a batch is only a loop. Before the compiled kernel, the standard errors of a
    # whole batch switched to a pseudo-inverse whenever one row's information was singular, so a
    # spectrum's error bar depended on which other spectra shared its batch.
    power, f = band_periodograms(M1, 6, seed=7)
    power = np.vstack([power, resonance_without_floor(f)[None, :]])
    batch = fit_resonance_spectra(power, f, fs_hz=FS, shape="continuous", n_averaged=4.0)
    for i in range(power.shape[0]):
        alone = fit_resonance_spectra(power[i], f, fs_hz=FS, shape="continuous", n_averaged=4.0)
        for name in ("resonance_hz", "std_hz", "pole_radius", "floor_level"):
            assert_allclose(
                getattr(batch, name)[i],
                getattr(alone, name),
                rtol=1e-12,
                err_msg=f"row {i}: {name} alone and in a batch",
            )


def test_standard_error_of_an_ill_conditioned_fit_is_the_exact_inverse():
    # Reference: invert the information after scaling it to unit diagonal (van der Sluis: that
    # makes it well conditioned, so numpy's inverse is accurate) and scale back. A truncating
    # pseudo-inverse drops the floor's directions and underestimates theta's error.
    f = np.arange(30.0, 60.01, 0.5)
    power = resonance_without_floor(f) * (1.0 + 0.2 * np.cos(np.arange(f.size)))
    # Started with the floor far below the resonance, where real fits end up: its derivatives
    # are ~exp(-300) there, and the information's condition number is astronomical.
    theta, decay = 2 * np.pi * 44.0 / FS, 10.0 / FS
    start = np.array([theta, np.log(decay), np.log(power.max()), -300.0, 0.0])
    fit = fit_resonance_spectra(power, f, fs_hz=FS, shape="continuous", start=start)
    assert np.isfinite(fit.std_hz), "the fit converged"
    w = 2 * np.pi * f / FS
    _, info, theta_var, _ = _kernels.whittle_fit(
        power[None, :] * 1.0,
        w,
        np.ones(1),
        fit.params[None, :].copy(),
        np.full(5, -np.inf),
        np.full(5, np.inf),
        1,
        0,
    )
    fisher = info[0]
    assert np.linalg.cond(fisher) > 1e12, "the case is ill-conditioned, or it tests nothing"
    scale = 1.0 / np.sqrt(np.diag(fisher))
    reference = (np.linalg.inv(fisher * np.outer(scale, scale)) * np.outer(scale, scale))[0, 0]
    std_ref_hz = np.sqrt(reference) * FS / (2 * np.pi)
    assert_allclose(fit.std_hz, std_ref_hz, rtol=1e-6, err_msg="theta's standard error")
    assert_allclose(theta_var[0], reference, rtol=1e-6, err_msg="the kernel's (F^-1)_00")


def test_small_spd_solve_equals_numpy_and_refuses_an_indefinite_matrix():
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.normal(size=(5, 8))
        spd = a @ a.T + 1e-3 * np.eye(5)
        b = rng.normal(size=5)
        x = np.empty(5)
        assert _kernels._solve_spd(spd, b, x)
        assert_allclose(x, np.linalg.solve(spd, b), rtol=1e-9, atol=1e-12, err_msg="Cholesky")
    indefinite = np.diag([1.0, 2.0, -1.0, 3.0, 4.0])
    assert not _kernels._solve_spd(indefinite, np.ones(5), np.empty(5))
    assert not _kernels._solve_spd(np.full((5, 5), np.nan), np.ones(5), np.empty(5))


def test_iterations_stop_once_settled():
    # From the exact answer the first iteration gains nothing: one iteration, settled.
    power, f = band_periodograms(M2, 3, seed=11)
    first = fit_resonance_spectra(power, f, fs_hz=FS)
    w = 2 * np.pi * f / FS
    lower = np.array([w[0], np.log(1e-4), -600.0, -600.0, -10.0])
    upper = np.array([w[-1], np.log(0.69), 600.0, 600.0, 10.0])
    settled, _, _, used = _kernels.whittle_fit(
        power, w, np.ones(3), first.params.copy(), lower, upper, 0, 30
    )
    assert settled.all(), "restarted at its own solution, each fit settles"
    assert (used <= 2).all(), f"and needs at most two iterations to say so, took {used}"
