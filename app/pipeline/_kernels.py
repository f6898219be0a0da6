"""Per-event loops compiled with numba: the passes over millions of tooth events that numpy can
only express as many full-array temporaries.

Each kernel is a plain loop, written so it can be read next to the equation it implements; the
public functions that call them validate their arguments first (numba does not).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, nogil=True)
def kernel_sums(
    t_s: NDArray[np.float64],
    x: NDArray[np.float64],
    fs_hz: float,
    half_width_s: float,
    first_index: int,
    size: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of eq. (3.10) on grid points ``first_index .. + size - 1``.

    Event i adds ``w(t_i - m T) x_i`` and ``w(t_i - m T)`` to every grid point m with
    ``t_i - d < m T <= t_i + d`` (eq. 3.8), ``w`` the Epanechnikov kernel (3.9) without its
    ``1/d`` factor, which cancels in the ratio.
    """
    num = np.zeros(size)
    den = np.zeros(size)
    reach = half_width_s * fs_hz
    for i in range(t_s.size):
        u = t_s[i] * fs_hz - first_index
        lo = int(np.floor(u - reach)) + 1
        hi = int(np.floor(u + reach))
        if lo < 0:
            lo = 0
        if hi > size - 1:
            hi = size - 1
        for m in range(lo, hi + 1):
            z = (u - m) / reach
            w = 0.75 * (1.0 - z * z)
            if w > 0.0:
                num[m] += w * x[i]
                den[m] += w
    return num, den


@njit(cache=True, nogil=True)
def interval_reasons(
    intervals: NDArray[np.float64],
    max_interval: float,
    max_relative_change: float,
    missing_tolerance: float,
    max_missing: int,
) -> tuple[NDArray[np.int8], NDArray[np.int64]]:
    """Reason code per tooth interval and teeth found missing in it (see `events._segment`).

    Codes: 0 good, 1 duplicate (zero length), 2 below the minimum speed (longer than
    `max_interval`), 3 missing teeth (an isolated near-integer multiple of both neighbours),
    4 implausible (unlike both neighbours). The lowest code wins.
    """
    n = intervals.size
    code = np.zeros(n, dtype=np.int8)
    missing = np.zeros(n, dtype=np.int64)
    hi = 1.0 + max_relative_change
    for j in range(n):
        a = intervals[j]
        if a == 0.0:
            code[j] = 1
            continue
        if a > max_interval:
            code[j] = 2
            continue
        # Unlike a neighbour: more than (1 + max_relative_change) apart in either direction.
        unlike_prev = j == 0 or a > hi * intervals[j - 1] or a * hi < intervals[j - 1]
        unlike_next = j == n - 1 or a > hi * intervals[j + 1] or a * hi < intervals[j + 1]
        if n < 2 or not (unlike_prev and unlike_next):
            continue
        prev = intervals[j - 1] if j > 0 else intervals[j + 1]
        nxt = intervals[j + 1] if j < n - 1 else intervals[j - 1]
        # The smaller neighbour, which a wrap cannot have inflated.
        ref = prev if prev < nxt else nxt
        code[j] = 4
        if ref > 0.0:
            ratio = a / ref
            whole = np.floor(ratio + 0.5)
            if 2.0 <= whole <= max_missing + 1 and abs(ratio - whole) <= missing_tolerance * whole:
                code[j] = 3
                missing[j] = int(whole) - 1
    # Only a multiple between two good intervals is believed to be lost teeth: next to a slow
    # or ambiguous stretch a wrapped reading can look like any multiple, while every event there
    # is still a tooth and the numbering must not move.
    for j in range(n):
        if code[j] == 3:
            isolated = 0 < j < n - 1 and code[j - 1] == 0 and code[j + 1] == 0
            if not isolated:
                code[j] = 4
                missing[j] = 0
    return code, missing


@njit(cache=True, nogil=True)
def unwrap_counter(
    counter: NDArray[np.integer], period: int, clock_period_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Event times (eq. 2.13) and tooth intervals in ticks, from a wrapping counter.

    Each difference is taken modulo the counter period (a power of two), the smallest interval
    consistent with the counter (eq. 2.23 with n = 0). Times count from event 0.
    """
    n = counter.size
    t_s = np.empty(n)
    intervals = np.empty(max(n - 1, 0))
    t_s[0] = 0.0
    mask = period - 1
    ticks = 0
    for k in range(1, n):
        d = (np.int64(counter[k]) - np.int64(counter[k - 1])) & mask
        intervals[k - 1] = d
        ticks += d
        t_s[k] = ticks * clock_period_s
    return t_s, intervals


@njit(cache=True, nogil=True, inline="always")
def revolution_speed_at(t_s: NDArray[np.float64], k: int, teeth: int, centred: bool) -> float:
    """Mean speed over the revolution around interval k (events k-1 .. k), eq. (2.37); NaN where
    the revolution leaves the data. See `calibration.revolution_speed_rad_s` for the windows."""
    n = t_s.size
    two_pi = 2.0 * np.pi
    if not centred:
        if k - teeth < 0:
            return np.nan
        return two_pi / (t_s[k] - t_s[k - teeth])
    if teeth % 2 == 1:
        j = k - (teeth + 1) // 2
        if j < 0 or j + teeth > n - 1:
            return np.nan
        return two_pi / (t_s[j + teeth] - t_s[j])
    h = teeth // 2
    j = k - h - 1
    if j < 0 or j + 1 + teeth > n - 1:
        return np.nan
    return 0.5 * (two_pi / (t_s[j + teeth] - t_s[j]) + two_pi / (t_s[j + 1 + teeth] - t_s[j + 1]))


@njit(cache=True, nogil=True)
def revolution_speeds(t_s: NDArray[np.float64], teeth: int, centred: bool) -> NDArray[np.float64]:
    """`revolution_speed_at` for every interval; entry k - 1 belongs to interval k."""
    out = np.empty(max(t_s.size - 1, 0))
    for k in range(1, t_s.size):
        out[k - 1] = revolution_speed_at(t_s, k, teeth, centred)
    return out


@njit(cache=True, nogil=True)
def tooth_measurement_sums(
    t_s: NDArray[np.float64], teeth: int, centred: bool, first_tooth: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Per-tooth sum, sum of squares and count of ``y_k = alpha - omega0_k dt_k`` (eq. 2.44).

    Interval k of `t_s` (events k-1 .. k) belongs to tooth ``(first_tooth + k - 1) % teeth``;
    intervals whose revolution leaves the data are skipped.
    """
    alpha = 2.0 * np.pi / teeth
    sums = np.zeros(teeth)
    sumsq = np.zeros(teeth)
    counts = np.zeros(teeth, dtype=np.int64)
    tooth = first_tooth % teeth
    for k in range(1, t_s.size):
        omega0 = revolution_speed_at(t_s, k, teeth, centred)
        if omega0 == omega0:  # not NaN
            y = alpha - omega0 * (t_s[k] - t_s[k - 1])
            sums[tooth] += y
            sumsq[tooth] += y * y
            counts[tooth] += 1
        tooth += 1
        if tooth == teeth:
            tooth = 0
    return sums, sumsq, counts
