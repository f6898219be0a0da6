"""What the worker stores per wheel, and the views the API serves from it."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from app.pipeline import WheelResult
from app.pipeline.spectra import (
    first_seconds,
    segment_periodograms,
    uncorrected_signals,
    welch_spectrum,
)

SPECTRUM_SECONDS = 300.0
# Columns of the spectrogram the drive page asks for first; the worker stores that view.
DEFAULT_COLUMNS = 400
STORED_VIEW_KEYS = ("spectrogram_t_s", "spectrogram_f_hz", "spectrogram_db_min", "spectrogram_db_q")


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
    uniform_arrays = _uniform_arrays(result, fs_hz)
    view_t, view_f, view_db = spectrogram_columns(
        uniform_arrays, t0_s=None, t1_s=None, max_columns=DEFAULT_COLUMNS
    )
    # The page's first view, ready.
    db_min, view_q = quantize_db(view_db)
    small = _npz(
        spectrogram_t_s=view_t,
        spectrogram_f_hz=view_f,
        spectrogram_db_min=np.array([db_min]),
        spectrogram_db_q=view_q,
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
    return small, _npz(**uniform_arrays)


def _uniform_arrays(result: WheelResult, fs_hz: float) -> dict[str, np.ndarray]:
    return {
        "uniform_t0_s": np.array([u.t0_s for u in result.uniform]),
        "uniform_lengths": np.array([u.values.size for u in result.uniform], dtype=np.int64),
        "uniform_fs_hz": np.array([fs_hz]),
        "uniform_speed_rad_s": (
            np.concatenate([u.values for u in result.uniform]).astype(np.float32)
            if result.uniform
            else np.zeros(0, np.float32)
        ),
    }


def _npz(**arrays: np.ndarray) -> bytes:
    # Uncompressed: float noise compresses poorly and zlib would cost ~0.3 s per wheel-hour.
    buffer = io.BytesIO()
    # numpy's stubs read **arrays as possibly its `allow_pickle` flag (numpy >= 2.1 only).
    np.savez(buffer, **arrays)  # type: ignore[arg-type]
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


DB_STEP = 0.5  # dB per step of a quantized spectrogram: finer than a heatmap's colours show


def quantize_db(power_db: np.ndarray) -> tuple[float, np.ndarray]:
    """(offset, steps): `power_db` ~= offset + DB_STEP * steps, one byte per value (a range of
    127 dB above the minimum; anything higher is clipped)."""
    offset = float(power_db.min()) if power_db.size else 0.0
    steps = np.clip(np.rint((power_db - offset) / DB_STEP), 0, 255).astype(np.uint8)
    return offset, steps


def spectrogram(
    arrays: dict[str, np.ndarray],
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_columns: int,
    max_hz: float = 120.0,
    encoding: Literal["json", "u8"] = "json",
) -> dict[str, Any]:
    """Power of the corrected speed over time and frequency, pooled to at most `max_columns`.

    `power_db` holds one list per time column (`encoding="json"`); with `encoding="u8"` the
    same values come as `power_db_u8`, base64 of one byte per value in that order (shape
    `[len(t_s), len(f_hz)]`), to be read as `power_db_offset + power_db_step * byte`: a quarter
    of the bytes, and nothing to parse. The default view of a drive (no window,
    `DEFAULT_COLUMNS`) is stored by the worker and read from `arrays` when present; anything
    else is computed from the uniform corrected speed."""
    stored = (
        t0_s is None
        and t1_s is None
        and max_columns == DEFAULT_COLUMNS
        and "spectrogram_db_q" in arrays
    )
    if stored:
        t, f = arrays["spectrogram_t_s"], arrays["spectrogram_f_hz"]
        offset, steps = float(arrays["spectrogram_db_min"][0]), arrays["spectrogram_db_q"]
    else:
        t, f, power_db = spectrogram_columns(
            arrays, t0_s=t0_s, t1_s=t1_s, max_columns=max_columns, max_hz=max_hz
        )
        if encoding == "u8":
            offset, steps = quantize_db(power_db)
    body: dict[str, Any] = {"t_s": np.round(t, 3), "f_hz": np.round(f, 3)}
    if encoding == "u8":
        body |= {
            "power_db_u8": base64.b64encode(np.ascontiguousarray(steps).tobytes()).decode(),
            "power_db_offset": offset,
            "power_db_step": DB_STEP,
        }
    else:
        if stored:
            power_db = offset + DB_STEP * steps.astype(np.float64)
        # One row per time column; 0.1 dB is plenty.
        body["power_db"] = np.ascontiguousarray(np.round(power_db, 1))
    return body


def spectrogram_columns(
    arrays: dict[str, np.ndarray],
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_columns: int,
    max_hz: float = 120.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column times (s), frequencies (Hz) and power (dB, shape (columns, freqs)).

    Segments are transformed separately (2-s Hann windows, half overlap) so no window spans a
    dropped stretch; columns are max-pooled in time, which keeps short events visible. Only the
    samples whose windows centre inside [t0_s, t1_s] are transformed, so a zoom into a long drive
    costs what the zoomed range costs.
    """
    fs = float(arrays["uniform_fs_hz"][0])
    values = arrays["uniform_speed_rad_s"]
    columns_t, columns_p = [], []
    freqs = np.zeros(0)
    offset = 0
    nperseg, step = int(2 * fs), int(fs)
    for t0, n in zip(arrays["uniform_t0_s"], arrays["uniform_lengths"], strict=True):
        seg_all = values[offset : offset + int(n)]
        offset += int(n)
        if seg_all.size < nperseg:
            continue
        # Window j starts at sample j * step and is centred at t0 + (j * step + nperseg / 2) / fs.
        last = (seg_all.size - nperseg) // step
        first_j = (
            0 if t0_s is None else max(int(np.ceil(((t0_s - t0) * fs - nperseg / 2) / step)), 0)
        )
        last_j = (
            last
            if t1_s is None
            else min(int(np.floor(((t1_s - t0) * fs - nperseg / 2) / step)), last)
        )
        if last_j < first_j:
            continue
        seg = seg_all[first_j * step : last_j * step + nperseg].astype(np.float64)
        # Grid points with no tooth event in the kernel's reach are NaN (slow driving): bridge
        # them for the transform, then leave out every window that was more than 5 % bridged.
        finite = np.isfinite(seg)
        if not finite.any():
            continue
        if not finite.all():
            idx = np.flatnonzero(finite)
            seg = np.interp(np.arange(seg.size), idx, seg[idx])
        freqs, psd = segment_periodograms(seg, fs_hz=fs, nperseg=nperseg, step=step)
        power = psd.T
        starts = np.arange(psd.shape[0]) * step
        times = (starts + nperseg / 2) / fs
        missing = np.concatenate(([0], np.cumsum(~finite)))
        bridged = missing[starts + nperseg] - missing[starts]  # NaN samples in each window
        keep = bridged <= 0.05 * nperseg
        columns_t.append((times + float(t0) + first_j * step / fs)[keep])
        columns_p.append(power[:, keep])
    if not columns_t or sum(c.size for c in columns_t) == 0:
        return np.zeros(0), np.zeros(0), np.zeros((0, 0))
    t = np.concatenate(columns_t)
    p = np.concatenate(columns_p, axis=1)
    band = freqs <= max_hz
    p = p[band]
    if t.size > max_columns:
        group = int(np.ceil(t.size / max_columns))
        n_groups = t.size // group
        p = p[:, : n_groups * group].reshape(p.shape[0], n_groups, group).max(axis=2)
        t = t[: n_groups * group].reshape(n_groups, group).mean(axis=1)
    return t, freqs[band], 10 * np.log10(np.maximum(p, 1e-30)).T
