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

import io
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
from numpy.typing import NDArray

from app.core.errors import BadInputError, TooLargeError
from app.pipeline.vehicle import WHEELS
from app.vehicles import channels

PARQUET_MAGIC = b"PAR1"
MDF_MAGIC = b"MDF     "
ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first entry, or an empty zip
# An MDF 4 file its logger did not finalise (power lost mid-drive); asammdf reads and finalises it.
UNFINISHED_MDF_MAGIC = b"UnFinMF "
# Compressed CSV: the codec pyarrow decompresses it with, and the format name a drive records.
COMPRESSED_CSV = {
    b"\x1f\x8b": ("gzip", "csv.gz"),
    b"BZh": ("bz2", "csv.bz2"),
    b"\x28\xb5\x2f\xfd": ("zstd", "csv.zst"),
}
CODEC_OF_FORMAT = {fmt: codec for codec, fmt in COMPRESSED_CSV.values()}
CSV_BLOCK_BYTES = 1 << 24
PARQUET_BATCH_ROWS = 1 << 20
BYTES_PER_ROW_IN_MEMORY = 16


@dataclass(frozen=True)
class IngestLimits:
    """What one upload may hold (settings `max_events_per_wheel`, `max_drive_duration_s`,
    `max_decompressed_mb`). Refusals name the limit and its setting."""

    max_events_per_wheel: int = 6_000_000
    max_duration_s: float = 12 * 3600.0
    max_decompressed_bytes: int = 4 << 30


def _too_many_events(wheel: str, at_least: int, limits: IngestLimits) -> TooLargeError:
    return TooLargeError(
        f"wheel {wheel} has more than {limits.max_events_per_wheel:,} tooth events"
        f" ({at_least:,} so far); that is the limit per wheel (TPMS_MAX_EVENTS_PER_WHEEL)"
    )


class Arriving(Protocol):
    """A file that is still being written (`app.drives.storage.GrowingFile`)."""

    def open(self) -> BinaryIO:
        """A reader from the start whose reads wait for the bytes to arrive."""

    def wait_complete(self) -> None:
        """Block until the whole file is there (raises if the upload broke off)."""


@dataclass(frozen=True)
class ParsedDrive:
    """Events per wheel: int64 counters (``kind == "counter"``) or float64 seconds."""

    file_format: str
    kind: str
    wheels: dict[str, NDArray[np.int64] | NDArray[np.float64]]


class _Decompressed(io.RawIOBase):
    """A compressed file read as its content, refusing to unpack beyond `limit_bytes` (a small
    file can unpack to terabytes)."""

    def __init__(self, raw: BinaryIO, codec: str, limit_bytes: int) -> None:
        self._raw = raw
        self._stream = pa.CompressedInputStream(raw, codec)
        self._codec = codec
        self._limit = limit_bytes
        self._count = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        try:
            data = self._stream.read(len(buffer))
        except (OSError, pa.ArrowException) as exc:
            raise BadInputError(f"not a readable {self._codec} file: {exc}") from None
        self._count += len(data)
        if self._count > self._limit:
            raise TooLargeError(
                f"the compressed file unpacks to more than the limit of "
                f"{self._limit / 2**20:,.0f} MB (TPMS_MAX_DECOMPRESSED_MB)"
            )
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        if not self.closed:
            self._stream.close()
            self._raw.close()
        super().close()


def _open_content(
    path: Path, arriving: Arriving | None, file_format: str, limits: IngestLimits
) -> BinaryIO:
    """The file's content from the start: its bytes, or a compressed CSV's decompressed text."""
    raw = path.open("rb") if arriving is None else arriving.open()
    codec = CODEC_OF_FORMAT.get(file_format)
    if codec is None:
        return raw
    return io.BufferedReader(_Decompressed(raw, codec, limits.max_decompressed_bytes))


def detect_format(
    path: Path, arriving: Arriving | None = None, limits: IngestLimits | None = None
) -> str:
    with path.open("rb") if arriving is None else arriving.open() as fh:
        head = fh.read(4096)
    if not head:
        raise BadInputError("file is empty")
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head.startswith(MDF_MAGIC):
        return mdf_version(head)
    if head.startswith(UNFINISHED_MDF_MAGIC):
        return "mdf4"
    if head.startswith(ZIP_MAGIC):
        # One upload is one drive; a campaign's zip is unpacked by its client, entry by entry.
        raise BadInputError(
            "file is a zip archive: a drive is one file; the vehicle page and "
            "`python -m app upload` send a zip's files as a drive each"
        )
    for magic, (_, file_format) in COMPRESSED_CSV.items():
        if head.startswith(magic):
            _check_compressed_csv(path, arriving, file_format, limits or IngestLimits())
            return file_format
    if not _is_text(head):
        raise BadInputError("file is not CSV, Parquet or MDF (binary content with no known header)")
    return "csv"


def _is_text(head: bytes) -> bool:
    """UTF-8 without NUL; a multi-byte character cut at the end of a 4096-byte sample is fine."""
    try:
        (head if len(head) < 4096 else head[:-4]).decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in head


def _check_compressed_csv(
    path: Path, arriving: Arriving | None, file_format: str, limits: IngestLimits
) -> None:
    """A compressed file must hold text: Parquet and MDF compress inside themselves."""
    with _open_content(path, arriving, file_format, limits) as fh:
        head = fh.read(4096)
    if head.startswith((PARQUET_MAGIC, MDF_MAGIC, UNFINISHED_MDF_MAGIC)):
        inner = "Parquet" if head.startswith(PARQUET_MAGIC) else "MDF"
        raise BadInputError(
            f"file is a compressed {inner} file: upload the {inner} file itself (it compresses "
            "its data inside); only CSV is accepted compressed"
        )
    if not head:
        raise BadInputError("file is empty once decompressed")
    if not _is_text(head):
        raise BadInputError("file is compressed but holds no CSV (binary content)")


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
    if file_format in ("mdf3", "mdf4"):
        kind, wheels = _read_mdf(path, limits, channel_map)
        for wheel, values in wheels.items():
            if kind == "counter":
                _check_counter_range(values, counter_bits, f"channel {wheel}, sample", 0, "counter")
    else:
        table = (
            _csv_table(path, arriving, file_format, limits, channel_map)
            if is_csv
            else _parquet_table(path, limits, channel_map)
        )
        if table.wide:
            kind, wheels = "counter", _split_wide(table, is_csv, counter_bits, limits)
        else:
            kind, wheels = _split_batches(table, is_csv, counter_bits, limits, channel_map)
    for wheel, values in wheels.items():
        if kind == "time_s":
            _check_times(values, wheel)
        if values.size < min_events:
            raise BadInputError(
                f"wheel {wheel} has {values.size} events; at least {min_events} are needed"
            )
        _check_duration(values, wheel, kind, counter_bits, clock_period_s, limits)
    return ParsedDrive(file_format=file_format, kind=kind, wheels=wheels)


def _check_duration(
    values: np.ndarray,
    wheel: str,
    kind: str,
    counter_bits: int,
    clock_period_s: float | None,
    limits: IngestLimits,
) -> None:
    """The time the events span: a few events hours apart (a wrong clock period, a hostile
    file) would make the uniform grid, which is sized by time, enormous."""
    if kind == "time_s":
        span_s = float(values[-1] - values[0])
    elif clock_period_s is None:
        return
    else:
        # Each step is the counter difference modulo the wrap (what the pipeline unwraps to).
        span_s = float(np.sum(np.diff(values) % (1 << counter_bits), dtype=np.float64))
        span_s *= clock_period_s
    if span_s > limits.max_duration_s:
        raise BadInputError(
            f"wheel {wheel} spans {span_s / 3600:,.1f} h, longer than the limit of "
            f"{limits.max_duration_s / 3600:g} h per drive (TPMS_MAX_DRIVE_DURATION_S)"
            + ("; is the vehicle's clock period right?" if kind == "counter" else "")
        )


@dataclass
class _Table:
    """A CSV's or Parquet file's events as batches. Long: columns ``wheel`` and the value
    column (`value_column`, counter or time_s). Wide (`wide`: wheel -> the file's column): a
    counter column per wheel, as a logger's export writes one, renamed to the wheels."""

    batches: Iterator[pa.RecordBatch]
    value_column: str
    wide: dict[str, str]


def _csv_table(
    path: Path,
    arriving: Arriving | None = None,
    file_format: str = "csv",
    limits: IngestLimits | None = None,
    channel_map: Mapping[str, str] | None = None,
) -> _Table:
    def opened() -> BinaryIO:
        return _open_content(path, arriving, file_format, limits or IngestLimits())

    with opened() as fh:
        # The header's own length is bounded, so a 10 MB "header" is not read whole.
        header = fh.readline(64 * 1024).decode("utf-8", errors="replace").strip().lstrip("\ufeff")
    names = [c.strip().strip('"') for c in header.split(",")]  # headers may be quoted
    if not header:
        raise BadInputError("file is empty")
    value_column, wide = _layout(names, "CSV header", channel_map)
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
                    yield _renamed(batch.select(columns), wide)
        except pa.ArrowInvalid as exc:
            if arriving is not None:
                arriving.wait_complete()  # the bad line may not have arrived yet
            checked = (
                dict.fromkeys(wide.values(), "counter") if wide else {value_column: value_column}
            )
            message = _locate_csv_error(opened, names, checked, bool(wide), str(exc))
            raise BadInputError(message) from None

    return _Table(batches(), value_column, wide)


def _renamed(batch: pa.RecordBatch, wide: dict[str, str]) -> pa.RecordBatch:
    if not wide:
        return batch
    return pa.RecordBatch.from_arrays(batch.columns, names=list(wide))


def _layout(
    names: list[str], where: str, channel_map: Mapping[str, str] | None
) -> tuple[str, dict[str, str]]:
    """Long (``wheel`` and ``counter`` or ``time_s``: the value column, no wide map) or wide
    (no ``wheel`` column, and columns the channel map names: "counter" and wheel -> column)."""
    if "wheel" in names:
        return _value_column(names, where), {}
    mapping = channel_map or channels.DEFAULT_CHANNEL_MAP
    if not any(channels.matches(pattern, names) for pattern in mapping.values()):
        shown = ", ".join(f"{w}: {p!r}" for w, p in mapping.items())
        message = (
            f"{where} needs a 'wheel' column beside 'counter' or 'time_s', or a counter column "
            f"per wheel named as the vehicle's channel_map says ({shown}); found "
            f"{_quote_names(names)}"
        )
        likely = channels.likely_channels(names)
        if likely:
            guess = ", ".join(f'"{w}": "{n}"' for w, n in likely.items())
            message += f". Likely wheels: set the vehicle's channel_map to {{{guess}}}"
        raise BadInputError(message)
    return "counter", channels.resolve(names, channel_map, what=where)


def _value_column(names: list[str], where: str) -> str:
    if "wheel" not in names:
        raise BadInputError(f"{where} needs a 'wheel' column; found {_quote_names(names)}")
    present = [c for c in ("counter", "time_s") if c in names]
    if len(present) != 1:
        raise BadInputError(
            f"{where} needs exactly one of 'counter' or 'time_s' besides 'wheel'; "
            f"found {_quote_names(names)}"
        )
    return present[0]


def _quote_names(names: list[str], max_names: int = 10, max_chars: int = 40) -> str:
    """Column names for a message, shortened: a file's header is not echoed back whole."""
    shown = [n if len(n) <= max_chars else n[:max_chars] + "..." for n in names[:max_names]]
    more = f" and {len(names) - max_names} more" if len(names) > max_names else ""
    return (", ".join(shown) or "none") + more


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


def _parquet_table(
    path: Path, limits: IngestLimits, channel_map: Mapping[str, str] | None = None
) -> _Table:
    try:
        reader = pq.ParquetFile(path)
        if "wheel" in reader.schema_arrow.names:
            # The wheel labels as a dictionary, as the CSV parser gives them: a few distinct
            # strings and an index per row, never a string per row.
            reader.close()
            reader = pq.ParquetFile(path, read_dictionary=["wheel"])
        meta = reader.metadata
    except (pa.ArrowInvalid, OSError) as exc:
        raise BadInputError(f"not a readable Parquet file: {_without_paths(exc, path)}") from None
    value_column, wide = _layout(reader.schema_arrow.names, "Parquet schema", channel_map)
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
                yield _renamed(batch, wide)
        except (pa.ArrowInvalid, OSError) as exc:
            message = _without_paths(exc, path)
            raise BadInputError(f"not a readable Parquet file: {message}") from None

    return _Table(batches(), value_column, wide)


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


def _without_paths(exc: Exception, path: Path) -> str:
    """A library's message without the server's file names (temp paths are nobody's business)."""
    message = str(exc).replace(str(path), "the file").replace(str(path.parent), "")
    return message[:300]


# pyarrow imports pandas (asammdf's dependency) the first time it builds an array from a Python
# list or converts one to numpy: done once here, at import, so that the first upload after every
# start does not pay 0.3 s for it (tests/service/test_upload_stream.py).
pa.array(list(WHEELS), type=pa.string()).to_numpy(zero_copy_only=False)


class _Labels:
    """Which wheel each distinct label of a ``wheel`` column is: the one whose channel_map
    entry names it (``WhlCntr_FL`` by name or ``.*_FL$``), else a label that is a wheel's own
    name. Learnt as the labels appear, batch by batch, and held to one label per wheel."""

    def __init__(self, channel_map: Mapping[str, str] | None) -> None:
        self._map = {w: p for w, p in (channel_map or {}).items() if p != w}
        self._code: dict[str, int] = {}
        self._label_of: dict[int, str] = {}

    def codes(self, labels: list[str]) -> np.ndarray:
        """Each label's index into `WHEELS` (int8), -1 for an unknown one."""
        for label in labels:
            if label not in self._code:
                self._code[label] = code = self._learn(label)
                if code >= 0:
                    if code in self._label_of:
                        raise BadInputError(
                            f"column wheel: labels {self._label_of[code]!r} and {label!r} are "
                            f"both wheel {WHEELS[code]}"
                        )
                    self._label_of[code] = label
        return np.array([self._code[label] for label in labels], dtype=np.int8)

    def _learn(self, label: str) -> int:
        named = [w for w, pattern in self._map.items() if channels.matches(pattern, [label])]
        if len(named) > 1:
            raise BadInputError(
                f"column wheel: label {label[:40]!r} matches the channel_map of "
                f"{' and '.join(named)}; it must name one wheel"
            )
        if named:
            return WHEELS.index(named[0])
        return WHEELS.index(label) if label in WHEELS else -1

    def unknown(self, label: str, labels: list[str]) -> str:
        """Why `label` is refused, with the map the column's wheel-like `labels` suggest."""
        shown = label if len(label) <= 20 else label[:20] + "..."
        expected = ", ".join(WHEELS)
        if self._map:
            named = ", ".join(f"{w}: {p!r}" for w, p in self._map.items())
            expected += f" or a label the channel_map names ({named})"
        message = f"unknown wheel {shown!r} (expected one of {expected})"
        likely = channels.likely_channels(labels)
        if label in likely.values():
            guess = ", ".join(f'"{w}": "{n}"' for w, n in likely.items())
            message += f"; set the vehicle's channel_map to {{{guess}}}"
        return message


def _wheel_codes(wheel: pa.Array, labels: _Labels) -> tuple[np.ndarray, int | None, list[str]]:
    """Each row's index into `WHEELS` (int8), the first row whose wheel is unknown, and the
    batch's distinct labels."""
    encoded = wheel if pa.types.is_dictionary(wheel.type) else pc.dictionary_encode(wheel)
    names = pc.utf8_trim_whitespace(encoded.dictionary).to_pylist()
    lookup = labels.codes(names)  # a few distinct labels, however many rows
    codes = lookup[encoded.indices.to_numpy(zero_copy_only=False)]
    unknown = np.flatnonzero(codes < 0)
    return codes, (int(unknown[0]) if unknown.size else None), names


def _split_batches(
    table: _Table,
    is_csv: bool,
    counter_bits: int,
    limits: IngestLimits,
    channel_map: Mapping[str, str] | None = None,
) -> tuple[str, dict[str, np.ndarray]]:
    """Per-wheel values of a long table, in each wheel's logging order, checked batch by batch:
    errors name the file's line (CSV, plain or compressed) or row (Parquet), and a wheel over
    the event limit stops the reading."""
    offset, where = (2, "line") if is_csv else (1, "row")  # CSV: header is line 1
    labels = _Labels(channel_map)
    chunks: dict[str, list[np.ndarray]] = {name: [] for name in WHEELS}
    counts = np.zeros(len(WHEELS), dtype=np.int64)
    first_row = 0
    kind = "counter" if table.value_column == "counter" else "time_s"
    for batch in table.batches:
        value_column = table.value_column
        wheel, values = batch.column(0), batch.column(1)
        if wheel.null_count or values.null_count:
            col, column = ("wheel", wheel) if wheel.null_count else (value_column, values)
            first = int(np.flatnonzero(pc.is_null(column).to_numpy(zero_copy_only=False))[0])
            raise BadInputError(f"{where} {first_row + first + offset}, column {col}: empty value")
        codes, unknown, names = _wheel_codes(wheel, labels)
        if unknown is not None:
            bad = str(wheel[unknown].as_py()).strip()
            why = labels.unknown(bad, names)
            raise BadInputError(f"{where} {first_row + unknown + offset}, column wheel: {why}")
        numbers = values.to_numpy(zero_copy_only=False)
        numbers = numbers.astype(np.int64 if kind == "counter" else np.float64, copy=False)
        if kind == "counter":
            _check_counter_range(numbers, counter_bits, where, first_row + offset, "counter")
        counts += np.bincount(codes, minlength=len(WHEELS))
        over = np.flatnonzero(counts > limits.max_events_per_wheel)
        if over.size:
            raise _too_many_events(WHEELS[int(over[0])], int(counts[over[0]]), limits)
        for i, name in enumerate(WHEELS):
            picked = numbers[codes == i]
            if picked.size:
                chunks[name].append(picked)
        first_row += batch.num_rows
    if first_row == 0:
        raise BadInputError("file has a header but no events")
    return kind, _joined(chunks)


def _check_counter_range(
    numbers: np.ndarray, counter_bits: int, where: str, first: int, column: str
) -> None:
    """Refuse a counter outside the vehicle's range, naming ``{where} {first + i}`` (a line,
    a row, an MDF channel's sample) and the column."""
    outside = np.flatnonzero((numbers < 0) | (numbers >= (1 << counter_bits)))
    if outside.size:
        i = int(outside[0])
        raise BadInputError(
            f"{where} {first + i}, column {column}: {int(numbers[i])} is outside "
            f"[0, 2**{counter_bits}) for this vehicle's {counter_bits}-bit counter"
        )


def _joined(chunks: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    wheels = {}
    for name in WHEELS:
        if chunks[name]:
            parts = chunks.pop(name)
            wheels[name] = parts[0] if len(parts) == 1 else np.concatenate(parts)
            del parts
    return wheels


def _split_wide(
    table: _Table, is_csv: bool, counter_bits: int, limits: IngestLimits
) -> dict[str, np.ndarray]:
    """Per-wheel counters of a wide table (a column per wheel). An empty cell is no event; a
    value repeating the wheel's previous one is none either: an export onto one time base
    (asammdf's "single time base", a logger's shared record) holds the last value of the
    wheels that did not fire."""
    offset, where = (2, "line") if is_csv else (1, "row")
    chunks: dict[str, list[np.ndarray]] = {name: [] for name in WHEELS}
    counts = dict.fromkeys(table.wide, 0)
    previous: dict[str, int | None] = dict.fromkeys(table.wide, None)
    first_row = 0
    for batch in table.batches:
        for wheel, column in zip(table.wide, batch.columns, strict=True):
            valid = pc.is_valid(column).to_numpy(zero_copy_only=False)
            numbers = column.fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
            _check_counter_range(
                numbers, counter_bits, where, first_row + offset, table.wide[wheel]
            )
            values = numbers[valid]
            if values.size:
                values, previous[wheel] = _without_held(values, previous[wheel]), int(values[-1])
            counts[wheel] += values.size
            if counts[wheel] > limits.max_events_per_wheel:
                raise _too_many_events(wheel, counts[wheel], limits)
            if values.size:
                chunks[wheel].append(values)
        first_row += batch.num_rows
    if first_row == 0:
        raise BadInputError("file has a header but no events")
    wheels = _joined(chunks)
    if not wheels:
        raise BadInputError(
            "every counter cell is empty: " + ", ".join(table.wide.values()) + " hold no events"
        )
    return wheels


def _without_held(values: np.ndarray, before: int | None = None) -> np.ndarray:
    """`values` without those repeating the one before (the last of the previous batch:
    `before`): in a record shared by several wheels, a held counter is no new tooth event."""
    fresh = np.empty(values.size, dtype=bool)
    if values.size:
        fresh[0] = before is None or values[0] != before
        np.not_equal(values[1:], values[:-1], out=fresh[1:])
    return values[fresh]


def _check_times(values: np.ndarray, wheel: str) -> None:
    if not np.isfinite(values).all():
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        raise BadInputError(f"wheel {wheel}, event {i}: time_s is not finite")
    back = np.flatnonzero(np.diff(values) < 0)
    if back.size:
        raise BadInputError(f"wheel {wheel}, event {int(back[0]) + 1}: time_s goes back in time")


def mdf_version(head: bytes) -> str:
    """The format an MDF file records: ``mdf3`` or ``mdf4``, from its ID block's version."""
    return "mdf3" if head[8:9] in (b"2", b"3") else "mdf4"


def _read_mdf(
    path: Path, limits: IngestLimits, channel_map: Mapping[str, str] | None = None
) -> tuple[str, dict[str, np.ndarray]]:
    from asammdf import MDF  # heavy import, only for MDF uploads

    # The file is ours to open and close: asammdf leaves its own handle open when a damaged
    # file fails half-way through its constructor.
    with path.open("rb") as fh:
        failure = None
        try:
            mdf = MDF(fh)
        except Exception as exc:  # asammdf raises many types for damaged files
            failure = _without_paths(exc, path)
        # Raised outside the handler: the failed object (and the frames holding it) must not
        # live on in the new error's context.
        if failure is not None:
            raise BadInputError(f"not a readable MDF file: {failure}")
        try:
            return _mdf_channels(mdf, limits, channel_map)
        except (BadInputError, TooLargeError):
            raise
        except Exception as exc:  # a damaged block found while reading the samples
            failure = _without_paths(exc, path)
        finally:
            mdf.close()
        raise BadInputError(f"not a readable MDF file: {failure}")


def _mdf_channels(
    mdf, limits: IngestLimits, channel_map: Mapping[str, str] | None
) -> tuple[str, dict[str, np.ndarray]]:
    """Each mapped wheel's events, MDF 3.x or 4.x, from one channel group per wheel or one for
    all. A channel of integers is the wheel's counter. Where the counter is absent, the times
    of the tooth events are the group's time master (the ECU's clock, in seconds): when the map
    names the master itself, or names a channel of non-integer values (an event marker or a
    physical value) whose master is time. Invalid samples (MDF4's invalidation bits: a wheel
    that did not fire in a record of a shared group) are left out by asammdf."""
    what = f"MDF {mdf.version} file"
    resolved = channels.resolve(list(mdf.channels_db), channel_map, what=what)
    kinds: dict[str, str] = {}
    wheels_in_group: dict[int, list[str]] = {}
    out = {}
    for wheel, name in resolved.items():
        about = name if name == wheel else f"{name} ({wheel})"
        if len(mdf.channels_db[name]) > 1:
            raise BadInputError(f"{what} has {len(mdf.channels_db[name])} channels named {name}")
        group_index, channel_index = mdf.channels_db[name][0]
        wheels_in_group.setdefault(group_index, []).append(wheel)
        group = mdf.groups[group_index].channel_group
        if group.cycles_nr > limits.max_events_per_wheel:
            raise _too_many_events(wheel, int(group.cycles_nr), limits)
        record_bytes = group.samples_byte_nr + getattr(group, "invalidation_bytes_nr", 0)
        unpacked = group.cycles_nr * record_bytes
        if unpacked > limits.max_decompressed_bytes:
            raise TooLargeError(
                f"MDF channel {about} unpacks to {unpacked / 2**20:,.0f} MB, more than the "
                f"limit of {limits.max_decompressed_bytes / 2**20:,.0f} MB "
                "(TPMS_MAX_DECOMPRESSED_MB)"
            )
        master_index = mdf.masters_db.get(group_index)
        if channel_index == master_index:
            kinds[wheel], values = "time_s", _mdf_master_times(mdf, group_index, about)
        else:
            signal = mdf.get(name, group=group_index, index=channel_index, raw=True)
            samples = np.asarray(signal.samples)
            if samples.dtype.kind in "iu":
                kinds[wheel], values = "counter", samples.astype(np.int64)
            elif samples.dtype.kind in "fb" and master_index is not None:
                _mdf_master_times(mdf, group_index, about)  # a time master, not an angle
                kinds[wheel] = "time_s"
                values = np.asarray(signal.timestamps, dtype=np.float64)
            else:
                raise BadInputError(
                    f"MDF channel {about} must hold integer counter values, not {samples.dtype}"
                    ", or have a time master"
                )
        if values.size > limits.max_events_per_wheel:  # an unfinalised file's counts lag
            raise _too_many_events(wheel, int(values.size), limits)
        out[wheel] = values
    if len(set(kinds.values())) > 1:
        counted = ", ".join(w for w, k in kinds.items() if k == "counter")
        timed = ", ".join(w for w, k in kinds.items() if k == "time_s")
        raise BadInputError(
            f"{what}: wheels {counted} have counters but {timed} only event times; a drive's "
            "wheels must all be one or the other"
        )
    for wheels in wheels_in_group.values():
        if len(wheels) > 1 and kinds[wheels[0]] == "counter":
            # One group for several wheels, without invalidation bits (MDF 3.x, or a logger
            # that holds the last value): a record repeats the counters of the wheels that did
            # not fire, and a repeated value is no new tooth event.
            for wheel in wheels:
                out[wheel] = _without_held(out[wheel])
    return next(iter(kinds.values())), out


def _mdf_master_times(mdf, group_index: int, about: str) -> np.ndarray:
    """A group's master channel in seconds; refused when it is not time (an angle, a count)."""
    master = mdf.groups[group_index].channels[mdf.masters_db[group_index]]
    # sync_type 1 is time in both versions; MDF 3.x has no sync type and only time masters.
    if getattr(master, "sync_type", 1) != 1:
        raise BadInputError(
            f"MDF channel {about}: its group's master {master.name!r} is not time "
            f"(sync type {master.sync_type}), so it cannot give the tooth events' times"
        )
    return np.asarray(mdf.get_master(group_index), dtype=np.float64)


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
