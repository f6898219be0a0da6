"""How a wheel's raw events are stored: packed (`app.drives.packed`), a counter as a wrapping
counter (its second difference is nearly constant), times in seconds by their bits. Rows stored
before held an .npz of one array, the counter in the smallest unsigned type its bits fit; those
still read."""

from __future__ import annotations

import io

import numpy as np

from app.drives import packed


def encode_events(values: np.ndarray, *, counter_bits: int | None) -> bytes:
    """A wheel's raw events as a packed blob: counters (`counter_bits` given) in the narrowest
    unsigned type that holds them, times as float64."""
    if counter_bits is not None:
        dtype = np.uint16 if counter_bits <= 16 else np.uint32 if counter_bits <= 32 else np.uint64
        return packed.pack({"events": (values.astype(dtype), packed.counter(counter_bits))})
    return packed.pack({"events": (values.astype(np.float64), packed.SMOOTH)})


def decode_events(blob: bytes) -> np.ndarray:
    """The events of a packed blob, or of an .npz stored before."""
    if packed.is_packed(blob):
        return packed.unpack(blob, ["events"])["events"]
    return from_npz(blob)


def to_npz(values: np.ndarray, *, counter_bits: int | None) -> bytes:
    """The layout before packing (kept for the tests of data stored then)."""
    if counter_bits is not None:
        dtype = np.uint16 if counter_bits <= 16 else np.uint32 if counter_bits <= 32 else np.uint64
        values = values.astype(dtype)
    buffer = io.BytesIO()
    np.savez(buffer, events=values)
    return buffer.getvalue()


def from_npz(blob: bytes) -> np.ndarray:
    with np.load(io.BytesIO(blob)) as data:
        return np.asarray(data["events"])
