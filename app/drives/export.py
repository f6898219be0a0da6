"""A drive's results as one file for the lab's own tools: MDF4 (asammdf's GUI, CANape), Parquet
(pandas, MATLAB, Spark) or CSV. Each holds, per wheel, the resonance track with its standard
error and speed, the tooth-error-corrected speed at its uniform rate, and the tooth errors, with
units and descriptions where the format has a place for them (MDF4 channel units and comments,
Parquet field metadata; CSV names carry the unit: `resonance_hz`, `speed_kmh`).

Parquet and CSV are one "long" table, a row per sample, `series` saying which of the three a
row belongs to (the three have different lengths); MDF4 has a channel group per wheel and
series, each on its own master (seconds; the tooth-error group's master counts teeth).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from app.drives.results import StoredWheel
from app.pipeline.vehicle import speed_kmh

FORMATS = {
    # format: (file extension, media type)
    "mf4": ("mf4", "application/octet-stream"),
    "parquet": ("parquet", "application/vnd.apache.parquet"),
    "csv": ("csv", "text/csv"),
}

# Column: (unit, description). The same names in every format.
COLUMNS = {
    "t_s": ("s", "time from the drive's first tooth event"),
    "resonance_hz": ("Hz", "tire torsional resonance, pole-angle frequency (Persson eq. 4.15)"),
    "resonance_std_hz": ("Hz", "standard error of resonance_hz (inverse Fisher information)"),
    "speed_rad_s": ("rad/s", "wheel speed corrected for tooth errors (eq. 2.59)"),
    "speed_kmh": ("km/h", "speed_rad_s times the vehicle's rolling radius"),
    "tooth": ("", "tooth number on the ring, 0 .. teeth - 1"),
    "tooth_error_rad": ("rad", "estimated tooth-angle error delta (eq. 2.57)"),
    "tooth_error_std_rad": ("rad", "standard error of tooth_error_rad"),
}
SERIES = {
    "resonance": "resonance track: one estimate per window",
    "speed": "corrected speed at its uniform rate (gaps where the drive was cut)",
    "tooth_errors": "tooth errors of the ring",
}


@dataclass(frozen=True)
class DriveExport:
    """What goes into the file: per wheel, each series as named columns."""

    drive_id: int
    about: dict[str, str]  # drive, vehicle, pipeline version, rolling radius, speed rate
    wheels: dict[str, dict[str, dict[str, np.ndarray]]]  # wheel -> series -> column -> values


def collect(
    drive_id: int, about: dict[str, str], stored: dict[str, StoredWheel], radius_m: float
) -> DriveExport:
    """The export's content from a drive's stored results (read with their uniform speed)."""
    wheels = {}
    for wheel, s in stored.items():
        track, teeth, uniform = s.track, s.tooth_errors, s.uniform
        speed = uniform.uniform_speed_rad_s.astype(np.float64)
        wheels[wheel] = {
            "resonance": {
                "t_s": track.resonance_t_s,
                "resonance_hz": track.resonance_hz,
                "resonance_std_hz": track.resonance_std_hz,
                "speed_rad_s": track.resonance_speed_rad_s,
                "speed_kmh": speed_kmh(track.resonance_speed_rad_s, radius_m),
            },
            "speed": {
                "t_s": uniform.t_s(),
                "speed_rad_s": speed,
                "speed_kmh": speed_kmh(speed, radius_m),
            },
            "tooth_errors": {
                "tooth": np.arange(teeth.tooth_errors_rad.size),
                "tooth_error_rad": teeth.tooth_errors_rad,
                "tooth_error_std_rad": teeth.tooth_error_std_rad,
            },
        }
    return DriveExport(drive_id=drive_id, about=about, wheels=wheels)


def render(export: DriveExport, file_format: str) -> bytes:
    if file_format == "mf4":
        return _mf4(export)
    table = _long_table(export)
    if file_format == "parquet":
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        return sink.getvalue().to_pybytes()
    sink = pa.BufferOutputStream()
    pa_csv.write_csv(table, sink)
    return sink.getvalue().to_pybytes()


def _schema(about: dict[str, str]) -> pa.Schema:
    series = "; ".join(f"{k}: {v}" for k, v in SERIES.items())
    return pa.schema(
        [
            pa.field("wheel", pa.string(), metadata={"description": "FL, FR, RL or RR"}),
            pa.field("series", pa.string(), metadata={"description": series}),
            *(
                pa.field(
                    name,
                    pa.int64() if name == "tooth" else pa.float64(),
                    metadata={"unit": unit, "description": text},
                )
                for name, (unit, text) in COLUMNS.items()
            ),
        ],
        metadata={f"tpms.{k}": v for k, v in about.items()},
    )


def _long_table(export: DriveExport) -> pa.Table:
    """A row per sample of every series of every wheel; a column a series lacks is null."""
    schema = _schema(export.about)
    parts = []
    for wheel, series in export.wheels.items():
        for name, columns in series.items():
            n = len(next(iter(columns.values())))
            arrays = []
            for field in schema:
                if field.name == "wheel":
                    arrays.append(pa.array([wheel] * n, pa.string()))
                elif field.name == "series":
                    arrays.append(pa.array([name] * n, pa.string()))
                elif field.name in columns:
                    arrays.append(pa.array(np.asarray(columns[field.name]), field.type))
                else:
                    arrays.append(pa.nulls(n, field.type))
            parts.append(pa.Table.from_arrays(arrays, schema=schema))
    return pa.concat_tables(parts) if parts else schema.empty_table()


def mdf_channel_name(wheel: str, series: str, column: str) -> str:
    """Unique in the file (asammdf looks channels up by name): the track's own speed columns
    carry the series' name, ``FL.resonance_speed_kmh`` beside the uniform ``FL.speed_kmh``."""
    prefix = "resonance_" if series == "resonance" and column.startswith("speed") else ""
    return f"{wheel}.{prefix}{column}"


def _mf4(export: DriveExport) -> bytes:
    from asammdf import MDF, Signal  # heavy import, only for this format

    mdf = MDF(version="4.10")
    mdf.header.comment = "; ".join(f"{k}: {v}" for k, v in export.about.items())
    for wheel, series in export.wheels.items():
        for name, columns in series.items():
            master_name = "tooth" if name == "tooth_errors" else "t_s"
            master = np.asarray(columns[master_name], dtype=np.float64)
            signals = [
                Signal(
                    np.asarray(values, dtype=np.float64),
                    master,
                    name=mdf_channel_name(wheel, name, column),
                    unit=COLUMNS[column][0],
                    comment=COLUMNS[column][1],
                )
                for column, values in columns.items()
                if column != master_name
            ]
            if master.size == 0:
                continue
            note = " (the master counts teeth, not seconds)" if name == "tooth_errors" else ""
            mdf.append(
                signals, acq_name=f"{wheel} {name}", comment=f"{wheel}: {SERIES[name]}{note}"
            )
    buffer = io.BytesIO()
    mdf.save(buffer, overwrite=True)
    return buffer.getvalue()


def about(drive: Any, vehicle: Any, radius_m: float, fs_hz: float | None) -> dict[str, str]:
    """The file's description of where its numbers come from."""
    out = {
        "drive_id": str(drive.id),
        "drive_label": drive.label or "",
        "vehicle": vehicle.name,
        "vehicle_id": str(vehicle.id),
        "original_file": drive.original_filename,
        "pipeline_version": drive.pipeline_version or "",
        "rolling_radius_m": f"{radius_m:g}",
    }
    if fs_hz is not None:
        out["speed_rate_hz"] = f"{fs_hz:g}"
    return out
