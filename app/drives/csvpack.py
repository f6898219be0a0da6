"""A CSV drive log kept as its columns, packed, and rendered back byte for byte.

A logger's CSV is mostly the same few wheel names and counters that step by nearly the same
count tooth after tooth. zstd sees only text and keeps about a third of it (27.8 MB of a
78 MB drive-hour, docs/storage.md); as columns the names are a byte sequence that compresses
to almost nothing, and each wheel's counters pack as its raw events do (`app.drives.packed`).

Only files this module renders back exactly are kept this way: every block is rendered and
compared with the original bytes before it is written, and the first difference (a float
column, a quoted name, a leading zero, a blank line, mixed line endings, ...) makes `pack_file`
answer False, and the caller keeps the file zstd-compressed instead. What is read back is
therefore always the upload as sent.

Layout: ``TPMSCSV1\\n``, one JSON line (the header line's length and the line ending), the
header line as sent, then per block of rows: a 4-byte length and a JSON line (rows, column
kinds, the label names), an 8-byte length and a packed-arrays blob.
"""

from __future__ import annotations

import io
import json
import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
from numpy.typing import NDArray

from app.drives import packed

MAGIC = b"TPMSCSV1\n"
BLOCK_BYTES = 1 << 24  # rows are packed and checked a block of the file at a time
MAX_HEADER_BYTES = 64 * 1024
MAX_LABELS = 256  # a column of more distinct names is not a wheel column: keep the file as text
_LENGTH = struct.Struct("<I")
_BLOB_LENGTH = struct.Struct("<Q")
log = logging.getLogger(__name__)
_POWERS_OF_10 = np.array([10**k for k in range(1, 20)], dtype=np.uint64)


class NotRenderableError(Exception):
    """The file is not one this codec gives back byte for byte."""


def is_packed_csv(prefix: bytes) -> bool:
    return prefix[: len(MAGIC)] == MAGIC


def pack_file(source: Path, target: IO[bytes], *, block_bytes: int = BLOCK_BYTES) -> bool:
    """Write `source` packed to `target` and answer True, or answer False (having written
    part of it, which the caller drops) when it is not a CSV rendered back byte for byte."""
    try:
        _pack(source, target, block_bytes)
    except (NotRenderableError, pa.ArrowInvalid, pa.ArrowNotImplementedError, UnicodeDecodeError):
        return False
    except Exception:  # a fault of the codec must not refuse an upload: keep it as zstd
        log.exception("could not pack %s as CSV columns; it is kept zstd-compressed", source)
        return False
    return True


def _pack(source: Path, target: IO[bytes], block_bytes: int) -> None:
    with source.open("rb") as original:
        header = original.readline(MAX_HEADER_BYTES)
        if not header.endswith(b"\n") or not _looks_like_text(header):
            raise NotRenderableError("no header line")
        ending = b"\r\n" if header.endswith(b"\r\n") else b"\n"
        target.write(MAGIC)
        target.write(_json_line({"header_bytes": len(header), "ending": ending.decode()}))
        target.write(header)
        reader = pa_csv.open_csv(
            source,
            read_options=pa_csv.ReadOptions(
                skip_rows=1, autogenerate_column_names=True, block_size=block_bytes
            ),
            parse_options=pa_csv.ParseOptions(quote_char=False, newlines_in_values=False),
            convert_options=pa_csv.ConvertOptions(
                null_values=[""],
                strings_can_be_null=False,
                auto_dict_encode=True,
                auto_dict_max_cardinality=MAX_LABELS,
            ),
        )
        for batch in reader:
            columns = [_column(batch.column(i)) for i in range(batch.num_columns)]
            rendered = render(columns, batch.num_rows, ending)
            expected = original.read(len(rendered))
            if expected != rendered:
                # The file's last line may have no line ending.
                last = rendered[: -len(ending)]
                if expected != last or original.read(1):
                    raise NotRenderableError("a block renders differently")
                columns_final = True
            else:
                columns_final = False
            _write_block(target, columns, batch.num_rows, final_without_ending=columns_final)
        if original.read(1):
            raise NotRenderableError("bytes after the last row")


def _looks_like_text(line: bytes) -> bool:
    line.decode("utf-8")  # raises UnicodeDecodeError for a binary file
    return b"\x00" not in line


def _json_line(value: dict[str, Any]) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode() + b"\n"


Column = tuple[str, dict[str, Any]]  # (kind, its data)


def _column(array: pa.ChunkedArray | pa.Array) -> Column:
    """One parsed column as a label column (a few distinct names) or an integer column."""
    if isinstance(array, pa.ChunkedArray):
        array = array.combine_chunks()
    if pa.types.is_dictionary(array.type) and pa.types.is_string(array.type.value_type):
        names = [str(n) for n in array.dictionary.to_pylist()]
        if any(("," in n) or ("\n" in n) or ("\r" in n) for n in names):
            raise NotRenderableError("a name with a separator in it")
        codes = array.indices.to_numpy(zero_copy_only=False).astype(np.uint8)
        return "label", {"names": names, "codes": codes}
    if pa.types.is_int64(array.type):
        valid = None if array.null_count == 0 else array.is_valid().to_numpy(zero_copy_only=False)
        values = array.fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
        return "int", {"values": values, "valid": valid}
    raise NotRenderableError(f"a column of {array.type}")


def _write_block(
    target: IO[bytes], columns: list[Column], rows: int, *, final_without_ending: bool
) -> None:
    """One block: its description, then its arrays packed. An integer column is packed per
    name of the block's first label column (a wheel's counters step evenly; interleaved with
    the other wheels' they do not)."""
    groups = next((data["codes"] for kind, data in columns if kind == "label"), None)
    arrays: dict[str, tuple[NDArray[Any], packed.Coding]] = {}
    described: list[dict[str, Any]] = []
    for i, (kind, data) in enumerate(columns):
        if kind == "label":
            described.append({"kind": "label", "names": data["names"]})
            arrays[f"{i}.codes"] = (data["codes"], packed.RAW)
            continue
        values, valid = data["values"], data["valid"]
        described.append({"kind": "int", "nulls": valid is not None})
        present = np.ones(rows, dtype=bool) if valid is None else valid
        if valid is not None:
            arrays[f"{i}.valid"] = (valid.astype(np.uint8), packed.RAW)
        for group in range(int(groups.max()) + 1 if groups is not None and rows else 1):
            chosen = present if groups is None else present & (groups == group)
            arrays[f"{i}.{group}"] = _integers(values[chosen])
    head = _json_line(
        {"rows": rows, "columns": described, "final_without_ending": final_without_ending}
    )
    blob = packed.pack(arrays)
    target.write(_LENGTH.pack(len(head)) + head)
    target.write(_BLOB_LENGTH.pack(len(blob)))
    target.write(blob)


def _integers(values: NDArray[np.int64]) -> tuple[NDArray[Any], packed.Coding]:
    """Non-negative values as a counter wrapping at the bits their largest needs (a 16-bit
    ABS timer's values stay below 2**16), in the narrowest type; others as they are."""
    if values.size and int(values.min()) >= 0:
        bits = max(1, int(values.max()).bit_length())
        dtype = next(
            t
            for t in (np.uint8, np.uint16, np.uint32, np.uint64)
            if bits <= 8 * np.dtype(t).itemsize
        )
        return values.astype(dtype), packed.counter(bits)
    return values, packed.Coding(order=2, periodic=True)


def render(columns: list[Column], rows: int, ending: bytes) -> bytes:
    """The rows as CSV text: fields joined by commas, each row followed by `ending`.

    Every field is first written into a fixed-width matrix, a row per row (column writes,
    which numpy does at memory speed), with a mask of the bytes it really has; the text is
    the masked bytes in row order. Scattering each field to its own offset instead took
    several times as long."""
    pieces: list[tuple[NDArray[np.uint8], NDArray[np.bool_]]] = []
    for i, (kind, data) in enumerate(columns):
        if i:
            pieces.append(_constant(b",", rows))
        pieces.append(_labels(data, rows) if kind == "label" else _integers_text(data, rows))
    pieces.append(_constant(ending, rows))
    text = np.concatenate([p[0] for p in pieces], axis=1)
    keep = np.concatenate([p[1] for p in pieces], axis=1)
    return text[keep].tobytes()


def _constant(value: bytes, rows: int) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    text = np.broadcast_to(np.frombuffer(value, dtype=np.uint8), (rows, len(value)))
    return text, np.ones((rows, len(value)), dtype=bool)


def _labels(data: dict[str, Any], rows: int) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """Names left-aligned in the width of the longest."""
    encoded = [n.encode() for n in data["names"]]
    longest = max((len(e) for e in encoded), default=0)
    table = np.zeros((max(1, len(encoded)), longest), dtype=np.uint8)
    lengths = np.zeros(max(1, len(encoded)), dtype=np.int64)
    for row, name in enumerate(encoded):
        table[row, : len(name)] = np.frombuffer(name, dtype=np.uint8)
        lengths[row] = len(name)
    codes = data["codes"][:rows]
    keep = lengths[codes][:, None] > np.arange(longest)
    return table[codes], keep


def _integers_text(data: dict[str, Any], rows: int) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """Numbers right-aligned in the width of the longest, a minus sign before negatives,
    nothing for a null."""
    values, valid = data["values"], data["valid"]
    magnitude = np.abs(values).astype(np.uint64)  # |int64 min| wraps to itself: still exact
    negative = values < 0
    width = 1 + np.searchsorted(_POWERS_OF_10, magnitude, side="right").astype(np.int64)
    width += negative
    if valid is not None:
        width[~valid] = 0
    widest = int(width.max()) if rows else 0
    text = np.empty((rows, widest), dtype=np.uint8)
    # Counters fit 32 bits, whose division is several times faster than 64 bits'.
    small = rows and int(magnitude.max()) < 2**32
    remaining = magnitude.astype(np.uint32) if small else magnitude.copy()
    ten = remaining.dtype.type(10)
    for k in range(widest):
        remaining, digit = np.divmod(remaining, ten)
        text[:, widest - 1 - k] = digit
    text += np.uint8(ord("0"))
    signed = np.flatnonzero(negative & (width > 0))
    text[signed, widest - width[signed]] = ord("-")
    keep = np.arange(widest) >= (widest - width)[:, None]
    return text, keep


def unpack(source: IO[bytes]) -> Iterator[bytes]:
    """The original bytes of a packed CSV read from `source`, a block at a time."""
    if not is_packed_csv(source.read(len(MAGIC))):
        raise ValueError("not a packed CSV")
    return _blocks(source)


def reader(source: IO[bytes]) -> BinaryIO:
    """A reader of the original bytes of the packed CSV `source`, whose magic bytes were read
    already (to tell it from other encodings). Closing it closes `source`."""
    return io.BufferedReader(_ChunksReader(_blocks(source), source))


class _ChunksReader(io.RawIOBase):
    def __init__(self, chunks: Iterator[bytes], source: IO[bytes]) -> None:
        self._chunks = chunks
        self._source = source
        self._pending = memoryview(b"")

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        while not self._pending:
            chunk = next(self._chunks, None)
            if chunk is None:
                return 0
            self._pending = memoryview(chunk)
        n = min(len(buffer), len(self._pending))
        buffer[:n] = self._pending[:n]
        self._pending = self._pending[n:]
        return n

    def close(self) -> None:
        self._source.close()
        super().close()


def _blocks(source: IO[bytes]) -> Iterator[bytes]:
    described = json.loads(source.readline())
    ending = described["ending"].encode()
    yield _read_exactly(source, described["header_bytes"])
    while length := source.read(_LENGTH.size):
        head = json.loads(_read_exactly(source, _LENGTH.unpack(length)[0]))
        (blob_bytes,) = _BLOB_LENGTH.unpack(_read_exactly(source, _BLOB_LENGTH.size))
        arrays = packed.unpack(_read_exactly(source, blob_bytes))
        columns = _columns(head, arrays)
        text = render(columns, head["rows"], ending)
        yield text[: -len(ending)] if head["final_without_ending"] else text


def _columns(head: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> list[Column]:
    rows = head["rows"]
    groups = next(
        (arrays[f"{i}.codes"] for i, c in enumerate(head["columns"]) if c["kind"] == "label"),
        None,
    )
    columns: list[Column] = []
    for i, column in enumerate(head["columns"]):
        if column["kind"] == "label":
            columns.append(("label", {"names": column["names"], "codes": arrays[f"{i}.codes"]}))
            continue
        valid = arrays[f"{i}.valid"].astype(bool) if column["nulls"] else None
        present = np.ones(rows, dtype=bool) if valid is None else valid
        values = np.zeros(rows, dtype=np.int64)
        for group in range(int(groups.max()) + 1 if groups is not None and rows else 1):
            chosen = present if groups is None else present & (groups == group)
            values[chosen] = arrays[f"{i}.{group}"].astype(np.int64)
        columns.append(("int", {"values": values, "valid": valid}))
    return columns


def _read_exactly(source: IO[bytes], size: int) -> bytes:
    data = source.read(size)
    if len(data) != size:
        raise ValueError("the packed CSV is cut short")
    return data
