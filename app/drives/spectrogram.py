"""The spectrogram of a wheel's corrected speed: columns computed from its uniform samples, and
the quantized form (one byte per value) the worker stores for the first view and the API can
send. Pure numpy on arrays; which view to serve is `app.drives.presenters.spectrogram`."""

from __future__ import annotations

import base64
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

# Columns of the spectrogram the drive page asks for first; the worker stores that view.
DEFAULT_COLUMNS = 400
DB_STEP = 0.5  # dB per step of a quantized spectrogram: finer than a heatmap's colours show


def quantize_db(power_db: np.ndarray) -> tuple[float, np.ndarray]:
    """(offset, steps): `power_db` ~= offset + DB_STEP * steps, one byte per value (a range of
    127 dB above the minimum; anything higher is clipped)."""
    offset = float(power_db.min()) if power_db.size else 0.0
    steps = np.clip(np.rint((power_db - offset) / DB_STEP), 0, 255).astype(np.uint8)
    return offset, steps


def body(
    t_s: np.ndarray,
    f_hz: np.ndarray,
    *,
    power_db: np.ndarray | None = None,
    quantized: tuple[float, np.ndarray] | None = None,
    encoding: Literal["json", "u8"] = "json",
) -> dict[str, Any]:
    """The response body of a spectrogram, from its power in dB or its quantized form.

    `power_db` holds one list per time column (`encoding="json"`); with `encoding="u8"` the
    same values come as `power_db_u8`, base64 of one byte per value in that order (shape
    `[len(t_s), len(f_hz)]`), to be read as `power_db_offset + power_db_step * byte`: a quarter
    of the bytes, and nothing to parse."""
    out: dict[str, Any] = {"t_s": np.round(t_s, 3), "f_hz": np.round(f_hz, 3)}
    if encoding == "u8":
        offset, steps = quantized if quantized is not None else quantize_db(power_db)  # type: ignore[arg-type]
        out |= {
            "power_db_u8": base64.b64encode(np.ascontiguousarray(steps).tobytes()).decode(),
            "power_db_offset": offset,
            "power_db_step": DB_STEP,
        }
        return out
    if power_db is None:
        assert quantized is not None
        power_db = quantized[0] + DB_STEP * quantized[1].astype(np.float64)
    # One row per time column; 0.1 dB is plenty.
    out["power_db"] = np.ascontiguousarray(np.round(power_db, 1))
    return out


def columns(
    segments: Sequence[tuple[float, np.ndarray]],
    fs_hz: float,
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_columns: int,
    max_hz: float = 120.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column times (s), frequencies (Hz) and power (dB, shape (columns, freqs)) of the uniform
    speed's `segments` ((start in s, samples) each, at `fs_hz`).

    Segments are transformed separately (2-s Hann windows, half overlap) so no window spans a
    dropped stretch; columns are max-pooled in time, which keeps short events visible. Only the
    samples whose windows centre inside [t0_s, t1_s] are transformed, so a zoom into a long drive
    costs what the zoomed range costs.
    """
    # Imported on the first spectrogram a process draws, not when the web starts: the pipeline's
    # spectra module brings scipy.signal, a second of CPU in every web process and command.
    from app.pipeline import spectra

    fs = float(fs_hz)
    columns_t, columns_p = [], []
    freqs = np.zeros(0)
    nperseg, step = int(2 * fs), int(fs)
    for t0, seg_all in segments:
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
        freqs, psd = spectra.segment_periodograms(seg, fs_hz=fs, nperseg=nperseg, step=step)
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
