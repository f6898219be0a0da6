"""Average spectra of a wheel's speed: raw against corrected, as in Figures 1.3 and 5.6."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline.calibration import corrected_speed_rad_s
from app.pipeline.events import EventTimeline
from app.pipeline.interpolation import UniformSignal, interpolate


@dataclass(frozen=True)
class SpeedSpectrum:
    """Welch power spectral density, (rad/s)^2 / Hz, on `freqs_hz`."""

    freqs_hz: NDArray[np.float64]
    psd: NDArray[np.float64]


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
        freqs, psd = scipy.signal.welch(x, fs=fs, nperseg=n, noverlap=n // 2, detrend="linear")
        count = 1 + (x.size - n) // (n // 2)
        total = psd * count if total is None else total + psd * count
        weight += count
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
        speed = corrected_speed_rad_s(t, zeros)
        out.append(interpolate(t[:-1] + 0.5 * np.diff(t), speed, fs_hz=fs_hz, method=interpolation))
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
