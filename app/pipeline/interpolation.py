"""From the event domain to a uniform time grid, thesis chapter 3.

All methods are linear in the data, eq. (3.2): ``y(n T) = sum_i w(i, n) x(t_i)``, with weights
that sum to one (3.3). The output grid is ``t = n / fs_hz`` on absolute time, so grids of different
segments (and wheels) line up sample for sample.

Each function takes the sample instants `t_s` (strictly increasing) and values `x` of one valid
segment and returns a `UniformSignal`. Grid points the method cannot support (outside the data,
or with no event in a kernel's reach) are NaN, never extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline._kernels import kernel_ratio, kernel_sums, speed_kernel_sums
from app.pipeline.tooth_errors import corrected_speed_rad_s

METHODS = ("linear", "oversampled_linear", "kernel", "filter")

# Each method's settings when `interpolate` runs it; `power_gain` describes these same filters.
OVERSAMPLING = 4  # "oversampled_linear": the fine grid's rate over the output's (section 3.2)
OVERSAMPLED_FILTER_ORDER = 4  # and its Butterworth decimation filter's order
KERNEL_HALF_WIDTHS_PER_SAMPLE = 1.0  # "kernel": d in output periods (Example 3.2)
FILTER_CUTOFF_HZ = 55.0  # "filter": the continuous Butterworth of Example 3.1
FILTER_WEIGHTS = 10  # and the past events it weighs, M


@dataclass(frozen=True)
class UniformSignal:
    """Samples ``values[n]`` at times ``t0_s + n / fs_hz``."""

    t0_s: float
    fs_hz: float
    values: NDArray[np.float64]

    @property
    def t_s(self) -> NDArray[np.float64]:
        return self.t0_s + np.arange(self.values.size) / self.fs_hz


def output_grid(t_first_s: float, t_last_s: float, fs_hz: float) -> tuple[int, int]:
    """First grid index ``n0`` and count of grid points ``n / fs_hz`` inside [t_first, t_last]."""
    n0 = int(np.ceil(t_first_s * fs_hz - 1e-9))
    n1 = int(np.floor(t_last_s * fs_hz + 1e-9))
    return n0, max(n1 - n0 + 1, 0)


def _check_events(t_s: object, x: object) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = check.as_float_1d(t_s, "t_s", min_length=2)
    v = check.as_float_1d(x, "x", min_length=2)
    if t.shape != v.shape:
        raise ValueError(f"t_s and x must have the same shape, got {t.shape} and {v.shape}")
    if (np.diff(t) <= 0).any():
        raise ValueError("t_s must be strictly increasing")
    return t, v


def interpolate_linear(
    t_s: NDArray[np.float64], x: NDArray[np.float64], *, fs_hz: float
) -> UniformSignal:
    """Linear interpolation, eqs. (3.5)-(3.6).

    Cheapest of all, but aliases everything above ``fs_hz / 2`` and, when events are denser than
    the grid, ignores the samples between grid points (section 3.2).
    """
    t, v = _check_events(t_s, x)
    fs_hz = check.positive(fs_hz, "fs_hz")
    n0, n = output_grid(t[0], t[-1], fs_hz)
    grid = (n0 + np.arange(n)) / fs_hz
    return UniformSignal(n0 / fs_hz, fs_hz, np.interp(grid, t, v))


def interpolate_oversampled_linear(
    t_s: NDArray[np.float64],
    x: NDArray[np.float64],
    *,
    fs_hz: float,
    oversampling: int = OVERSAMPLING,
    filter_order: int = OVERSAMPLED_FILTER_ORDER,
) -> UniformSignal:
    """Linear interpolation at ``oversampling * fs_hz``, low-pass, decimate (section 3.2).

    The low-pass is a causal Butterworth with normalised cut-off ``1 / oversampling`` (that is,
    ``fs_hz / 2``), as in the thesis; its group delay shows as the lag tau of Table 3.1.
    """
    t, v = _check_events(t_s, x)
    fs_hz = check.positive(fs_hz, "fs_hz")
    p = check.integer_at_least(oversampling, "oversampling", 2)
    order = check.integer_at_least(filter_order, "filter_order", 1)
    fine = interpolate_linear(t, v, fs_hz=p * fs_hz)
    # Decimate on the coarse grid n / fs_hz: fine index j is on it when (n0_fine + j) % p == 0.
    n0_fine = round(fine.t0_s * fine.fs_hz)
    first = (-n0_fine) % p
    sos = scipy.signal.butter(order, 1.0 / p, output="sos")
    # Start the filter in steady state at the first value, so the output has no start transient.
    zi = scipy.signal.sosfilt_zi(sos) * fine.values[0]
    smooth, _ = scipy.signal.sosfilt(sos, fine.values, zi=zi)
    coarse = smooth[first::p]
    return UniformSignal((n0_fine + first) / fine.fs_hz, fs_hz, coarse)


def epanechnikov(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Epanechnikov kernel of eq. (3.9) with d = 1: ``3/4 (1 - u^2)_+``."""
    return 0.75 * np.clip(1.0 - u * u, 0.0, None)


def interpolate_kernel(
    t_s: NDArray[np.float64],
    x: NDArray[np.float64],
    *,
    fs_hz: float,
    half_width_s: float | None = None,
) -> UniformSignal:
    """Epanechnikov kernel interpolation, eqs. (3.7)-(3.10).

    ``y(nT) = sum_i w(t_i - nT) x_i / sum_i w(t_i - nT)`` over the events within `half_width_s`
    (d, default one output period as in Example 3.2 and section 5.3.2). The kernel is a low-pass
    whose cut-off falls as d grows.

    Each event adds to the at most ``ceil(2 d fs)`` grid points within d of it (two for the
    default d), in one compiled pass: O(events * 2 d fs), no search per grid point.
    """
    t, v = _check_events(t_s, x)
    fs_hz = check.positive(fs_hz, "fs_hz")
    default_d = KERNEL_HALF_WIDTHS_PER_SAMPLE / fs_hz
    d = check.positive(half_width_s if half_width_s is not None else default_d, "half_width_s")
    n0, n = output_grid(t[0], t[-1], fs_hz)
    num, den = kernel_sums(t, v, fs_hz, d, n0, n)
    return UniformSignal(n0 / fs_hz, fs_hz, kernel_ratio(num, den))


def interpolate_speed(
    t_s: NDArray[np.float64],
    tooth_errors_rad: NDArray[np.float64],
    *,
    first_tooth: int,
    fs_hz: float,
    method: str = "kernel",
) -> UniformSignal:
    """The corrected wheel speed of one valid segment on the uniform grid.

    `calibration.corrected_speed_rad_s` (eq. 2.59: each value the mean over its interval, so it
    belongs to the interval's midpoint), then `interpolate` with `method`. For "kernel", the
    chain's own, both run as one compiled pass that never builds the per-event speed and midpoint
    arrays (three fewer passes over millions of events); the result is the same to the bit.

    Parameters
    ----------
    t_s : ndarray, shape (n_events,)
        Event times of the segment, seconds, strictly increasing.
    tooth_errors_rad : ndarray, shape (teeth,)
        ``delta_i``; zeros give the uncorrected speed of eq. (2.15).
    first_tooth : int
        Tooth of the interval ending at event 1 of `t_s`.
    fs_hz : float
        Output rate, Hz.
    method : str
        One of `METHODS`, with its default settings.
    """
    method = check.choice(method, "method", METHODS)
    fs_hz = check.positive(fs_hz, "fs_hz")
    t = check.as_float_1d(t_s, "t_s", min_length=3)
    delta = check.as_float_1d(tooth_errors_rad, "tooth_errors_rad", min_length=2)
    return speed_on_grid(t, delta, first_tooth=int(first_tooth), fs_hz=fs_hz, method=method)


def speed_on_grid(
    t_s: NDArray[np.float64],
    tooth_errors_rad: NDArray[np.float64],
    *,
    first_tooth: int,
    fs_hz: float,
    method: str,
) -> UniformSignal:
    """`interpolate_speed` on arguments already validated (the chain's own segments, whose
    times and tooth errors are finite by construction): one scan of each fewer."""
    if method != "kernel":
        speed = corrected_speed_rad_s(t_s, tooth_errors_rad, first_tooth=first_tooth)
        return interpolate(t_s[:-1] + 0.5 * np.diff(t_s), speed, fs_hz=fs_hz, method=method)
    first_mid = t_s[0] + 0.5 * (t_s[1] - t_s[0])
    last_mid = t_s[-2] + 0.5 * (t_s[-1] - t_s[-2])
    n0, n = output_grid(first_mid, last_mid, fs_hz)
    teeth = tooth_errors_rad.size
    angle = tooth_errors_rad + 2 * np.pi / teeth  # alpha + delta_i, eq. (2.59)
    d = KERNEL_HALF_WIDTHS_PER_SAMPLE / fs_hz
    num, den, increasing = speed_kernel_sums(t_s, angle, first_tooth % teeth, fs_hz, d, n0, n)
    if not increasing:
        raise ValueError("t_s must be strictly increasing within a segment")
    return UniformSignal(n0 / fs_hz, fs_hz, kernel_ratio(num, den))


def butterworth2_impulse(t_s: NDArray[np.float64], cutoff_hz: float) -> NDArray[np.float64]:
    """Impulse response of a 2nd-order Butterworth low-pass, eq. (3.16) up to scale; 0 for t < 0."""
    w0 = 2 * np.pi * cutoff_hz
    a = w0 / np.sqrt(2.0)
    tt = np.maximum(t_s, 0.0)
    return np.where(t_s >= 0, np.exp(-a * tt) * np.sin(a * tt), 0.0)


def interpolate_filter(
    t_s: NDArray[np.float64],
    x: NDArray[np.float64],
    *,
    fs_hz: float,
    cutoff_hz: float = FILTER_CUTOFF_HZ,
    n_weights: int = FILTER_WEIGHTS,
) -> UniformSignal:
    """Causal filter-based interpolation, eq. (3.19).

    ``y(nT) = sum_{i=k-M}^{k} h(nT - t_i) dt_i x_i / sum h(nT - t_i) dt_i`` where ``t_k`` is the
    last event at or before nT and ``h`` the impulse response of a continuous 2nd-order
    Butterworth low-pass (Example 3.1). Only past events are used (prediction), so the output lags.
    """
    t, v = _check_events(t_s, x)
    fs_hz = check.positive(fs_hz, "fs_hz")
    cutoff_hz = check.positive(cutoff_hz, "cutoff_hz")
    m = check.integer_at_least(n_weights, "n_weights", 1)
    dt = np.empty_like(t)
    dt[1:] = np.diff(t)
    dt[0] = dt[1]
    # The first grid point needs M events of history.
    n0, n = output_grid(t[min(m, t.size - 1)], t[-1], fs_hz)
    grid = (n0 + np.arange(n)) / fs_hz
    k = np.searchsorted(t, grid, side="right") - 1
    num = np.zeros(n)
    den = np.zeros(n)
    for j in range(m + 1):
        idx = np.maximum(k - j, 0)
        w = butterworth2_impulse(grid - t[idx], cutoff_hz) * dt[idx]
        num += w * v[idx]
        den += w
    with np.errstate(invalid="ignore", divide="ignore"):
        values = np.where(den > 0, num / den, np.nan)
    return UniformSignal(n0 / fs_hz, fs_hz, values)


def interpolate(
    t_s: NDArray[np.float64], x: NDArray[np.float64], *, fs_hz: float, method: str = "kernel"
) -> UniformSignal:
    """Dispatch to one of `METHODS` with its default settings."""
    method = check.choice(method, "method", METHODS)
    if method == "linear":
        return interpolate_linear(t_s, x, fs_hz=fs_hz)
    if method == "oversampled_linear":
        return interpolate_oversampled_linear(t_s, x, fs_hz=fs_hz)
    if method == "kernel":
        return interpolate_kernel(t_s, x, fs_hz=fs_hz)
    return interpolate_filter(t_s, x, fs_hz=fs_hz)


def power_gain(method: str, freqs_hz: NDArray[np.float64], *, fs_hz: float) -> NDArray[np.float64]:
    """Power response |H(f)|^2 of each method's built-in low-pass, with default settings.

    The resonance fit divides it out, so a method's roll-off over the band does not tilt the
    resonance peak (the Epanechnikov kernel alone loses 35 % of the power between 30 and 60 Hz,
    which moves a fitted 45 Hz mode down by ~0.1 Hz). For event-based sums these are the
    responses of the continuous weighting functions, which is what the sums approach when several
    events fall within a weight's reach (> 200 events/s at 240 Hz).

    * "linear": 1 (its two-point weights roll off at the event rate, far above the band).
    * "oversampled_linear": the Butterworth decimation filter.
    * "kernel": the Fourier transform of (3.9), ``3 (sin x - x cos x) / x^3``, ``x = 2 pi f d``.
    * "filter": the continuous 2nd-order Butterworth of Example 3.1, ``1 / (1 + (f/fc)^4)``;
      only while its M = 10 past events span the impulse response (a few ms at 55 Hz): with
      denser events the sum truncates it and passes more (~0.96 at 60 Hz with 5000 events/s).
    """
    method = check.choice(method, "method", METHODS)
    f = np.asarray(freqs_hz, dtype=np.float64)
    fs_hz = check.positive(fs_hz, "fs_hz")
    if method == "linear":
        return np.ones_like(f)
    if method == "oversampled_linear":
        p = OVERSAMPLING
        sos = scipy.signal.butter(OVERSAMPLED_FILTER_ORDER, 1.0 / p, output="sos")
        _, h = scipy.signal.sosfreqz(sos, worN=f, fs=p * fs_hz)
        return np.asarray(np.abs(h) ** 2)
    if method == "kernel":
        x = 2 * np.pi * f * (KERNEL_HALF_WIDTHS_PER_SAMPLE / fs_hz)
        with np.errstate(invalid="ignore", divide="ignore"):
            h = np.where(x > 1e-4, 3.0 * (np.sin(x) - x * np.cos(x)) / x**3, 1.0)
        return np.asarray(h * h)
    return np.asarray(1.0 / (1.0 + (f / FILTER_CUTOFF_HZ) ** 4))
