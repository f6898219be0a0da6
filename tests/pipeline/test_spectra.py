"""Spectra against scipy.signal, and the Welch average against Parseval."""

import numpy as np
import pytest
import scipy.signal
from numpy.testing import assert_allclose

from app.pipeline.interpolation import UniformSignal
from app.pipeline.spectra import segment_periodograms, welch_spectrum


@pytest.mark.parametrize(
    ("nperseg", "step", "n"),
    [(480, 240, 10_000), (481, 240, 10_000), (64, 64, 640), (32, 1, 200), (480, 240, 2_500_000)],
)
def test_segment_periodograms_equal_scipy_spectrogram(nperseg, step, n):
    """Even and odd lengths, no overlap and full overlap, and more windows than one block."""
    rng = np.random.default_rng(nperseg + step)
    x = np.cumsum(rng.normal(size=n)) + 0.01 * np.arange(n)  # a trend that must be removed
    if n > 100_000:
        x = x[: 5 * 1024 * step + nperseg + 17]  # five blocks and a partial one, in good time
    freqs, psd = segment_periodograms(x, fs_hz=240.0, nperseg=nperseg, step=step)
    f_ref, _, p_ref = scipy.signal.spectrogram(
        x,
        fs=240.0,
        window="hann",
        nperseg=nperseg,
        noverlap=nperseg - step,
        detrend="linear",
        scaling="density",
    )
    assert_allclose(freqs, f_ref, rtol=0, atol=1e-12, err_msg="frequency bins")
    assert psd.shape == p_ref.T.shape, f"{psd.shape} windows x bins, scipy {p_ref.T.shape}"
    # Relative to each window's total power. The random walk strays ~1e3 from zero while a
    # window's detrended residual is ~10, so removing the trend in another order costs ~1e-16 x
    # (1e3 / 10)^2 x sqrt(nperseg) ~ 1e-11 of the power: rounding, nothing more.
    scale = p_ref.T.sum(axis=1, keepdims=True)
    assert_allclose(psd / scale, p_ref.T / scale, rtol=0, atol=1e-9, err_msg="PSD values")


def test_segment_periodograms_of_a_short_signal_has_no_windows():
    _, psd = segment_periodograms(np.ones(10), fs_hz=240.0, nperseg=16, step=8)
    assert psd.shape == (0, 9), f"shape {psd.shape}"


@pytest.mark.parametrize(("nperseg", "step"), [(1, 1), (16, 0), (16, 17)])
def test_segment_periodograms_refuse_bad_windows(nperseg, step):
    with pytest.raises(ValueError, match="nperseg"):
        segment_periodograms(np.ones(100), fs_hz=240.0, nperseg=nperseg, step=step)


def test_welch_spectrum_equals_scipy_welch_over_several_signals():
    """The weighted mean over signals of scipy's per-signal Welch estimates."""
    rng = np.random.default_rng(3)
    signals = [UniformSignal(0.0, 240.0, rng.normal(size=n)) for n in (5_000, 20_011, 959)]
    got = welch_spectrum(signals)
    total, count = 0.0, 0
    for sig in signals[:2]:  # the third is shorter than one 4-s window
        f, p = scipy.signal.welch(sig.values, fs=240.0, nperseg=960, noverlap=480, detrend="linear")
        windows = 1 + (sig.values.size - 960) // 480
        total, count = total + p * windows, count + windows
    assert_allclose(got.freqs_hz, f, atol=1e-12, err_msg="Welch frequencies")
    assert_allclose(got.psd, total / count, rtol=1e-10, err_msg="Welch PSD")


def test_welch_spectrum_of_white_noise_integrates_to_its_variance():
    """Parseval: a Hann-windowed Welch PSD of unit white noise integrates to ~1 (rad/s)^2."""
    x = np.random.default_rng(5).normal(size=240 * 600)
    spectrum = welch_spectrum([UniformSignal(0.0, 240.0, x)])
    power = np.sum(spectrum.psd) * (spectrum.freqs_hz[1] - spectrum.freqs_hz[0])
    # 299 half-overlapping windows: the estimate's spread is a few per cent.
    assert abs(power - 1.0) < 0.05, f"integrated PSD {power:.3f}, variance 1"
