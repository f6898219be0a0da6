"""Named arrays as one compact blob, each array read without unpacking the others.

What a processed drive stores is mostly slowly changing integers and floats: ABS counters that
step by about the same count tooth after tooth, a corrected speed sampled at 240 Hz. Neither
compresses as it is (the low bytes of every value look random), and both compress well once
predicted from their neighbours. Each array is therefore

1. viewed as integers (a float by its bits, which is lossless),
2. differenced (`order` times; modulo 2**bits for a wrapping counter; a counter's steps also
   across the period they repeat with, a toothed ring's revolution, when that predicts
   better), zigzag-coded so small steps either way are small numbers, and stored in the
   narrowest unsigned type that holds them,
3. byte-shuffled (all first bytes, then all second bytes, ...), and
4. zstd-compressed.

Measured on a simulated 10-minute wheel (docs/storage.md has the drive-hour): the counters of a
16-bit ring take 271 kB against 750 kB as .npz (the second difference is what is nearly
constant), the 240 Hz float32 speed 282 kB against 575 kB; Parquet's DELTA_BINARY_PACKED
and BYTE_STREAM_SPLIT with zstd came to 297 kB and 316 kB. Differencing the steps across one
revolution first (the tooth spacing errors repeat every revolution) took the drive-hour's
counters from 6.7 MB to 4.8 MB; the period is found in the data (the shortest lag up to 256
that predicts about as well as any), so a wrong tooth count in a vehicle's spec costs nothing.
Decoding is one pass of numpy (cumsum) per array: a wheel-hour's counters in ~20 ms.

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
    `modulo_bits`, as a counter that wraps at 2**bits (its values in [0, 2**bits)). With
    `periodic`, a second-order coding also differences across the period the data repeats
    with, when one is found and predicts better (a toothed ring's counter: each tooth's
    spacing error comes round once a revolution, so the spacing is nearly what it was one
    revolution before)."""

    order: int = 1
    modulo_bits: int | None = None
    periodic: bool = False


RAW = Coding(order=0)
SMOOTH = Coding(order=1)  # a sampled signal, a time axis: each value near the one before
PERIOD_SEARCH_VALUES = 1 << 13  # the period is found on this many leading values
MAX_PERIOD = 256  # ABS rings have 30-100 teeth
PERIOD_GAIN = 0.9  # the period must save this fraction of bits at least, or it is not used
PERIOD_TIE = 1.15  # lags this close to the best count as equal (its multiples score alike)


def counter(bits: int) -> Coding:
    """A wrapping counter of a toothed ring: its steps are nearly constant, so the second
    difference is small; smaller still across one revolution."""
    return Coding(order=2, modulo_bits=bits, periodic=True)


def pack(arrays: dict[str, tuple[NDArray[Any], Coding]]) -> bytes:
    """The arrays (numeric, of any shape) as one blob."""
    entries, payloads, offset = [], [], 0
    for name, (array, coding) in arrays.items():
        shaped = np.ascontiguousarray(array)
        values = shaped.reshape(-1)  # an image row after row: neighbours stay neighbours
        lags, heads, stream, width = _encode(values, coding)
        compressed = _CODEC.compress(stream, asbytes=True) if stream else b""
        entries.append(
            {
                "name": name,
                "dtype": values.dtype.str,
                "n": int(values.size),
                "shape": list(shaped.shape),
                "lags": lags,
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


def _difference(levels: NDArray[np.uint64], lag: int) -> NDArray[np.uint64]:
    with np.errstate(over="ignore"):
        return levels[lag:] - levels[:-lag]  # wraps modulo 2**64: exact


def _bits_estimate(levels: NDArray[np.uint64]) -> float:
    """About how many bits a value of this level takes once zigzag-coded and compressed."""
    signed = levels.view(np.int64).astype(np.float64)
    return float(np.mean(np.log2(1.0 + np.abs(signed)))) if signed.size else 0.0


def _period(steps: NDArray[np.uint64]) -> int | None:
    """The shortest lag (in values) at which `steps` repeat about best, when differencing
    across it and then once more beats differencing twice by `PERIOD_GAIN`; None otherwise.
    (A multiple of the period repeats as well, but keeps more heads and more of the speed's
    drift.)"""
    sample = steps[:PERIOD_SEARCH_VALUES]
    if sample.size < 4 * MAX_PERIOD:
        return None
    signed = sample.view(np.int64)
    costs = np.array(
        [np.abs(signed[lag:] - signed[:-lag]).mean() for lag in range(2, MAX_PERIOD + 1)]
    )
    lag = 2 + int(np.flatnonzero(costs <= PERIOD_TIE * costs.min())[0])
    plain = _bits_estimate(_difference(sample, 1))
    periodic = _bits_estimate(_difference(_difference(sample, lag), 1))
    return lag if periodic < PERIOD_GAIN * plain else None


def _levels(
    values: NDArray[Any], coding: Coding
) -> tuple[list[int], list[list[int]], NDArray[np.uint64]]:
    """The lags differenced at, the first values of each difference level (what decoding's
    running sums start from), and the last level."""
    levels = _as_integers(values)
    lags, heads = [], []
    for n in range(coding.order):
        if not levels.size:
            break
        lag = 1
        if n == 1 and coding.periodic and coding.order == 2:
            period = _period(levels)
            if period is not None:
                # Across the period, then the change of that from one value to the next.
                lags.append(period)
                heads.append([int(v) for v in levels[:period]])
                levels = _difference(levels, period)
        if not levels.size:
            break
        lags.append(lag)
        heads.append([int(v) for v in levels[:lag]])
        levels = _difference(levels, lag)
        bits = coding.modulo_bits
        if n == 0 and bits is not None and bits < 64:
            # A counter's step, in [0, 2**bits) whether or not it wrapped; the next levels
            # are signed changes of it.
            levels &= np.uint64((1 << bits) - 1)
    return lags, heads, levels


def _encode(values: NDArray[Any], coding: Coding) -> tuple[list[int], list[list[int]], bytes, int]:
    """The lags, the heads, the byte stream to compress and its integer width."""
    lags, heads, levels = _levels(values, coding)
    if lags:
        signed = levels.view(np.int64)
        levels = ((signed << 1) ^ (signed >> 63)).view(np.uint64)  # zigzag
    top = int(levels.max()) if levels.size else 0
    width = next(np.dtype(t).itemsize for t in _WIDTHS if top <= np.iinfo(t).max)
    narrow = levels.astype(f"<u{width}")
    shuffled = narrow.view(np.uint8).reshape(-1, width).T
    return lags, heads, np.ascontiguousarray(shuffled).tobytes(), width


def _undifference(heads: list[int], steps: NDArray[np.uint64], lag: int) -> NDArray[np.uint64]:
    """The level `steps` are the lag-`lag` differences of, starting from `heads`."""
    joined = np.concatenate([np.array(heads, dtype=np.uint64), steps])
    if lag == 1:
        with np.errstate(over="ignore"):
            return np.cumsum(joined, dtype=np.uint64)
    # Each of the `lag` interleaved series is a running sum of its own.
    rows = -(-joined.size // lag)
    padded = np.zeros(rows * lag, dtype=np.uint64)
    padded[: joined.size] = joined
    with np.errstate(over="ignore"):
        summed = np.cumsum(padded.reshape(rows, lag), axis=0, dtype=np.uint64)
    return summed.reshape(-1)[: joined.size]


def _decode(stream: bytes, entry: dict[str, Any]) -> NDArray[Any]:
    dtype, n, width, bits = np.dtype(entry["dtype"]), entry["n"], entry["width"], entry["bits"]
    if "lags" in entry:
        lags, heads = entry["lags"], entry["heads"]
    else:  # written before periodic coding: `order` lag-1 differences, one head each
        lags, heads = [1] * len(entry["heads"]), [[h] for h in entry["heads"]]
    count = n - sum(len(h) for h in heads)  # values in the stream
    shuffled = np.frombuffer(stream, dtype=np.uint8).reshape(width, count)
    levels = np.ascontiguousarray(shuffled.T).view(f"<u{width}").reshape(count).astype(np.uint64)
    if lags:
        zig = levels
        levels = (zig >> np.uint64(1)) ^ (np.uint64(0) - (zig & np.uint64(1)))  # unzigzag
    for level in reversed(range(len(lags))):
        levels = _undifference(heads[level], levels, lags[level])
        if bits is not None and level == 0 and bits < 64:
            levels &= np.uint64((1 << bits) - 1)
    return _from_integers(levels, dtype)


def _from_integers(levels: NDArray[np.uint64], dtype: np.dtype) -> NDArray[Any]:
    if dtype.kind == "f":
        return levels.view(np.int64).astype(f"<i{dtype.itemsize}").view(dtype)
    if dtype.kind == "i":
        return levels.view(np.int64).astype(dtype)
    return levels.astype(dtype)
