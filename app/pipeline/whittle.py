"""The `auto` estimator: a band-limited Whittle fit of a resonance plus a log-linear noise floor.

Why the thesis' AR(2) estimators are biased is in `app.pipeline.resonance`. The `auto` method keeps
the band-limiting (so what lies outside 30-60 Hz in a real wheel-speed signal, vehicle motion and
vertical tire modes, cannot distort it) but fits the model the data actually follow inside the
band: a resonance plus a floor, ``P(f) = G(f) (S / |A(e^{i 2 pi f / fs})|^2 + V(f))`` with a log-
linear floor V, by Whittle's maximum-likelihood approximation on the periodogram bins of the band.
``G`` is the known gain of the pre-filter (and of the interpolation). Because the floor has its own
parameters, the pole angle is no longer traded against it: the estimate is unbiased at any floor
level, and the inverse Fisher information gives its standard error.

The model
---------
Params per row: (theta, log(sigma T), log H, log V, beta). theta = omega_d T is the pole angle
per sample and sigma the decay rate, so the poles are ``exp((-sigma +- i omega_d) T)``. H is
the resonance's height at ``w = theta``: parametrising by height rather than by the gain S
(``S = H Q(theta)``) keeps level and damping from trading off along a narrow valley, which
otherwise costs many halved steps. The floor is ``V exp(beta x)`` with ``x`` running from -1
to 1 across the band: flat for beta = 0, tilted where the interpolation, quantization noise or
a neighbouring mode shape it.

shape "discrete": ``S / |A(e^{iw})|^2``, the AR(2) of eq. (4.1), written as ``Q1 Q2`` over
the poles r e^{+-i theta}, ``r = exp(-sigma T)``.
shape "continuous": ``S / |(i W - p)(i W - p*)|^2``, a continuous second-order mode (5.8)
seen through a sampler: ``Q1 Q2 = ((sigma T)^2 + (w - theta)^2) ((sigma T)^2 + (w + theta)^2)``.
A sampled continuous mode is an ARMA(2,1) (5.18), not an AR(2): fitting it with the discrete
shape moves the pole angle down by 0.1-0.25 Hz at 40-50 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline._kernels import WHITTLE_N_PARAMS as N_PARAMS
from app.pipeline._kernels import whittle_fit, whittle_peak_level
from app.pipeline.spectra import periodogram

DEFAULT_BAND_HZ = (30.0, 60.0)
SHAPES = ("discrete", "continuous")  # the kernels' shape codes 0 and 1


@dataclass(frozen=True)
class SpectrumFit:
    """Whittle fits of ``P(f) = G(f) (S / |A|^2 + V e^{beta x})``, one entry per spectrum.

    Attributes
    ----------
    resonance_hz : ndarray
        Pole-angle frequency (4.15), Hz; NaN where the fit failed.
    std_hz : ndarray
        Standard error from the inverse Fisher information, Hz.
    pole_radius : ndarray
        |pole| at the spectra's sample rate.
    resonance_level, floor_level : ndarray
        S and V (the floor at the band centre), in the units of the periodogram.
    floor_tilt : ndarray
        beta: the floor changes by a factor exp(2 beta) across the band.
    converged : ndarray of bool
        False where the fit ran into a bound or did not settle; `resonance_hz` is NaN there.
    """

    resonance_hz: NDArray[np.float64]
    std_hz: NDArray[np.float64]
    pole_radius: NDArray[np.float64]
    resonance_level: NDArray[np.float64]
    floor_level: NDArray[np.float64]
    floor_tilt: NDArray[np.float64]
    converged: NDArray[np.bool_]
    params: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 5)))


def fit_resonance_spectra(
    power: NDArray[np.float64],
    freqs_hz: NDArray[np.float64],
    *,
    fs_hz: float,
    gain: NDArray[np.float64] | None = None,
    n_averaged: NDArray[np.float64] | float = 1.0,
    shape: str = "discrete",
    iterations: int = 30,
    start: NDArray[np.float64] | None = None,
) -> SpectrumFit:
    """Fit a resonance-plus-floor spectrum to many periodograms at once (Whittle likelihood).

    Parameters
    ----------
    power : ndarray, shape (n_spectra, n_bins) or (n_bins,)
        Periodogram ordinates (or means of `n_averaged` independent ones) on `freqs_hz`; only the
        bins to fit (the band) should be passed.
    freqs_hz : ndarray, shape (n_bins,)
        Bin frequencies, Hz, strictly inside (0, fs/2).
    fs_hz : float
        Sample rate of the signal the periodograms came from, Hz.
    gain : ndarray, shape (n_bins,), optional
        Known power gain G(f) of any filter applied before the periodogram.
    n_averaged : float or ndarray, shape (n_spectra,)
        Number of independent periodograms averaged into each row; it scales the Fisher
        information and so the standard errors.
    shape : {"discrete", "continuous"}
        Resonance shape: the AR(2) of eq. (4.1) ("discrete", exact for M1/M2 data), or a sampled
        continuous second-order mode, eq. (5.8) ("continuous", what a tire's torsional mode in a
        wheel-speed signal is). Both report the pole angle, eq. (4.15).
    start : ndarray, shape (n_spectra, 5), optional
        Starting parameters (`SpectrumFit.params` of a similar spectrum); by default they are
        read off each spectrum.
    iterations : int
        Fisher-scoring iterations (each Marquardt-damped); 30 is ample from the start used.

    Returns
    -------
    SpectrumFit
        Arrays of shape (n_spectra,), or 0-d for a 1-D `power`.

    Notes
    -----
    Whittle's approximation treats periodogram bins as independent with mean P(f):
    ``l(p) = sum_j log P_j + I_j / P_j``. Fisher scoring, ``p <- p + F^-1 sum (I/P - 1) dlogP/dp``
    with ``F = sum dlogP/dp dlogP/dp^T`` (Marquardt-damped; `_kernels.whittle_fit`), runs as one
    compiled loop over the spectra, which is what makes a resonance track of a one-hour drive
    cost milliseconds rather than a Python loop of optimiser calls. The parameters are the pole
    angle, log(decay per sample), log H, log V and beta (see the module docstring).
    """
    fs_hz = check.positive(fs_hz, "fs_hz")
    shape = check.choice(shape, "shape", SHAPES)
    p_in = np.asarray(power, dtype=np.float64)
    scalar = p_in.ndim == 1
    scaled, w, n_avg = _checked_spectra(np.atleast_2d(p_in), freqs_hz, gain, n_averaged, fs_hz)
    if start is None:
        params = _initial_guess(scaled, w, fs_hz, shape)
    else:
        params = np.array(start, dtype=np.float64, copy=True).reshape(scaled.shape[0], N_PARAMS)
    # Pole angle within the band, radius 0.5 .. 0.9999; the levels and the tilt barely bounded.
    lower = np.array([w[0], np.log(1e-4), -600.0, -600.0, -10.0])
    upper = np.array([w[-1], np.log(0.69), 600.0, 600.0, 10.0])
    settled, information, theta_var, _ = whittle_fit(
        scaled, w, n_avg, params, lower, upper, SHAPES.index(shape), iterations
    )
    theta_var /= n_avg
    # Where the information is singular (a parameter the data do not determine at all, such as
    # a floor that sank to its bound), theta's variance is still defined on the rest: pinv.
    singular = np.flatnonzero(np.isnan(theta_var))
    if singular.size:
        fisher = information[singular] * n_avg[singular, None, None]
        theta_var[singular] = np.linalg.pinv(fisher, hermitian=True)[:, 0, 0]
    result = _summarise(params, settled, theta_var, (lower, upper), w, fs_hz, shape)
    if scalar:
        return SpectrumFit(
            *(np.asarray(getattr(result, name)[0]) for name in result.__dataclass_fields__)
        )
    return result


def _checked_spectra(
    power: NDArray[np.float64],
    freqs_hz: NDArray[np.float64],
    gain: NDArray[np.float64] | None,
    n_averaged: NDArray[np.float64] | float,
    fs_hz: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The spectra divided by the known gain (G only rescales each bin's mean, so the fit sees
    the pre-filter-free spectrum), the bins as angles per sample, and each row's averaging."""
    f = check.as_float_1d(freqs_hz, "freqs_hz", min_length=8)
    if power.shape[1] != f.size:
        raise ValueError(f"power has {power.shape[1]} bins but freqs_hz has {f.size}")
    if not np.isfinite(power).all() or (power < 0).any():
        raise ValueError("power must be finite and non-negative")
    g = np.ones_like(f) if gain is None else check.as_float_1d(gain, "gain", min_length=f.size)
    if g.shape != f.shape or (g <= 0).any():
        raise ValueError("gain must be positive with one value per bin")
    # Fresh writable arrays: a read-only view would be another signature for numba to compile.
    n_avg = np.array(np.broadcast_to(np.asarray(n_averaged, dtype=np.float64), (power.shape[0],)))
    return np.ascontiguousarray(power / g), 2.0 * np.pi * f / fs_hz, n_avg


def _summarise(
    params: NDArray[np.float64],
    settled: NDArray[np.bool_],
    theta_var: NDArray[np.float64],
    bounds: tuple[NDArray[np.float64], NDArray[np.float64]],
    w: NDArray[np.float64],
    fs_hz: float,
    shape: str,
) -> SpectrumFit:
    """Estimates and standard errors from the fitted parameters and theta's variance.

    A pole angle pinned to a band edge, or a radius at its bounds, is not an estimate.
    """
    lower, upper = bounds
    bin_width = w[1] - w[0]
    interior = (
        (params[:, 0] > lower[0] + bin_width)
        & (params[:, 0] < upper[0] - bin_width)
        & (params[:, 1] > lower[1] + 1e-6)
        & (params[:, 1] < upper[1] - 1e-6)
    )
    converged = interior & settled & np.isfinite(theta_var) & (theta_var > 0)
    to_hz = fs_hz / (2 * np.pi)
    return SpectrumFit(
        resonance_hz=np.where(converged, params[:, 0] * to_hz, np.nan),
        std_hz=np.where(converged, np.sqrt(np.abs(theta_var)) * to_hz, np.nan),
        pole_radius=np.exp(-np.exp(params[:, 1])),
        resonance_level=whittle_peak_level(params, SHAPES.index(shape)),
        floor_level=np.exp(params[:, 3]),
        floor_tilt=params[:, 4],
        converged=converged,
        params=params,
    )


def _initial_guess(
    power: NDArray[np.float64], w: NDArray[np.float64], fs_hz: float, shape: str
) -> NDArray[np.float64]:
    """Start at the smoothed peak, a typical tire damping, and levels read off the spectrum."""
    n_bins = w.size
    width = max(3, n_bins // 20) | 1
    kernel = np.ones(width) / width
    smooth = scipy.signal.fftconvolve(power, kernel[None, :], mode="same", axes=1)
    # The floor from the band's two ends (a resonance well inside the band barely reaches them),
    # log-linear in between like the model's; the peak is where the spectrum rises most above it.
    tenth = max(n_bins // 10, 1)
    low_end = np.maximum(smooth[:, :tenth].mean(axis=1), 1e-300)
    high_end = np.maximum(smooth[:, -tenth:].mean(axis=1), 1e-300)
    tilt = np.clip(0.5 * np.log(high_end / low_end), -10.0, 10.0)
    floor = np.sqrt(low_end * high_end)
    x = np.linspace(-1.0, 1.0, n_bins)
    floor_line = floor[:, None] * np.exp(tilt[:, None] * x)
    edge = width // 2
    peak = edge + np.argmax((smooth / floor_line)[:, edge : n_bins - edge], axis=1)
    theta = w[peak]
    floor_at_peak = floor_line[np.arange(power.shape[0]), peak]
    height = np.maximum(
        smooth[np.arange(power.shape[0]), peak] - floor_at_peak, 0.1 * floor_at_peak
    )
    # Tire torsional modes decay at roughly 10 1/s (pole radius 0.96 at 240 Hz, as M1/M2).
    decay = np.full_like(theta, 10.0 / fs_hz)
    return np.column_stack([theta, np.log(decay), np.log(height), np.log(floor), tilt])


@dataclass(frozen=True)
class HighPass:
    """Zero-phase high-pass applied before `auto`; its power gain enters the model exactly."""

    sos: NDArray[np.float64]
    fs_hz: float

    @classmethod
    def for_band(cls, band_hz: tuple[float, float], fs_hz: float) -> HighPass:
        # Well below the band (0.6 x its lower edge) so the band keeps > 96 % of its power, yet
        # steep enough (order 4, applied twice) to remove the wheel's mean speed and the
        # vehicle's motion, whose leakage would otherwise swamp a short window.
        sos = scipy.signal.butter(4, 0.6 * band_hz[0], btype="highpass", fs=fs_hz, output="sos")
        return cls(sos=sos, fs_hz=fs_hz)

    def apply(self, x: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
        return np.asarray(scipy.signal.sosfiltfilt(self.sos, x, axis=axis), dtype=np.float64)

    def power_gain(self, freqs_hz: NDArray[np.float64]) -> NDArray[np.float64]:
        _, h = scipy.signal.sosfreqz(self.sos, worN=freqs_hz, fs=self.fs_hz)
        return np.asarray(np.abs(h) ** 4)  # forward and backward pass


def fit_resonance(
    y: NDArray[np.float64], *, fs_hz: float = 240.0, band_hz: tuple[float, float] = DEFAULT_BAND_HZ
) -> SpectrumFit:
    """The `auto` estimate of one record, with its standard error (see the module docstring).

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
        Uniformly sampled signal (a corrected wheel speed, or M1/M2 data), any offset.
    fs_hz : float
        Sample rate, Hz.
    band_hz : (float, float)
        Band that holds the resonance, Hz; the fit sees nothing outside it.
    """
    x = check.as_float_1d(y, "y", min_length=64)
    fs_hz = check.positive(fs_hz, "fs_hz")
    band = check.band(band_hz, fs_hz)
    highpass = HighPass.for_band(band, fs_hz)
    freqs, power = periodogram(highpass.apply(x - x.mean()), fs_hz)
    inside = (freqs >= band[0]) & (freqs <= band[1])
    if inside.sum() < 8:
        raise ValueError(f"y is too short: band_hz {band_hz!r} holds fewer than 8 frequency bins")
    return fit_resonance_spectra(
        power[inside], freqs[inside], fs_hz=fs_hz, gain=highpass.power_gain(freqs[inside])
    )
