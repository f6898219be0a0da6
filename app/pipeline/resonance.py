"""Resonance-frequency estimators, thesis chapter 4, and the `auto` method that improves on them.

Every estimator returns the frequency the thesis calls the resonance: the angle of the poles of the
second-order resonance, eq. (4.15), ``f = arccos(-a1 / (2 sqrt(a2))) / (2 pi T_s)``.

Why the thesis' AR(2) methods are biased
----------------------------------------
The data are a resonance *plus a noise floor*, eq. (4.1): an ARMA(2,2) process. An AR(2) model has
no floor, so least squares (4.12) bends the two poles to explain the floor too. Without a
pre-filter the floor spans 0-120 Hz and the poles are pulled far off (Figure 4.5). With a band-pass
(4.23) or down-sampling (4.29) only [30, 60] Hz counts, but the floor inside the band still has to
be explained by the only peak the model has; the cheapest compromise is to move that peak towards
the middle of the band and sharpen it (section 4.3.4: poles pushed to the unit circle, estimate
pushed to 45 Hz), the more so the higher the floor. The M1-M2 separation of 3.24 Hz shrinks to
~1.8 Hz at lambda_v = 20 (Tables 4.3, 4.4).

The `auto` method (`app.pipeline.whittle`) keeps the band-limiting but fits the model the data
follow inside the band, a resonance plus a floor, so the estimate is unbiased at any floor level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.decimation import downsample_band
from app.pipeline.spectra import periodogram
from app.pipeline.whittle import DEFAULT_BAND_HZ, fit_resonance

METHODS = ("auto", "fft_peak", "ar2", "ar2_bandpass", "ar2_downsampled", "arma22")


def ar2_pole_frequency_hz(
    a1: NDArray[np.float64] | float, a2: NDArray[np.float64] | float, fs_hz: float
) -> NDArray[np.float64]:
    """Pole-angle frequency of ``A(q) = 1 + a1 q^-1 + a2 q^-2``, eq. (4.15).

    NaN where the poles are real (no resonance) or ``a2 <= 0``.

    >>> float(np.round(ar2_pole_frequency_hz(-0.7, 0.93, 240.0), 2))
    45.81
    """
    a1 = np.asarray(a1, dtype=np.float64)
    a2 = np.asarray(a2, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = -a1 / (2.0 * np.sqrt(a2))
        f = np.arccos(c) * fs_hz / (2.0 * np.pi)
    return np.where((a2 > 0) & (np.abs(c) <= 1.0), f, np.nan)


def yule_walker_ar2(y: NDArray[np.float64]) -> tuple[float, float]:
    """AR(2) least-squares fit through the Wiener-Hopf equations (4.19)-(4.21).

    Uses the biased covariance estimate (4.24), ``R(i) = 1/N sum y(k) y(k-i)``, which keeps the
    estimated model stable. The sign convention is the thesis': ``A(q) = 1 + a1 q^-1 + a2 q^-2``.
    """
    x = check.as_float_1d(y, "y", min_length=3)
    n = x.size
    r0 = float(np.dot(x, x)) / n
    r1 = float(np.dot(x[1:], x[:-1])) / n
    r2 = float(np.dot(x[2:], x[:-2])) / n
    det = r0 * r0 - r1 * r1
    if det <= 0:
        raise ValueError("y is degenerate (zero or perfectly predictable); no AR(2) fit exists")
    return r1 * (r2 - r0) / det, (r1 * r1 - r0 * r2) / det


def fft_peak_hz(
    y: NDArray[np.float64], *, fs_hz: float, band_hz: tuple[float, float] = DEFAULT_BAND_HZ
) -> float:
    """Frequency of the largest periodogram bin, eqs. (4.8)-(4.9).

    The search is limited to `band_hz`: on a wheel-speed signal the global maximum is the DC
    level or the vehicle's motion, not the tire (on the thesis' M1/M2 data both agree).
    """
    x = check.as_float_1d(y, "y", min_length=8)
    fs_hz = check.positive(fs_hz, "fs_hz")
    low, high = check.band(band_hz, fs_hz)
    freqs, power = periodogram(x - x.mean(), fs_hz)
    inside = np.flatnonzero((freqs >= low) & (freqs <= high))
    if inside.size == 0:
        raise ValueError(f"y is too short to resolve band_hz {band_hz!r}")
    return float(freqs[inside[np.argmax(power[inside])]])


def forgetting_filter(estimates_hz: NDArray[np.float64], *, gamma: float) -> NDArray[np.float64]:
    """Recursive smoothing of successive estimates, eq. (4.10).

    ``F(k) = (1 - gamma) f(k) + gamma F(k - 1)``, started at ``F(0) = f(0)``. For independent
    estimates the standard deviation falls by ``sqrt((1 - gamma) / (1 + gamma))`` (4.11).
    """
    f = check.as_float_1d(estimates_hz, "estimates_hz")
    gamma = float(gamma)
    if not 0 <= gamma < 1:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    out, _ = scipy.signal.lfilter([1 - gamma], [1, -gamma], f, zi=[gamma * f[0]])
    return np.asarray(out, dtype=np.float64)


def ar2_bandpass_hz(
    y: NDArray[np.float64],
    *,
    fs_hz: float,
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    filter_order: int = 4,
) -> float:
    """AR(2) on band-pass pre-filtered data, eq. (4.23) (Example 4.4).

    A causal Butterworth band-pass designed with order 4 (an 8th-order filter, as MATLAB's
    ``butter(4, [30 60]/120)`` gives, which is what reproduces Table 4.3) precedes the fit.
    """
    x = check.as_float_1d(y, "y", min_length=16)
    fs_hz = check.positive(fs_hz, "fs_hz")
    band = check.band(band_hz, fs_hz)
    sos = scipy.signal.butter(filter_order, band, btype="bandpass", fs=fs_hz, output="sos")
    a1, a2 = yule_walker_ar2(scipy.signal.sosfilt(sos, x - x.mean()))
    return float(ar2_pole_frequency_hz(a1, a2, fs_hz))


def ar2_downsampled_hz(y: NDArray[np.float64], *, fs_hz: float) -> float:
    """AR(2) on the signal down-sampled by Algorithm 4.2, eqs. (4.29) and (5.23)."""
    x = check.as_float_1d(y, "y", min_length=32)
    band = downsample_band(x - x.mean(), fs_hz=fs_hz)
    a1, a2 = yule_walker_ar2(band.values)
    return float(ar2_pole_frequency_hz(a1, a2, band.fs_hz)) + band.offset_hz


@dataclass(frozen=True)
class ArmaFit:
    """ARMA(2,2) coefficients, thesis sign convention, and innovation variance."""

    a: tuple[float, float]
    b: tuple[float, float]
    innovation_variance: float
    resonance_hz: float


def fit_arma22(y: NDArray[np.float64], *, fs_hz: float) -> ArmaFit:
    """Prediction-error (conditional least-squares) fit of the ARMA(2,2) model (4.16).

    Started from the Hannan-Rissanen two-stage estimate (a long AR gives the innovations, then a
    linear regression gives A and B), then the prediction errors ``e = (A/B) y`` are minimised
    with Levenberg-Marquardt. An invertible B is enforced by reflecting roots into the unit disc.
    """
    x = check.as_float_1d(y, "y", min_length=64)
    fs_hz = check.positive(fs_hz, "fs_hz")
    x = x - x.mean()
    n = x.size
    order = min(30, n // 10)
    design = np.column_stack([x[order - j - 1 : n - j - 1] for j in range(order)])
    ar_long, *_ = np.linalg.lstsq(design, x[order:], rcond=None)
    innov = np.zeros(n)
    innov[order:] = x[order:] - design @ ar_long
    start = order + 2
    regress = np.column_stack(
        [
            -x[start - 1 : n - 1],
            -x[start - 2 : n - 2],
            innov[start - 1 : n - 1],
            innov[start - 2 : n - 2],
        ]
    )
    theta0, *_ = np.linalg.lstsq(regress, x[start:], rcond=None)

    def invertible(b: NDArray[np.float64]) -> NDArray[np.float64]:
        roots = np.roots([1.0, b[0], b[1]])
        outside = np.abs(roots) > 1
        roots[outside] = 1 / np.conj(roots[outside])
        return np.real(np.poly(roots))[1:]

    def residuals(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        b = invertible(theta[2:])
        return scipy.signal.lfilter([1.0, theta[0], theta[1]], [1.0, b[0], b[1]], x)

    theta0[2:] = invertible(theta0[2:])
    fit = scipy.optimize.least_squares(residuals, theta0, method="lm", xtol=1e-10, ftol=1e-10)
    a1, a2 = float(fit.x[0]), float(fit.x[1])
    b1, b2 = (float(v) for v in invertible(fit.x[2:]))
    return ArmaFit(
        a=(a1, a2),
        b=(b1, b2),
        innovation_variance=float(np.mean(fit.fun**2)),
        resonance_hz=float(ar2_pole_frequency_hz(a1, a2, fs_hz)),
    )


def estimate_resonance(
    y: NDArray[np.float64],
    *,
    fs_hz: float = 240.0,
    method: str = "auto",
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
) -> float:
    """Resonance frequency of a uniformly sampled record, Hz.

    Parameters
    ----------
    y : array_like, shape (n_samples,)
        The signal; its mean is removed first.
    fs_hz : float
        Sample rate, Hz.
    method : {"auto", "fft_peak", "ar2", "ar2_bandpass", "ar2_downsampled", "arma22"}
        "fft_peak": periodogram maximum (4.8)-(4.9). "ar2": AR(2) on the raw data (4.21).
        "ar2_bandpass": AR(2) after a band-pass (4.23). "ar2_downsampled": AR(2) after
        Algorithm 4.2 (4.29, 5.23), whose band is always [fs/8, fs/4]. "arma22": the ARMA(2,2)
        prediction-error fit (4.16). "auto": the band-limited resonance-plus-floor fit.
    band_hz : (float, float)
        Band for "auto", "fft_peak" and "ar2_bandpass".

    Returns
    -------
    float
        NaN when the data hold no resonance the method can locate.

    Raises
    ------
    ValueError
        For a bad `y` (non-numeric, not 1-D, NaN/inf, too short), `fs_hz` or `method`.

    Examples
    --------
    >>> from app.pipeline.simulate import M1, simulate_ar_model
    >>> y = simulate_ar_model(M1, n_samples=8192, lambda_v=20.0, seed=1)
    >>> abs(estimate_resonance(y, fs_hz=240.0) - M1.resonance_hz(240.0)) < 0.5
    True
    """
    method = check.choice(method, "method", METHODS)
    x = check.as_float_1d(y, "y", min_length=64)
    fs_hz = check.positive(fs_hz, "fs_hz")
    if method == "auto":
        return float(fit_resonance(x, fs_hz=fs_hz, band_hz=band_hz).resonance_hz)
    if method == "fft_peak":
        return fft_peak_hz(x, fs_hz=fs_hz, band_hz=band_hz)
    if method == "ar2":
        a1, a2 = yule_walker_ar2(x - x.mean())
        return float(ar2_pole_frequency_hz(a1, a2, fs_hz))
    if method == "ar2_bandpass":
        return ar2_bandpass_hz(x, fs_hz=fs_hz, band_hz=band_hz)
    if method == "ar2_downsampled":
        return ar2_downsampled_hz(x, fs_hz=fs_hz)
    return fit_arma22(x, fs_hz=fs_hz).resonance_hz


@dataclass(frozen=True)
class RlsTrack:
    """Per-sample output of `rls_ar2_track`: times (s from the first input sample) and Hz."""

    t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    a1: NDArray[np.float64]
    a2: NDArray[np.float64]


def rls_ar2_track(
    y: NDArray[np.float64],
    *,
    fs_hz: float = 240.0,
    forgetting: float = 0.999,
    initial_p: float = 100.0,
    downsample: bool = True,
) -> RlsTrack:
    """On-line AR(2) estimate by recursive least squares with forgetting, section 5.3.2.

    The thesis' on-line method: Algorithm 4.2, then RLS on ``y_t = -a1 y_{t-1} - a2 y_{t-2}``,
    then eq. (5.23). RLS with forgetting ``l`` and ``P_0 = initial_p I``, ``theta_0 = 0`` computes
    exactly ``theta_t = (l^t I / p0 + sum l^(t-j) phi_j phi_j^T)^-1 sum l^(t-j) phi_j y_j``; those
    exponentially weighted sums are first-order recursions, evaluated here as IIR filters over the
    whole record instead of a per-sample loop, and the 2x2 system is solved in closed form.

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
    fs_hz : float
        Rate of `y`, Hz.
    forgetting : float
        In (0, 1]; memory ~ 1 / (1 - forgetting) samples of the (down-sampled) signal.
    initial_p : float
        Initial covariance scale; larger trusts the data sooner.
    downsample : bool
        Apply Algorithm 4.2 first (the thesis' choice); False fits the raw signal.
    """
    x = check.as_float_1d(y, "y", min_length=32)
    fs_hz = check.positive(fs_hz, "fs_hz")
    if not 0 < forgetting <= 1:
        raise ValueError(f"forgetting must lie in (0, 1], got {forgetting}")
    initial_p = check.positive(initial_p, "initial_p")
    x = x - x.mean()
    if downsample:
        band = downsample_band(x, fs_hz=fs_hz)
        z, rate, offset = band.values, band.fs_hz, band.offset_hz
    else:
        z, rate, offset = x, fs_hz, 0.0
    y_t, lag1, lag2 = z[2:], z[1:-1], z[:-2]
    # phi = (-lag1, -lag2); sums of phi phi^T and phi y with weights l^(t-j).

    def ew(seq: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(scipy.signal.lfilter([1.0], [1.0, -forgetting], seq))

    r11, r12, r22 = ew(lag1 * lag1), ew(lag1 * lag2), ew(lag2 * lag2)
    b1, b2 = ew(-lag1 * y_t), ew(-lag2 * y_t)
    reg = forgetting ** np.arange(1, y_t.size + 1) / initial_p
    r11 += reg
    r22 += reg
    det = r11 * r22 - r12 * r12
    a1 = (r22 * b1 - r12 * b2) / det
    a2 = (r11 * b2 - r12 * b1) / det
    f = ar2_pole_frequency_hz(a1, a2, rate) + offset
    t = np.arange(2, z.size) / rate
    return RlsTrack(t_s=t, resonance_hz=f, a1=a1, a2=a2)
