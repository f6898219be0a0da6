"""Argument checks shared by the public pipeline functions.

Every message names the offending parameter, so a caller several layers up (the CLI, the
worker, a notebook) can tell what to fix without reading a traceback.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


def as_float_1d(x: Any, name: str, *, min_length: int = 1) -> NDArray[np.float64]:
    """Return `x` as a finite 1-D float64 array (a copy only when the dtype differs)."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size < min_length:
        raise ValueError(f"{name} needs at least {min_length} samples, got {arr.size}")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} must be finite; sample {bad} is {arr[bad]}")
    return arr


def as_int_1d(x: Any, name: str, *, min_length: int = 1) -> NDArray[np.integer[Any]]:
    """Return `x` as a 1-D integer array without copying; floats and bools are refused."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{name} must be an integer array, got dtype {arr.dtype}")
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size < min_length:
        raise ValueError(f"{name} needs at least {min_length} values, got {arr.size}")
    return arr


def positive(value: float, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def integer_at_least(value: int, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def in_open_interval(value: float, name: str, low: float, high: float) -> float:
    value = float(value)
    if not (low < value < high):
        raise ValueError(f"{name} must lie in ({low}, {high}), got {value}")
    return value


def band(band_hz: tuple[float, float], fs_hz: float, name: str = "band_hz") -> tuple[float, float]:
    """Check a (low, high) pass band against the Nyquist frequency of `fs_hz`."""
    try:
        low, high = (float(v) for v in band_hz)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low_hz, high_hz), got {band_hz!r}") from None
    if not (0 < low < high < fs_hz / 2):
        raise ValueError(
            f"{name} must satisfy 0 < low < high < fs_hz/2 = {fs_hz / 2:g}, got {band_hz!r}"
        )
    return low, high


def choice(value: str, name: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value
