"""CSV drive logs, read by blocks (also while still arriving); errors name the line."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from app.core.errors import BadInputError
from app.drives.ingest.common import Arriving, IngestLimits
from app.drives.ingest.detect import open_content
from app.drives.ingest.tables import Table, layout, renamed

CSV_BLOCK_BYTES = 1 << 24


def csv_table(
    path: Path,
    arriving: Arriving | None = None,
    file_format: str = "csv",
    limits: IngestLimits | None = None,
    channel_map: Mapping[str, str] | None = None,
) -> Table:
    def opened() -> BinaryIO:
        return open_content(path, arriving, file_format, limits or IngestLimits())

    with opened() as fh:
        # The header's own length is bounded, so a 10 MB "header" is not read whole.
        header = fh.readline(64 * 1024).decode("utf-8", errors="replace").strip().lstrip("\ufeff")
    names = [c.strip().strip('"') for c in header.split(",")]  # headers may be quoted
    if not header:
        raise BadInputError("file is empty")
    value_column, wide = layout(names, "CSV header", channel_map)
    if wide:
        # Counters with empty cells where a wheel had no event in that row.
        types: dict[str, pa.DataType] = {column: pa.int64() for column in wide.values()}
    else:
        types = {
            # A dictionary column: the parser keeps each distinct wheel name once, so telling
            # the wheels apart costs a lookup of four names, not a string operation per row.
            "wheel": pa.dictionary(pa.int32(), pa.string()),
            value_column: pa.int64() if value_column == "counter" else pa.float64(),
        }
    columns = list(types)

    def batches() -> Iterator[pa.RecordBatch]:
        try:
            with opened() as source:
                reader = pa_csv.open_csv(
                    source,
                    read_options=pa_csv.ReadOptions(use_threads=True, block_size=CSV_BLOCK_BYTES),
                    parse_options=pa_csv.ParseOptions(newlines_in_values=False),
                    convert_options=pa_csv.ConvertOptions(
                        column_types=types, include_columns=columns
                    ),
                )
                for batch in reader:
                    yield renamed(batch.select(columns), wide)
        except pa.ArrowInvalid as exc:
            if arriving is not None:
                arriving.wait_complete()  # the bad line may not have arrived yet
            checked = (
                dict.fromkeys(wide.values(), "counter") if wide else {value_column: value_column}
            )
            message = _locate_csv_error(opened, names, checked, bool(wide), str(exc))
            raise BadInputError(message) from None

    return Table(batches(), value_column, wide)


def _locate_csv_error(
    opened: Callable[[], BinaryIO],
    names: list[str],
    checked: dict[str, str],
    empty_ok: bool,
    message: str,
) -> str:
    """Turn pyarrow's row-less message into one naming the first bad line and column.
    `checked`: column -> what it holds (counter or time_s); `empty_ok`: a wide file's cells
    are empty where a wheel had no event."""
    n_fields = len(names)
    line_no = 1
    with opened() as fh:
        fh.readline()
        for raw in fh:  # only on the error path
            line_no += 1
            text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if not text:
                continue
            fields = text.split(",")
            if len(fields) != n_fields:
                return f"line {line_no}: expected {n_fields} fields, got {len(fields)}"
            for column, kind in checked.items():
                value = fields[names.index(column)].strip()[:40]
                if not value and empty_ok:
                    continue
                try:
                    number = float(value) if kind == "time_s" else int(value)
                except ValueError:
                    wanted = "an integer" if kind == "counter" else "a number"
                    return f"line {line_no}, column {column}: {value!r} is not {wanted}"
                if kind == "time_s" and not np.isfinite(number):
                    return f"line {line_no}, column {column}: {value!r} is not finite"
    return f"not a readable CSV file: {message}"
