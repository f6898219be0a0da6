"""What the worker stores per wheel, and the views the API serves from it."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.signal

from app.pipeline import WheelResult
from app.pipeline.spectra import first_seconds, uncorrected_signals, welch_spectrum

SPECTRUM_SECONDS = 300.0


def pack(result: WheelResult) -> tuple[bytes, bytes]:
    """One wheel's results as two .npz blobs: the small arrays every view needs (track, speed
    profile, tooth errors, raw and corrected spectra), and the corrected speed at its uniform rate,
    which only spectrograms read."""
    # Spectra from the first 5 minutes of valid driving: 150 averaged 4-s windows show every
    # tooth-error harmonic, and a long drive does not pay a second interpolation of all its events.
    fs_hz = result.uniform[0].fs_hz if result.uniform else 240.0
    corrected = welch_spectrum(first_seconds(list(result.uniform), SPECTRUM_SECONDS))
    raw = welch_spectrum(
        uncorrected_signals(
            result.timeline, teeth=result.teeth, fs_hz=fs_hz, max_duration_s=SPECTRUM_SECONDS
        )
    )
    small = _npz(
        tooth_errors_rad=result.tooth_errors_rad,
        tooth_error_std_rad=result.tooth_error_std_rad,
        resonance_t_s=result.resonance_t_s,
        resonance_hz=result.resonance_hz,
        resonance_std_hz=result.resonance_std_hz,
        resonance_speed_rad_s=result.resonance_speed_rad_s,
        resonance_bandwidth_hz=result.resonance_bandwidth_hz,
        speed_t_s=result.speed_t_s,
        speed_rad_s=result.speed_rad_s,
        spectrum_freqs_hz=corrected.freqs_hz,
        spectrum_corrected_psd=corrected.psd,
        spectrum_raw_psd=raw.psd,
    )
    uniform = _npz(
        uniform_t0_s=np.array([u.t0_s for u in result.uniform]),
        uniform_lengths=np.array([u.values.size for u in result.uniform], dtype=np.int64),
        uniform_fs_hz=np.array([fs_hz]),
        uniform_speed_rad_s=(
            np.concatenate([u.values for u in result.uniform]).astype(np.float32)
            if result.uniform
            else np.zeros(0, np.float32)
        ),
    )
    return small, uniform


def _npz(**arrays: np.ndarray) -> bytes:
    # Uncompressed: float noise compresses poorly and zlib would cost ~0.3 s per wheel-hour.
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def unpack(blob: bytes, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of a blob; only `keys` (those present) when given, each read lazily."""
    with np.load(io.BytesIO(blob)) as data:
        names = data.files if keys is None else [k for k in keys if k in data.files]
        return {k: np.asarray(data[k]) for k in names}


def summary(result: WheelResult) -> dict[str, Any]:
    f = result.resonance_hz
    return {
        "valid_fraction": float(result.valid_fraction),
        "resonance_hz_mean": float(np.mean(f)) if f.size else None,
        "resonance_hz_std": float(np.std(f)) if f.size > 1 else None,
        "line_estimates": int(result.n_line_estimates),
        "dropped": [
            {
                "first_event": d.first_event,
                "last_event": d.last_event,
                "reason": d.reason,
                "duration_s": round(d.duration_s, 6),
            }
            for d in result.timeline.dropped
        ],
    }


def spectrogram(
    arrays: dict[str, np.ndarray],
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_columns: int,
    max_hz: float = 120.0,
) -> dict[str, Any]:
    """Power of the corrected speed over time and frequency, pooled to at most `max_columns`.

    Segments are transformed separately (2-s Hann windows, half overlap) so no window spans a
    dropped stretch; columns are max-pooled in time, which keeps short events visible.
    """
    fs = float(arrays["uniform_fs_hz"][0])
    values = arrays["uniform_speed_rad_s"].astype(np.float64)
    columns_t, columns_p = [], []
    freqs = np.zeros(0)
    offset = 0
    nperseg, step = int(2 * fs), int(fs)
    for t0, n in zip(arrays["uniform_t0_s"], arrays["uniform_lengths"], strict=True):
        seg = values[offset : offset + int(n)]
        offset += int(n)
        if seg.size < nperseg:
            continue
        # Grid points with no tooth event in the kernel's reach are NaN (slow driving): bridge
        # them for the transform, then leave out every window that was more than 5 % bridged.
        finite = np.isfinite(seg)
        if not finite.any():
            continue
        if not finite.all():
            idx = np.flatnonzero(finite)
            seg = np.interp(np.arange(seg.size), idx, seg[idx])
        freqs, times, power = scipy.signal.spectrogram(
            seg - seg.mean(),
            fs=fs,
            window="hann",
            nperseg=nperseg,
            noverlap=nperseg - step,
            detrend="linear",
            scaling="density",
        )
        starts = np.arange(times.size) * step
        missing = np.concatenate(([0], np.cumsum(~finite)))
        bridged = missing[starts + nperseg] - missing[starts]  # NaN samples in each window
        times = times + float(t0)
        keep = bridged <= 0.05 * nperseg
        if t0_s is not None:
            keep &= times >= t0_s
        if t1_s is not None:
            keep &= times <= t1_s
        columns_t.append(times[keep])
        columns_p.append(power[:, keep])
    if not columns_t or sum(c.size for c in columns_t) == 0:
        return {"t_s": [], "f_hz": [], "power_db": []}
    t = np.concatenate(columns_t)
    p = np.concatenate(columns_p, axis=1)
    band = freqs <= max_hz
    p = p[band]
    if t.size > max_columns:
        group = int(np.ceil(t.size / max_columns))
        n_groups = t.size // group
        p = p[:, : n_groups * group].reshape(p.shape[0], n_groups, group).max(axis=2)
        t = t[: n_groups * group].reshape(n_groups, group).mean(axis=1)
    power_db = 10 * np.log10(np.maximum(p, 1e-30))
    return {
        "t_s": np.round(t, 3).tolist(),
        "f_hz": np.round(freqs[band], 3).tolist(),
        "power_db": np.round(power_db.T, 1).tolist(),  # one row per time column; 0.1 dB is plenty
    }
