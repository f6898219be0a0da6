"""Parsers for uploaded drive logs: CSV (also gzip-, bzip2- or zstd-compressed), Parquet and
ASAM MDF (3.x and 4.x), into per-wheel event arrays.

Accepted content, whatever the container:

* columns ``wheel`` and ``counter`` (raw ABS counter per tooth event, ``0 <= c < 2**bits``), or
  ``wheel`` and ``time_s`` (tooth-event time in seconds);
* ``wheel`` one of FL, FR, RL, RR; rows in logging order, wheels interleaved, each wheel's rows
  in time order; 1-4 wheels.
* MDF: one channel per wheel (named FL/FR/RL/RR, or as the vehicle's `channel_map` says)
  holding counter values, or, where the counter is absent, tooth events whose times are their
  group's master (the ECU's clock); a channel group per wheel as loggers write event data, or
  all in one; data blocks plain or compressed. Each channel is read on its own; nothing is
  resampled.

Parsing is columnar (pyarrow / asammdf), never a Python loop over rows, and streamed: CSV by
blocks and Parquet by batches, each split into its wheels and checked as it arrives, so memory
stays near the size of the events themselves (about 2x a CSV file) and a limit is refused as
soon as it is passed, before anything larger is allocated. Errors name the line (CSV, counting
the header as line 1), the row (Parquet) or the channel (MDF), and the column.

A CSV can be parsed while it is still arriving (`Arriving`: an upload being received), so the
parse overlaps the transfer; Parquet (its footer comes last) and MDF wait for the whole file.
A compressed CSV (recognised by its magic bytes, not its name) is decompressed as a stream
while it is parsed, and refused once it has unpacked to more than `max_decompressed_mb`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from app.core.errors import BadInputError
from app.drives.ingest.common import (
    Arriving,
    FileNote,
    IngestLimits,
    ParsedDrive,
    check_counter_range,
    check_duration,
    check_times,
)
from app.drives.ingest.csv_files import csv_table
from app.drives.ingest.detect import CODEC_OF_FORMAT, MDF_MAGIC, detect_format, mdf_version
from app.drives.ingest.encoding import decode_events, encode_events, from_npz, to_npz
from app.drives.ingest.mdf_files import read_mdf
from app.drives.ingest.parquet_files import parquet_table
from app.drives.ingest.tables import split_batches, split_wide
from app.pipeline.vehicle import WHEELS

__all__ = [
    "MDF_MAGIC",
    "WHEELS",
    "Arriving",
    "FileNote",
    "IngestLimits",
    "ParsedDrive",
    "decode_events",
    "detect_format",
    "encode_events",
    "from_npz",
    "mdf_version",
    "parse_drive_file",
    "to_npz",
]


def parse_drive_file(
    path: Path,
    *,
    counter_bits: int,
    min_events: int,
    clock_period_s: float | None = None,
    limits: IngestLimits | None = None,
    arriving: Arriving | None = None,
    channel_map: Mapping[str, str] | None = None,
) -> ParsedDrive:
    """Parse and validate an upload; raises `BadInputError` with a located message, or
    `TooLargeError` naming the limit that was passed. `clock_period_s` (counter files) lets the
    drive's duration be checked. With `arriving`, `path` is still being written: a CSV is read
    as it arrives, the other formats once it is complete. `channel_map` says which MDF
    channel is which wheel (`app.vehicles.channels`; default: channels named FL, FR, RL, RR)."""
    limits = limits or IngestLimits()
    file_format = detect_format(path, arriving, limits)
    is_csv = file_format == "csv" or file_format in CODEC_OF_FORMAT
    if arriving is not None and not is_csv:
        arriving.wait_complete()
    notes: tuple[FileNote, ...] = ()
    if file_format in ("mdf3", "mdf4"):
        kind, wheels, notes = read_mdf(path, limits, channel_map)
        for wheel, values in wheels.items():
            if kind == "counter":
                check_counter_range(values, counter_bits, f"channel {wheel}, sample", 0, "counter")
    else:
        table = (
            csv_table(path, arriving, file_format, limits, channel_map)
            if is_csv
            else parquet_table(path, limits, channel_map)
        )
        if table.wide:
            kind, wheels = "counter", split_wide(table, is_csv, counter_bits, limits)
        else:
            kind, wheels = split_batches(table, is_csv, counter_bits, limits, channel_map)
    for wheel, values in wheels.items():
        if kind == "time_s":
            check_times(values, wheel)
        if values.size < min_events:
            raise BadInputError(
                f"wheel {wheel} has {values.size} events; at least {min_events} are needed"
            )
        check_duration(values, wheel, kind, counter_bits, clock_period_s, limits)
    return ParsedDrive(file_format=file_format, kind=kind, wheels=wheels, notes=notes)
