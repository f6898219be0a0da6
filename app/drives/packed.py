"""Named arrays as one compact blob, each array read without unpacking the others.

What a processed drive stores is mostly slowly changing integers and floats: ABS counters that
step by about the same count tooth after tooth, a corrected speed sampled at 240 Hz. Neither
compresses as it is (the low bytes of every value look random), and both compress well once
predicted from their neighbours. Each array is therefore

1. viewed as integers (a float by its bits, which is lossless),
2. differenced (`order` times; modulo 2**bits for a wrapping counter), zigzag-coded so small
   steps either way are small numbers, and stored in the narrowest unsigned type that holds
   them,
3. byte-shuffled (all first bytes, then all second bytes, ...), and
4. zstd-compressed.

Measured on a simulated 10-minute wheel (docs/storage.md has the drive-hour): the counters of a
16-bit ring take 271 kB against 750 kB as .npz (the second difference is what is nearly
constant), the 240 Hz float32 speed 282 kB against 575 kB; Parquet's DELTA_BINARY_PACKED
and BYTE_STREAM_SPLIT with zstd came to 297 kB and 316 kB. Decoding is one pass of numpy
(cumsum) per array: a wheel-hour's counters in ~20 ms.

Layout: ``TPMSPK1\\n``, one JSON line (per array: name, dtype, shape, the coding and the byte
range of its payload), then the payloads.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

MAGIC = b"TPMSPK1\n"
ZSTD_LEVEL = 3  # level 9 gained 1-2 % for 3-7 times the time (measured, see above)
_CODEC = pa.Codec("zstd", compression_level=ZSTD_LEVEL)
_WIDTHS = (np.uint8, np.uint16, np.uint32, np.uint64)


def is_packed(blob: bytes) -> bool:
    return blob[: len(MAGIC)] == MAGIC


@dataclass(frozen=True)
class Coding:
    """How one array is predicted: difference it `order` times (0: store it as it is); with
    `modulo_bits`, as a counter that wraps at 2**bits (its values in [0, 2**bits))."""

    order: int = 1
    modulo_bits: int | None = None


RAW = Coding(order=0)
SMOOTH = Coding(order=1)  # a sampled signal, a time axis: each value near the one before


def counter(bits: int) -> Coding:
    """A wrapping counter: its steps are nearly constant, so the second difference is small."""
    return Coding(order=2, modulo_bits=bits)


def pack(arrays: dict[str, tuple[NDArray[Any], Coding]]) -> bytes:
    """The arrays (numeric, of any shape) as one blob."""
    entries, payloads, offset = [], [], 0
    for name, (array, coding) in arrays.items():
        shaped = np.ascontiguousarray(array)
        values = shaped.reshape(-1)  # an image row after row: neighbours stay neighbours
        heads, stream, width = _encode(values, coding)
        compressed = _CODEC.compress(stream, asbytes=True) if stream else b""
        entries.append(
            {
                "name": name,
                "dtype": values.dtype.str,
                "n": int(values.size),
                "shape": list(shaped.shape),
                "order": coding.order,
                "bits": coding.modulo_bits,
                "width": width,
                "heads": heads,
                "raw_bytes": len(stream),
                "at": offset,
                "bytes": len(compressed),
            }
        )
        payloads.append(compressed)
        offset += len(compressed)
    header = json.dumps(entries, separators=(",", ":")).encode()
    return MAGIC + header + b"\n" + b"".join(payloads)


def names(blob: bytes) -> list[str]:
    return [e["name"] for e in _header(blob)[0]]


def unpack(blob: bytes, wanted: list[str] | None = None) -> dict[str, NDArray[Any]]:
    """The arrays (only `wanted` ones are decompressed, when given); KeyError naming a missing
    one."""
    entries, start = _header(blob)
    by_name = {e["name"]: e for e in entries}
    if wanted is not None:
        missing = [n for n in wanted if n not in by_name]
        if missing:
            raise KeyError(f"the blob has no array {', '.join(missing)}")
    out = {}
    for name in wanted if wanted is not None else list(by_name):
        entry = by_name[name]
        payload = blob[start + entry["at"] : start + entry["at"] + entry["bytes"]]
        stream = (
            _CODEC.decompress(payload, decompressed_size=entry["raw_bytes"], asbytes=True)
            if entry["raw_bytes"]
            else b""
        )
        out[name] = _decode(stream, entry).reshape(entry["shape"])
    return out


def _header(blob: bytes) -> tuple[list[dict[str, Any]], int]:
    if not is_packed(blob):
        raise ValueError("not a packed-arrays blob")
    end = blob.index(b"\n", len(MAGIC))
    return json.loads(blob[len(MAGIC) : end]), end + 1


def _as_integers(values: NDArray[Any]) -> NDArray[np.uint64]:
    """The values as uint64 of the same bits (a float by its bit pattern, a signed integer in
    two's complement), so that differences wrap exactly."""
    kind = values.dtype.kind
    if kind == "f":
        as_int = values.view(f"<i{values.dtype.itemsize}").astype(np.int64)
        return as_int.view(np.uint64)
    if kind in "iu":
        return values.astype(np.int64).view(np.uint64) if kind == "i" else values.astype(np.uint64)
    raise ValueError(f"only numbers are packed, got dtype {values.dtype}")


def _levels(values: NDArray[Any], coding: Coding) -> tuple[list[int], NDArray[np.uint64]]:
    """The first value of each difference level (what decoding's running sums start from),
    and the last level."""
    levels = _as_integers(values)
    heads = []
    for n in range(min(coding.order, levels.size)):
        heads.append(int(levels[0]))
        with np.errstate(over="ignore"):
            levels = levels[1:] - levels[:-1]  # wraps modulo 2**64: exact
        bits = coding.modulo_bits
        if n == 0 and bits is not None and bits < 64:
            # A counter's step, in [0, 2**bits) whether or not it wrapped; the next levels
            # are signed changes of it.
            levels &= np.uint64((1 << bits) - 1)
    return heads, levels


def _encode(values: NDArray[Any], coding: Coding) -> tuple[list[int], bytes, int]:
    """The heads, the byte stream to compress and its integer width."""
    heads, levels = _levels(values, coding)
    if coding.order:
        signed = levels.view(np.int64)
        levels = ((signed << 1) ^ (signed >> 63)).view(np.uint64)  # zigzag
    top = int(levels.max()) if levels.size else 0
    width = next(np.dtype(t).itemsize for t in _WIDTHS if top <= np.iinfo(t).max)
    narrow = levels.astype(f"<u{width}")
    shuffled = narrow.view(np.uint8).reshape(-1, width).T
    return heads, np.ascontiguousarray(shuffled).tobytes(), width


def _decode(stream: bytes, entry: dict[str, Any]) -> NDArray[Any]:
    dtype, n, width = np.dtype(entry["dtype"]), entry["n"], entry["width"]
    heads, order, bits = entry["heads"], entry["order"], entry["bits"]
    count = n - min(order, n)  # values in the stream
    shuffled = np.frombuffer(stream, dtype=np.uint8).reshape(width, count)
    levels = np.ascontiguousarray(shuffled.T).view(f"<u{width}").reshape(count).astype(np.uint64)
    if order:
        zig = levels
        levels = (zig >> np.uint64(1)) ^ (np.uint64(0) - (zig & np.uint64(1)))  # unzigzag
    for level in reversed(range(min(order, n))):
        # Undo one difference: the head, then the running sum (wrapping like the differences).
        with np.errstate(over="ignore"):
            levels = np.cumsum(
                np.concatenate([np.array([heads[level]], dtype=np.uint64), levels]),
                dtype=np.uint64,
            )
        if bits is not None and level == 0 and bits < 64:
            levels &= np.uint64((1 << bits) - 1)
    return _from_integers(levels, dtype)


def _from_integers(levels: NDArray[np.uint64], dtype: np.dtype) -> NDArray[Any]:
    if dtype.kind == "f":
        return levels.view(np.int64).astype(f"<i{dtype.itemsize}").view(dtype)
    if dtype.kind == "i":
        return levels.view(np.int64).astype(dtype)
    return levels.astype(dtype)
