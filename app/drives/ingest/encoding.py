"""How a wheel's raw events are stored: an .npz of one array, the counter in the smallest
unsigned type its bits fit."""

from __future__ import annotations

import io

import numpy as np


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
