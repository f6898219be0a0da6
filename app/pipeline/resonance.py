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

The `auto` method keeps the band-limiting (so what lies outside 30-60 Hz in a real wheel-speed
signal, vehicle motion and vertical tire modes, cannot distort it) but fits the model the data
actually follow inside the band: a resonance plus a floor,
``P(f) = G(f) (S / |A(e^{i 2 pi f / fs})|^2 + V(f))`` with a log-linear floor V, by Whittle's
maximum-likelihood approximation on the periodogram bins of the band. ``G`` is the known gain of
the pre-filter (and of the interpolation). Because the floor has its own parameters, the pole
angle is no longer traded against it: the estimate is unbiased at any floor level, and the
inverse Fisher information gives its standard error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.decimation import downsample_band

METHODS = ("auto", "fft_peak", "ar2", "ar2_bandpass", "ar2_downsampled", "arma22")
DEFAULT_BAND_HZ = (30.0, 60.0)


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


def periodogram(
    y: NDArray[np.float64], fs_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``|X(n)|^2 / N`` of eq. (4.6) on the non-negative frequencies ``n / (N T_s)``."""
    x = np.asarray(y, dtype=np.float64)
    spectrum = np.fft.rfft(x)
    power = (spectrum.real**2 + spectrum.imag**2) / x.size
    return np.fft.rfftfreq(x.size, 1.0 / fs_hz), power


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


N_PARAMS = 5

# ----------------------------------------------------------------------------------------------
# The `auto` estimator: band-limited Whittle fit of an AR(2) resonance plus a log-linear noise
# floor.
# ----------------------------------------------------------------------------------------------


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


SHAPES = ("discrete", "continuous")


def _peak_denominator(
    theta: NDArray[np.float64], decay: NDArray[np.float64], shape: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``Q(w = theta)`` and its log-derivatives in theta and u = log(decay)."""
    if shape == "discrete":
        r = np.exp(-decay)
        far = 1.0 - 2.0 * r * np.cos(2.0 * theta) + r * r
        q = (1.0 - r) ** 2 * far
        dlog_dtheta = 4.0 * r * np.sin(2.0 * theta) / far
        dlog_dr = -2.0 / (1.0 - r) + (2.0 * r - 2.0 * np.cos(2.0 * theta)) / far
        return q, dlog_dtheta, dlog_dr * (-r * decay)
    d2 = decay * decay
    far = d2 + 4.0 * theta * theta
    return d2 * far, 8.0 * theta / far, 2.0 + 2.0 * d2 / far


def _model(
    params: NDArray[np.float64],
    w: NDArray[np.float64],
    shape: str,
    *,
    with_derivatives: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Model power (without G) and d(log P)/d(params).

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
    Shapes: params (n, 5), w (m,) -> power (n, m), derivatives (n, m, 5).
    """
    theta = params[:, 0:1]
    decay = np.exp(params[:, 1:2])  # sigma T
    height = np.exp(params[:, 2:3])
    x = np.linspace(-1.0, 1.0, w.size)
    floor = np.exp(params[:, 3:4] + params[:, 4:5] * x)
    if shape == "discrete":
        r = np.exp(-decay)
        cos_m, cos_p = np.cos(w - theta), np.cos(w + theta)
        q1 = 1.0 - 2.0 * r * cos_m + r * r
        q2 = 1.0 - 2.0 * r * cos_p + r * r
    else:
        d2 = decay * decay
        q1 = d2 + (w - theta) ** 2
        q2 = d2 + (w + theta) ** 2
    q = q1 * q2
    q_peak, dpeak_dtheta, dpeak_du = _peak_denominator(theta, decay, shape)
    resonance = height * q_peak / q
    power = resonance + floor
    if not with_derivatives:
        return power, None
    if shape == "discrete":
        dq_dtheta = q2 * (-2.0 * r * np.sin(w - theta)) + q1 * (2.0 * r * np.sin(w + theta))
        dq_dr = q2 * (2.0 * r - 2.0 * cos_m) + q1 * (2.0 * r - 2.0 * cos_p)
        dq_du = dq_dr * (-r * decay)  # dr/du = -r sigma T
    else:
        dq_dtheta = q2 * (-2.0 * (w - theta)) + q1 * (2.0 * (w + theta))
        dq_du = (q1 + q2) * 2.0 * d2
    share = resonance / power
    deriv = np.empty((*power.shape, N_PARAMS))
    deriv[..., 0] = share * (dpeak_dtheta - dq_dtheta / q)
    deriv[..., 1] = share * (dpeak_du - dq_du / q)
    deriv[..., 2] = share
    deriv[..., 3] = floor / power
    deriv[..., 4] = deriv[..., 3] * x
    return power, deriv


def _inverse(matrices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched inverse; pinv where needed, so one degenerate fit cannot void the whole batch."""
    try:
        return np.linalg.inv(matrices)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(matrices, hermitian=True)


def _whittle_loss(power: NDArray[np.float64], model: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sum(np.log(model) + power / model, axis=-1)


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
    with ``F = sum dlogP/dp dlogP/dp^T``, runs for all spectra at once, which is what makes a
    resonance track of a one-hour drive cost milliseconds rather than a Python loop of optimiser
    calls. The parameters are the pole angle, log(decay per sample), log H, log V and beta.
    """
    fs_hz = check.positive(fs_hz, "fs_hz")
    shape = check.choice(shape, "shape", SHAPES)
    p_in = np.asarray(power, dtype=np.float64)
    scalar = p_in.ndim == 1
    p_obs = np.atleast_2d(p_in)
    f = check.as_float_1d(freqs_hz, "freqs_hz", min_length=8)
    if p_obs.shape[1] != f.size:
        raise ValueError(f"power has {p_obs.shape[1]} bins but freqs_hz has {f.size}")
    if not np.isfinite(p_obs).all() or (p_obs < 0).any():
        raise ValueError("power must be finite and non-negative")
    g = np.ones_like(f) if gain is None else check.as_float_1d(gain, "gain", min_length=f.size)
    if g.shape != f.shape or (g <= 0).any():
        raise ValueError("gain must be positive with one value per bin")
    w = 2.0 * np.pi * f / fs_hz
    n_spec = p_obs.shape[0]
    k_avg = np.broadcast_to(np.asarray(n_averaged, dtype=np.float64), (n_spec,))
    scaled = p_obs / g  # fit the pre-filter-free spectrum; G only rescales each bin's mean

    if start is None:
        params = _initial_guess(scaled, w, fs_hz, shape)
    else:
        params = np.array(start, dtype=np.float64, copy=True).reshape(n_spec, N_PARAMS)
    lower = np.array([w[0], np.log(1e-4), -600.0, -600.0, -10.0])
    upper = np.array([w[-1], np.log(0.69), 600.0, 600.0, 10.0])  # radius 0.5 .. 0.9999
    active = np.arange(n_spec)
    damping = np.full(n_spec, 1e-3)  # Levenberg-Marquardt, relative to the Fisher diagonal
    for _ in range(iterations):
        if active.size == 0:
            break
        obs = scaled[active]
        cur = params[active]
        model, deriv = _model(cur, w, shape)
        loss = _whittle_loss(obs, model)
        score = np.einsum("nm,nmk->nk", obs / model - 1.0, deriv)
        fisher = np.matmul(deriv.transpose(0, 2, 1), deriv)
        diagonal = fisher[:, range(N_PARAMS), range(N_PARAMS)] + 1e-12
        new, new_loss = cur.copy(), loss.copy()
        # Marquardt's damping instead of step halving: where a step fails, the next try leans
        # towards the gradient and shrinks, which also tames directions the data barely
        # determine (a floor far below a strong resonance).
        pending = np.arange(active.size)
        for _attempt in range(8):
            lam = damping[active[pending]]
            system = fisher[pending].copy()
            system[:, range(N_PARAMS), range(N_PARAMS)] += lam[:, None] * diagonal[pending]
            step = np.linalg.solve(system, score[pending][..., None])[..., 0]
            trial = np.minimum(np.maximum(cur[pending] + step, lower), upper)
            t_model, _ = _model(trial, w, shape, with_derivatives=False)
            t_loss = _whittle_loss(obs[pending], t_model)
            better = t_loss <= loss[pending]
            done = pending[better]
            new[done], new_loss[done] = trial[better], t_loss[better]
            damping[active[done]] = np.maximum(damping[active[done]] / 3.0, 1e-7)
            pending = pending[~better]
            damping[active[pending]] *= 10.0
            if pending.size == 0:
                break
        params[active] = new
        # Settled once an iteration gains less than 1e-6 in the loss (which rises by 1/2 per
        # standard error), or moves the pole angle by less than 1 % of its standard error. The
        # second test ends fits whose nuisance parameters creep on without changing the answer:
        # a floor far below a strong resonance can keep sinking towards zero for many steps.
        # 1/sqrt(F_00) is a lower bound of the standard error: a stricter test, and free.
        theta_sd = 1.0 / np.sqrt(diagonal[:, 0] * k_avg[active])
        still = (loss - new_loss > 1e-6) & (np.abs(new[:, 0] - cur[:, 0]) > 1e-2 * theta_sd)
        active = active[still]

    settled = np.ones(n_spec, dtype=bool)
    settled[active] = False
    _, deriv = _model(params, w, shape)
    fisher = np.matmul(deriv.transpose(0, 2, 1), deriv) * k_avg[:, None, None]
    theta_var = _inverse(fisher)[:, 0, 0]
    theta_lo, theta_hi = lower[0], upper[0]
    u_lo, u_hi = lower[1], upper[1]
    radius = np.exp(-np.exp(params[:, 1]))
    bin_width = w[1] - w[0]
    # A pole angle pinned to a band edge, or a radius at its bounds, is not an estimate.
    interior = (
        (params[:, 0] > theta_lo + bin_width)
        & (params[:, 0] < theta_hi - bin_width)
        & (params[:, 1] > u_lo + 1e-6)
        & (params[:, 1] < u_hi - 1e-6)
    )
    converged = interior & settled & np.isfinite(theta_var) & (theta_var > 0)
    resonance = np.where(converged, params[:, 0] * fs_hz / (2 * np.pi), np.nan)
    std = np.where(converged, np.sqrt(np.abs(theta_var)) * fs_hz / (2 * np.pi), np.nan)
    result = SpectrumFit(
        resonance_hz=resonance,
        std_hz=std,
        pole_radius=radius,
        resonance_level=np.exp(params[:, 2])
        * _peak_denominator(params[:, 0], np.exp(params[:, 1]), shape)[0],
        floor_level=np.exp(params[:, 3]),
        floor_tilt=params[:, 4],
        converged=converged,
        params=params,
    )
    if scalar:
        return SpectrumFit(
            *(np.asarray(getattr(result, name)[0]) for name in result.__dataclass_fields__)
        )
    return result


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
