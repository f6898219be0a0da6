import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.decimation import downsample_band
from app.pipeline.spectra import periodogram


def tone(f_hz, n=24000, fs=240.0):
    return np.sin(2 * np.pi * f_hz * np.arange(n) / fs)


@pytest.mark.parametrize("f_hz", [35.0, 45.0, 55.0])
def test_band_tone_moves_to_f_minus_30_at_60_hz(f_hz):
    # Algorithm 4.2 with the (-1)^k reversal: f -> f - 30 Hz (4.28), not 60 - f (4.25).
    out = downsample_band(tone(f_hz), fs_hz=240.0)
    assert out.fs_hz == 60.0 and out.offset_hz == 30.0
    f, p = periodogram(out.values[200:], out.fs_hz)
    peak = f[np.argmax(p)]
    assert peak == pytest.approx(f_hz - 30.0, abs=f[1]), "eq. (4.28)"


def test_out_of_band_tones_are_attenuated():
    inside = np.std(downsample_band(tone(45.0), fs_hz=240.0).values[200:])
    for f_hz in (10.0, 100.0):
        outside = np.std(downsample_band(tone(f_hz), fs_hz=240.0).values[200:])
        assert outside < 0.2 * inside, f"{f_hz} Hz leaks through: {outside / inside:.2f}"


def test_length_and_linearity():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(1000), rng.standard_normal(1000)
    out_a = downsample_band(a, fs_hz=240.0).values
    out_b = downsample_band(b, fs_hz=240.0).values
    out_ab = downsample_band(2 * a - b, fs_hz=240.0).values
    assert out_a.size == 250
    assert_allclose(out_ab, 2 * out_a - out_b, atol=1e-12, err_msg="a linear operator")
    assert_allclose(downsample_band(np.zeros(64), fs_hz=240.0).values, 0.0, err_msg="zero in")


def test_input_is_not_modified():
    x = np.random.default_rng(1).standard_normal(100)
    copy = x.copy()
    downsample_band(x, fs_hz=240.0)
    assert_allclose(x, copy, rtol=0, err_msg="input untouched")


def test_bad_arguments():
    with pytest.raises(ValueError, match="y needs at least 8"):
        downsample_band(np.zeros(4), fs_hz=240.0)
    with pytest.raises(ValueError, match="fs_hz must be a positive"):
        downsample_band(np.zeros(64), fs_hz=0.0)
    with pytest.raises(ValueError, match="y must be finite"):
        downsample_band(np.full(64, np.nan), fs_hz=240.0)
