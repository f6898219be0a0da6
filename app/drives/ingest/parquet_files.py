"""Parquet drive logs, read by batches after a check of the footer against the limits."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from app.core.errors import BadInputError, TooLargeError
from app.drives.ingest.common import IngestLimits, without_paths
from app.drives.ingest.tables import Table, layout, renamed
from app.pipeline.vehicle import WHEELS

PARQUET_BATCH_ROWS = 1 << 20


BYTES_PER_ROW_IN_MEMORY = 16


def parquet_table(
    path: Path, limits: IngestLimits, channel_map: Mapping[str, str] | None = None
) -> Table:
    try:
        reader = pq.ParquetFile(path)
        if "wheel" in reader.schema_arrow.names:
            # The wheel labels as a dictionary, as the CSV parser gives them: a few distinct
            # strings and an index per row, never a string per row.
            reader.close()
            reader = pq.ParquetFile(path, read_dictionary=["wheel"])
        meta = reader.metadata
    except (pa.ArrowInvalid, OSError) as exc:
        raise BadInputError(f"not a readable Parquet file: {without_paths(exc, path)}") from None
    value_column, wide = layout(reader.schema_arrow.names, "Parquet schema", channel_map)
    # Checked from the footer, before a byte of data is decompressed: Parquet compresses
    # repetitive columns hundreds of times over (a 360 KB file can hold 50 M events).
    # Pages' own uncompressed size understates it (dictionary and run-length encodings stay
    # packed there); in memory each row is an 8-byte number and a short string (~8 bytes).
    columns = set(wide.values()) if wide else {"wheel", value_column}
    pages = sum(
        meta.row_group(g).column(c).total_uncompressed_size
        for g in range(meta.num_row_groups)
        for c in range(meta.num_columns)
        if meta.row_group(g).column(c).path_in_schema in columns
    )
    unpacked = max(pages, meta.num_rows * BYTES_PER_ROW_IN_MEMORY)
    if unpacked > limits.max_decompressed_bytes:
        raise TooLargeError(
            f"Parquet file unpacks to {unpacked / 2**20:,.0f} MB, more than the limit of "
            f"{limits.max_decompressed_bytes / 2**20:,.0f} MB (TPMS_MAX_DECOMPRESSED_MB)"
        )
    if meta.num_rows > len(WHEELS) * limits.max_events_per_wheel:
        raise TooLargeError(
            f"Parquet file has {meta.num_rows:,} rows, more than {len(WHEELS)} wheels x "
            f"{limits.max_events_per_wheel:,} tooth events (TPMS_MAX_EVENTS_PER_WHEEL)"
        )
    if wide:
        for column in wide.values():
            column_type = reader.schema_arrow.field(column).type
            if not pa.types.is_integer(column_type):
                raise BadInputError(
                    f"Parquet column {column} must be an integer counter type, not {column_type}"
                )
        selected = list(wide.values())
    else:
        _check_long_parquet(reader.schema_arrow, value_column)
        selected = ["wheel", value_column]

    def batches() -> Iterator[pa.RecordBatch]:
        try:
            for batch in reader.iter_batches(batch_size=PARQUET_BATCH_ROWS, columns=selected):
                yield renamed(batch, wide)
        except (pa.ArrowInvalid, OSError) as exc:
            message = without_paths(exc, path)
            raise BadInputError(f"not a readable Parquet file: {message}") from None

    return Table(batches(), value_column, wide)


def _check_long_parquet(schema: pa.Schema, value_column: str) -> None:
    wheel_type = schema.field("wheel").type
    text_type = wheel_type.value_type if pa.types.is_dictionary(wheel_type) else wheel_type
    if not (pa.types.is_string(text_type) or pa.types.is_large_string(text_type)):
        raise BadInputError(f"Parquet column wheel must be text, not {wheel_type}")
    value_type = schema.field(value_column).type
    if value_column == "counter" and not pa.types.is_integer(value_type):
        raise BadInputError(f"Parquet column counter must be an integer type, not {value_type}")
    if value_column == "time_s" and not (
        pa.types.is_floating(value_type) or pa.types.is_integer(value_type)
    ):
        raise BadInputError(f"Parquet column time_s must be numeric, not {value_type}")
