"""What the drive routes answer: stored results turned into response bodies (DTOs, the thinned
series of the plots, dB, CSV). Pure functions of what the service returns; no database."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi.responses import PlainTextResponse

from app.core.responses import ArrayJSONResponse
from app.drives.models import Drive
from app.drives.results import StoredWheel
from app.drives.schemas import DriveRead, WheelSummary
from app.pipeline.vehicle import speed_kmh


def drive_read(drive: Drive) -> DriveRead:
    """A drive with its wheel rows, as the API shows it."""
    wheels = {
        w.wheel: WheelSummary(
            events=w.events,
            valid_fraction=w.valid_fraction,
            resonance_hz_mean=w.resonance_hz_mean,
            resonance_hz_std=w.resonance_hz_std,
            error=w.error,
            dropped=w.dropped,
            pattern_teeth=w.pattern_teeth,
            line_estimates=w.line_estimates,
        )
        for w in drive.wheels
    }
    return DriveRead(
        id=drive.id,
        vehicle_id=drive.vehicle_id,
        label=drive.label,
        started_at=drive.started_at,
        pressures_kpa=drive.pressures_kpa,
        original_filename=drive.original_filename,
        file_format=drive.file_format,
        file_size=drive.file_size,
        status=drive.status,
        error=drive.error,
        pipeline_version=drive.pipeline_version,
        duration_s=drive.duration_s,
        warnings=drive.warnings or [],
        tooth_error_calibration_id=drive.tooth_error_calibration_id,
        attempts=drive.attempts,
        created_at=drive.created_at,
        wheels=wheels,
    )


def full_resolution(fmt: str, max_points: int) -> int:
    """A CSV download holds every stored sample; `max_points` thins only what is plotted."""
    return 2**62 if fmt == "csv" else max_points


# Consecutive samples further apart than this many times the series' usual step are a gap (a
# stop, a dropped stretch): no average is taken across one, so a plot can draw it as a gap
# instead of a line through values that were never measured.
GAP_STEPS = 3.0


def decimate(
    t: np.ndarray,
    values: dict[str, np.ndarray],
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_points: int,
) -> tuple[dict[str, np.ndarray], bool]:
    """Restrict to [t0, t1] and average down to at most `max_points` points per series; the
    flag says whether it had to.

    Samples where any series is not finite (no tooth event near a grid point at walking pace)
    are left out: JSON has no NaN, and a gap is what the data has there. Groups never span a
    gap (`GAP_STEPS`): each run between gaps is averaged on its own, so the thinned series has
    its gaps where the full one has them."""
    keep = np.isfinite(t)
    for v in values.values():
        keep &= np.isfinite(v)
    if t0_s is not None:
        keep &= t >= t0_s
    if t1_s is not None:
        keep &= t <= t1_s
    t = t[keep]
    series = {k: v[keep] for k, v in values.items()}
    decimated = bool(t.size > max_points)
    if decimated:
        starts = run_starts(t, max_runs=max(1, max_points // 2))
        group = int(np.ceil(t.size / max(max_points - starts.size, 1)))
        # Each run cut into groups of `group` samples (its last group may be shorter).
        index = np.arange(t.size)
        run = np.searchsorted(starts, index, side="right") - 1
        bucket = run * (t.size + 1) + (index - starts[run]) // group
        _, label = np.unique(bucket, return_inverse=True)
        counts = np.bincount(label)
        t = np.bincount(label, weights=t) / counts
        series = {k: np.bincount(label, weights=v) / counts for k, v in series.items()}
    return {"t_s": np.round(t, 4), **{k: np.round(v, 5) for k, v in series.items()}}, decimated


def run_starts(t: np.ndarray, *, max_runs: int) -> np.ndarray:
    """Indices where a run of `t` (sorted) begins: 0, and after each gap of more than
    `GAP_STEPS` median steps (only the `max_runs - 1` widest, if there are more)."""
    if t.size < 3:
        return np.zeros(1, dtype=np.int64)
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > GAP_STEPS * float(np.median(dt)))
    if gaps.size >= max_runs:
        gaps = np.sort(gaps[np.argsort(dt[gaps])[::-1][: max_runs - 1]])
    return np.concatenate([[0], gaps + 1]).astype(np.int64)


def _thinned(
    columns: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]],
    *,
    t0_s: float | None,
    t1_s: float | None,
    max_points: int,
) -> tuple[dict[str, dict[str, np.ndarray]], bool]:
    """Each wheel's (time, named series) thinned to the window."""
    wheels, decimated = {}, False
    for wheel, (t, series) in columns.items():
        wheels[wheel], thinned = decimate(t, series, t0_s=t0_s, t1_s=t1_s, max_points=max_points)
        decimated |= thinned
    return wheels, decimated


def resonance_series(
    stored: dict[str, StoredWheel], radius_m: float, **window: Any
) -> tuple[dict[str, dict[str, np.ndarray]], bool]:
    """Each wheel's resonance track (Hz, its std, the speed in rad/s and km/h), thinned to
    `window` (t0_s, t1_s, max_points of `decimate`)."""
    columns = {}
    for wheel, s in stored.items():
        track = s.track
        columns[wheel] = (
            track.resonance_t_s,
            {
                "f_hz": track.resonance_hz,
                "std_hz": track.resonance_std_hz,
                "speed_rad_s": track.resonance_speed_rad_s,
                "speed_kmh": speed_kmh(track.resonance_speed_rad_s, radius_m),
            },
        )
    return _thinned(columns, **window)


def speed_series(
    stored: dict[str, StoredWheel], radius_m: float, **window: Any
) -> tuple[dict[str, dict[str, np.ndarray]], bool]:
    """Each wheel's speed profile in rad/s and km/h, thinned to `window`."""
    columns = {
        wheel: (
            s.speed.speed_t_s,
            {
                "speed_rad_s": s.speed.speed_rad_s,
                "speed_kmh": speed_kmh(s.speed.speed_rad_s, radius_m),
            },
        )
        for wheel, s in stored.items()
    }
    return _thinned(columns, **window)


def tooth_error_series(stored: dict[str, StoredWheel]) -> dict[str, dict[str, Any]]:
    return {
        wheel: {
            "tooth_errors_rad": s.tooth_errors.tooth_errors_rad.tolist(),
            "tooth_error_std_rad": s.tooth_errors.tooth_error_std_rad.tolist(),
        }
        for wheel, s in stored.items()
    }


def periodogram_series(stored: dict[str, StoredWheel]) -> dict[str, dict[str, Any]]:
    """The raw and corrected average spectra in dB (floored at -300 dB), to 0.01 dB."""

    def db(psd: np.ndarray) -> list[float]:
        return np.round(10 * np.log10(np.maximum(psd, 1e-30)), 2).tolist()

    return {
        wheel: {
            "f_hz": np.round(s.spectra.spectrum_freqs_hz, 3).tolist(),
            "raw_db": db(s.spectra.spectrum_raw_psd),
            "corrected_db": db(s.spectra.spectrum_corrected_psd),
        }
        for wheel, s in stored.items()
    }


# A file's columns are named as the export's (app/drives/export.py COLUMNS), one name for one
# quantity in every file; the JSON keeps its short names, which scripts already read.
CSV_NAMES = {"f_hz": "resonance_hz", "std_hz": "resonance_std_hz"}


def series_response(
    wheels: dict[str, dict[str, Any]], fmt: str, name: str, *, decimated: bool
) -> ArrayJSONResponse | PlainTextResponse:
    """JSON ``{"wheels": ..., "decimated": ...}``, or the same as CSV (one row per wheel and
    sample; never decimated)."""
    if fmt == "json":
        # Arrays as they are; no validation pass.
        return ArrayJSONResponse({"wheels": wheels, "decimated": decimated})
    columns = sorted(
        {k for series in wheels.values() for k in series if k != "t_s"},
        key=lambda k: CSV_NAMES.get(k, k),
    )
    lines = [",".join(["wheel", "t_s", *(CSV_NAMES.get(c, c) for c in columns)])]
    for wheel, series in wheels.items():
        as_lists = {k: np.asarray(v).tolist() for k, v in series.items()}
        for i, t in enumerate(as_lists["t_s"]):
            lines.append(",".join([wheel, repr(t), *(repr(as_lists[c][i]) for c in columns)]))
    return PlainTextResponse(
        "\n".join(lines) + "\n",
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{name}.csv"'},
    )
