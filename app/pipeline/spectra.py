"""Spectra: the periodogram (4.6), and average spectra of a wheel's speed, raw against corrected,
as in Figures 1.3 and 5.6."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline._validation import as_float_1d
from app.pipeline.events import EventTimeline
from app.pipeline.interpolation import UniformSignal, interpolate_speed


@dataclass(frozen=True)
class SpeedSpectrum:
    """Welch power spectral density, (rad/s)^2 / Hz, on `freqs_hz`."""

    freqs_hz: NDArray[np.float64]
    psd: NDArray[np.float64]


_WINDOWS_PER_BLOCK = 1024


def periodogram(
    y: NDArray[np.float64], fs_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``|X(n)|^2 / N`` of eq. (4.6) on the non-negative frequencies ``n / (N T_s)``."""
    x = np.asarray(y, dtype=np.float64)
    spectrum = np.fft.rfft(x)
    power = (spectrum.real**2 + spectrum.imag**2) / x.size
    return np.asarray(np.fft.rfftfreq(x.size, 1.0 / fs_hz), dtype=np.float64), power


def segment_periodograms(
    x: NDArray[np.float64], *, fs_hz: float, nperseg: int, step: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One-sided power spectral densities of the windows of `x` that start every `step` samples:
    (freqs_hz, psd with shape (windows, freqs)); Hann window, each window linearly detrended.

    The same numbers as `scipy.signal.spectrogram(x, fs_hz, "hann", nperseg, nperseg - step,
    detrend="linear", scaling="density")` (transposed), computed for all windows at once: scipy
    detrends window by window in Python, which cost ~0.1 s per wheel-hour."""
    x = as_float_1d(x, "x")
    if nperseg < 2 or not 1 <= step <= nperseg:
        raise ValueError(f"need nperseg >= 2 and 1 <= step <= nperseg, got {nperseg}, {step}")
    freqs_hz = np.asarray(np.fft.rfftfreq(nperseg, d=1.0 / fs_hz), dtype=np.float64)
    if x.size < nperseg:
        return freqs_hz, np.zeros((0, freqs_hz.size))
    frames = np.lib.stride_tricks.sliding_window_view(x, nperseg)[::step]
    # Least-squares line through each window: the centred ramp is orthogonal to the constant.
    ramp = np.arange(nperseg) - (nperseg - 1) / 2.0
    window = scipy.signal.get_window("hann", nperseg)
    psd = np.empty((frames.shape[0], freqs_hz.size))
    for first in range(0, frames.shape[0], _WINDOWS_PER_BLOCK):  # bounded temporaries
        block = frames[first : first + _WINDOWS_PER_BLOCK]
        mean = block.mean(axis=1, keepdims=True)
        slope = (block @ ramp)[:, None] / (ramp @ ramp)
        spectra = np.fft.rfft((block - mean - slope * ramp) * window, axis=1)
        psd[first : first + block.shape[0]] = spectra.real**2 + spectra.imag**2
    psd /= fs_hz * (window @ window)
    # One-sided: every bin but DC (and Nyquist for an even length) carries its mirror's power.
    psd[:, 1 : nperseg // 2 + (nperseg % 2)] *= 2.0
    return freqs_hz, psd


def welch_spectrum(signals: list[UniformSignal], *, segment_s: float = 4.0) -> SpeedSpectrum:
    """Welch's average over all segments of all signals (Hann, half overlap, linear detrend)."""
    if not signals:
        return SpeedSpectrum(np.zeros(0), np.zeros(0))
    fs = signals[0].fs_hz
    n = round(segment_s * fs)
    total = None
    weight = 0
    freqs = np.zeros(0)
    for sig in signals:
        x = sig.values[np.isfinite(sig.values)]
        if x.size < n:
            continue
        freqs, psd = segment_periodograms(x, fs_hz=fs, nperseg=n, step=n // 2)
        total = psd.sum(axis=0) if total is None else total + psd.sum(axis=0)
        weight += psd.shape[0]
    if total is None:
        return SpeedSpectrum(np.zeros(0), np.zeros(0))
    return SpeedSpectrum(freqs, total / weight)


def uncorrected_signals(
    timeline: EventTimeline,
    *,
    teeth: int,
    fs_hz: float,
    interpolation: str = "kernel",
    max_duration_s: float | None = None,
) -> list[UniformSignal]:
    """The speed of eq. (2.15), without tooth-error correction, on the same grid as the chain's;
    only the first `max_duration_s` of valid driving when given."""
    zeros = np.zeros(teeth)
    out = []
    remaining = np.inf if max_duration_s is None else max_duration_s
    for seg in timeline.segments:
        if remaining <= 0:
            break
        t = timeline.t_s[seg.start : seg.stop]
        t = t[: int(np.searchsorted(t, t[0] + remaining, side="right"))]
        if t.size < 3:
            continue
        remaining -= t[-1] - t[0]
        out.append(interpolate_speed(t, zeros, first_tooth=1, fs_hz=fs_hz, method=interpolation))
    return out


def first_seconds(signals: list[UniformSignal], seconds: float) -> list[UniformSignal]:
    """The signals cut to their first `seconds` in total."""
    out = []
    remaining = seconds
    for sig in signals:
        if remaining <= 0:
            break
        n = min(sig.values.size, int(remaining * sig.fs_hz))
        out.append(UniformSignal(sig.t0_s, sig.fs_hz, sig.values[:n]))
        remaining -= n / sig.fs_hz
    return out
