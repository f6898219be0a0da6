"""Parsers for uploaded drive logs: CSV, Parquet and ASAM MDF4, into per-wheel event arrays.

Accepted content, whatever the container:

* columns ``wheel`` and ``counter`` (raw ABS counter per tooth event, ``0 <= c < 2**bits``), or
  ``wheel`` and ``time_s`` (tooth-event time in seconds);
* ``wheel`` one of FL, FR, RL, RR; rows in logging order, wheels interleaved, each wheel's rows
  in time order; 1-4 wheels.
* MDF4: one channel per wheel named FL/FR/RL/RR holding counter values, one channel group per
  wheel as loggers write event data. Each channel is read on its own; nothing is resampled.

Parsing is columnar (pyarrow / asammdf), never a Python loop over rows. Errors name the line
(CSV, counting the header as line 1), the row (Parquet) or the channel (MDF4), and the column.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
from numpy.typing import NDArray

from app.core.errors import BadInputError
from app.pipeline.vehicle import WHEELS

PARQUET_MAGIC = b"PAR1"
MDF_MAGIC = b"MDF     "


@dataclass(frozen=True)
class ParsedDrive:
    """Events per wheel: int64 counters (``kind == "counter"``) or float64 seconds."""

    file_format: str
    kind: str
    wheels: dict[str, NDArray[np.int64] | NDArray[np.float64]]


def detect_format(path: Path) -> str:
    with path.open("rb") as fh:
        head = fh.read(4096)
    if not head:
        raise BadInputError("file is empty")
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head.startswith(MDF_MAGIC):
        return "mdf4"
    try:
        # A multi-byte character cut at the end of the sample is fine; anything else is binary.
        (head if len(head) < 4096 else head[:-4]).decode("utf-8")
        is_text = b"\x00" not in head
    except UnicodeDecodeError:
        is_text = False
    if not is_text:
        raise BadInputError(
            "file is not CSV, Parquet or MDF4 (binary content with no known header)"
        )
    return "csv"


def parse_drive_file(path: Path, *, counter_bits: int, min_events: int) -> ParsedDrive:
    """Parse and validate an upload; raises `BadInputError` with a located message."""
    file_format = detect_format(path)
    rows: dict[str, np.ndarray] = {}
    if file_format == "mdf4":
        kind, wheels = "counter", _read_mdf(path)
    else:
        table = _read_csv(path) if file_format == "csv" else _read_parquet(path)
        kind, wheels, rows = _split_table(table, file_format)
    for wheel, values in wheels.items():
        if kind == "counter":
            _check_counter(values, wheel, counter_bits, rows.get(wheel), file_format)
        else:
            _check_times(values, wheel)
        if values.size < min_events:
            raise BadInputError(
                f"wheel {wheel} has {values.size} events; at least {min_events} are needed"
            )
    return ParsedDrive(file_format=file_format, kind=kind, wheels=wheels)


def _read_csv(path: Path) -> pa.Table:
    with path.open("rb") as fh:
        header = fh.readline().decode("utf-8", errors="replace").strip().lstrip("\ufeff")
    names = [c.strip().strip('"') for c in header.split(",")]  # headers may be quoted
    if not header:
        raise BadInputError("file is empty")
    value_column = _value_column(names, "CSV header")
    types = {
        "wheel": pa.string(),
        value_column: pa.int64() if value_column == "counter" else pa.float64(),
    }
    try:
        return pa_csv.read_csv(
            path,
            read_options=pa_csv.ReadOptions(use_threads=True, block_size=1 << 24),
            parse_options=pa_csv.ParseOptions(newlines_in_values=False),
            convert_options=pa_csv.ConvertOptions(
                column_types=types, include_columns=["wheel", value_column]
            ),
        )
    except pa.ArrowInvalid as exc:
        raise BadInputError(_locate_csv_error(path, names, value_column, str(exc))) from None


def _value_column(names: list[str], where: str) -> str:
    if "wheel" not in names:
        raise BadInputError(f"{where} needs a 'wheel' column; found {', '.join(names) or 'none'}")
    present = [c for c in ("counter", "time_s") if c in names]
    if len(present) != 1:
        raise BadInputError(
            f"{where} needs exactly one of 'counter' or 'time_s' besides 'wheel'; "
            f"found {', '.join(names)}"
        )
    return present[0]


def _locate_csv_error(path: Path, names: list[str], value_column: str, message: str) -> str:
    """Turn pyarrow's row-less message into one naming the first bad line and column."""
    n_fields = len(names)
    col_index = names.index(value_column)
    line_no = 1
    with path.open("rb") as fh:
        fh.readline()
        for raw in fh:  # only on the error path
            line_no += 1
            text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if not text:
                continue
            fields = text.split(",")
            if len(fields) != n_fields:
                return f"line {line_no}: expected {n_fields} fields, got {len(fields)}"
            value = fields[col_index].strip()
            try:
                number = float(value) if value_column == "time_s" else int(value)
            except ValueError:
                kind = "an integer" if value_column == "counter" else "a number"
                return f"line {line_no}, column {value_column}: {value!r} is not {kind}"
            if value_column == "time_s" and not np.isfinite(number):
                return f"line {line_no}, column time_s: {value!r} is not finite"
    return f"not a readable CSV file: {message}"


def _read_parquet(path: Path) -> pa.Table:
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise BadInputError(f"not a readable Parquet file: {exc}") from None
    value_column = _value_column(table.column_names, "Parquet schema")
    table = table.select(["wheel", value_column])
    wheel_type = table.schema.field("wheel").type
    if pa.types.is_dictionary(wheel_type):
        table = table.set_column(0, "wheel", pc.cast(table.column("wheel"), pa.string()))
    elif not (pa.types.is_string(wheel_type) or pa.types.is_large_string(wheel_type)):
        raise BadInputError(f"Parquet column wheel must be text, not {wheel_type}")
    value_type = table.schema.field(value_column).type
    if value_column == "counter" and not pa.types.is_integer(value_type):
        raise BadInputError(f"Parquet column counter must be an integer type, not {value_type}")
    if value_column == "time_s" and not (
        pa.types.is_floating(value_type) or pa.types.is_integer(value_type)
    ):
        raise BadInputError(f"Parquet column time_s must be numeric, not {value_type}")
    return table


def _split_table(
    table: pa.Table, file_format: str
) -> tuple[str, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per-wheel values, and for each the file's line (CSV) or row (Parquet) numbers."""
    if table.num_rows == 0:
        raise BadInputError("file has a header but no events")
    value_column = table.column_names[1]
    offset, where = (2, "line") if file_format == "csv" else (1, "row")  # CSV: header is line 1
    wheel = table.column("wheel")
    values = table.column(value_column)
    if wheel.null_count or values.null_count:
        col = "wheel" if wheel.null_count else value_column
        first = int(np.flatnonzero(pc.is_null(table.column(col)).to_numpy(zero_copy_only=False))[0])
        raise BadInputError(f"{where} {first + offset}, column {col}: empty value")
    wheel_codes = pc.index_in(pc.utf8_trim_whitespace(wheel), value_set=pa.array(WHEELS))
    codes = wheel_codes.to_numpy(zero_copy_only=False)
    if wheel_codes.null_count:
        first = int(np.flatnonzero(pc.is_null(wheel_codes).to_numpy(zero_copy_only=False))[0])
        bad = wheel[first].as_py()
        raise BadInputError(
            f"{where} {first + offset}, column wheel: unknown wheel {bad!r} "
            f"(expected one of {', '.join(WHEELS)})"
        )
    kind = "counter" if value_column == "counter" else "time_s"
    numbers = values.to_numpy()
    numbers = numbers.astype(np.int64 if kind == "counter" else np.float64, copy=False)
    # One stable partition by wheel keeps each wheel's rows in logging order.
    order = np.argsort(codes, kind="stable")
    counts = np.bincount(codes.astype(np.int64), minlength=len(WHEELS))
    bounds = np.concatenate(([0], np.cumsum(counts)))
    wheels: dict[str, np.ndarray] = {}
    rows: dict[str, np.ndarray] = {}
    for i, name in enumerate(WHEELS):
        if counts[i]:
            picked = order[bounds[i] : bounds[i + 1]]
            wheels[name] = numbers[picked]
            rows[name] = picked + offset
    return kind, wheels, rows


def _check_counter(
    values: np.ndarray, wheel: str, bits: int, rows: np.ndarray | None, file_format: str
) -> None:
    bad = np.flatnonzero((values < 0) | (values >= (1 << bits)))
    if bad.size:
        i = int(bad[0])
        if rows is None:
            place = f"channel {wheel}, sample {i}"
        else:
            place = f"{'line' if file_format == 'csv' else 'row'} {int(rows[i])}"
        raise BadInputError(
            f"{place}, column counter: {int(values[i])} is outside "
            f"[0, 2**{bits}) for this vehicle's {bits}-bit counter"
        )


def _check_times(values: np.ndarray, wheel: str) -> None:
    if not np.isfinite(values).all():
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        raise BadInputError(f"wheel {wheel}, event {i}: time_s is not finite")
    back = np.flatnonzero(np.diff(values) < 0)
    if back.size:
        raise BadInputError(f"wheel {wheel}, event {int(back[0]) + 1}: time_s goes back in time")


def _read_mdf(path: Path) -> dict[str, np.ndarray]:
    from asammdf import MDF  # heavy import, only for MDF uploads

    try:
        mdf = MDF(str(path))
    except Exception as exc:  # asammdf raises many types for damaged files
        raise BadInputError(f"not a readable MDF4 file: {exc}") from None
    try:
        names = [w for w in WHEELS if w in mdf.channels_db]
        if not names:
            found = sorted(n for n in mdf.channels_db if n not in ("time", "t"))
            raise BadInputError(
                "MDF4 file has no channel named FL, FR, RL or RR; found "
                + (", ".join(found[:10]) or "none")
            )
        out = {}
        for name in names:
            if len(mdf.channels_db[name]) > 1:
                raise BadInputError(
                    f"MDF4 file has {len(mdf.channels_db[name])} channels named {name}"
                )
            samples = np.asarray(mdf.get(name, raw=True).samples)
            if samples.dtype.kind not in "iu":
                raise BadInputError(
                    f"MDF4 channel {name} must hold integer counter values, not {samples.dtype}"
                )
            out[name] = samples.astype(np.int64)
        return out
    finally:
        mdf.close()


def to_npz(values: np.ndarray, *, counter_bits: int | None) -> bytes:
    """Raw events as .npz, counters in the narrowest unsigned type that holds them (uncompressed:
    counter values are close to random bits, so zlib gains little and costs seconds per hour)."""
    if counter_bits is not None:
        dtype = np.uint16 if counter_bits <= 16 else np.uint32 if counter_bits <= 32 else np.uint64
        values = values.astype(dtype)
    buffer = io.BytesIO()
    np.savez(buffer, events=values)
    return buffer.getvalue()


def from_npz(blob: bytes) -> np.ndarray:
    with np.load(io.BytesIO(blob)) as data:
        return np.asarray(data["events"])
