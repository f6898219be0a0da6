"""Per-event loops compiled with numba: the passes over millions of tooth events that numpy can
only express as many full-array temporaries.

Each kernel is a plain loop, written so it can be read next to the equation it implements; the
public functions that call them validate their arguments first (numba does not).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, nogil=True, inline="always")
def _add_to_kernel_sums(
    num: NDArray[np.float64], den: NDArray[np.float64], u: float, reach: float, x: float
) -> None:
    """One event at grid position `u` (in samples) with value `x`: its weights on the grid
    points within `reach` samples (eq. 3.8), Epanechnikov (3.9) without the 1/d that cancels."""
    lo = int(np.floor(u - reach)) + 1
    hi = int(np.floor(u + reach))
    if lo < 0:
        lo = 0
    if hi > num.size - 1:
        hi = num.size - 1
    for m in range(lo, hi + 1):
        z = (u - m) / reach
        w = 0.75 * (1.0 - z * z)
        if w > 0.0:
            num[m] += w * x
            den[m] += w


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
        _add_to_kernel_sums(num, den, t_s[i] * fs_hz - first_index, reach, x[i])
    return num, den


@njit(cache=True, nogil=True)
def kernel_ratio(num: NDArray[np.float64], den: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. (3.10), ``num / den``, into `num`; NaN where no event reaches the grid point."""
    for m in range(num.size):
        num[m] = num[m] / den[m] if den[m] > 0.0 else np.nan
    return num


@njit(cache=True, nogil=True)
def speed_kernel_sums(
    t_s: NDArray[np.float64],
    tooth_angle_rad: NDArray[np.float64],
    first_tooth: int,
    fs_hz: float,
    half_width_s: float,
    first_index: int,
    size: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """`kernel_sums` of the corrected speed (2.59) ``(alpha + delta_i) / dt_k`` at each
    interval's midpoint, without the speed and midpoint arrays; False if `t_s` ever fails to
    increase. Interval k (events k-1 .. k) spans tooth ``(first_tooth + k - 1) % teeth``, whose
    angle ``alpha + delta`` is `tooth_angle_rad`. The arithmetic is the unfused chain's, so the
    sums are the same to the last bit."""
    n = t_s.size
    teeth = tooth_angle_rad.size
    num = np.zeros(size)
    den = np.zeros(size)
    reach = half_width_s * fs_hz
    tooth = first_tooth % teeth
    for k in range(1, n):
        dt = t_s[k] - t_s[k - 1]
        if not dt > 0.0:
            return num, den, False
        midpoint = t_s[k - 1] + 0.5 * dt
        speed = tooth_angle_rad[tooth] / dt
        _add_to_kernel_sums(num, den, midpoint * fs_hz - first_index, reach, speed)
        tooth += 1
        if tooth == teeth:
            tooth = 0
    return num, den, True


@njit(cache=True, nogil=True)
def interval_reasons(
    intervals: NDArray[np.float64],
    max_interval: float,
    max_relative_change: float,
    missing_tolerance: float,
    max_missing: int,
) -> tuple[NDArray[np.int8], NDArray[np.int16]]:
    """Reason code per tooth interval and teeth found missing in it (see `events._segment`).

    Codes: 0 good, 1 duplicate (zero length), 2 below the minimum speed (longer than
    `max_interval`), 3 missing teeth (an isolated near-integer multiple of both neighbours),
    4 implausible (unlike both neighbours). The lowest code wins.
    """
    n = intervals.size
    code = np.zeros(n, dtype=np.int8)
    missing = np.zeros(n, dtype=np.int16)  # <= max_missing (<= 1000): a quarter of int64's traffic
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
def interval_runs(
    code: NDArray[np.int8], missing: NDArray[np.int16]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int8]]:
    """Maximal runs of equal goodness in the interval codes of `interval_reasons`.

    Returns, per run in order: first interval, one past the last, the teeth found missing before
    its first interval, and its worst (lowest non-zero) code, 0 for a run of good intervals.
    Counted first, then filled: two passes over a byte per interval, no growing lists.
    """
    n = code.size
    runs = 0
    for j in range(n):
        if j == 0 or (code[j] > 0) != (code[j - 1] > 0):
            runs += 1
    starts = np.empty(runs, dtype=np.int64)
    stops = np.empty(runs, dtype=np.int64)
    missing_before = np.empty(runs, dtype=np.int64)
    worst = np.zeros(runs, dtype=np.int8)
    r = -1
    lost = 0
    for j in range(n):
        if j == 0 or (code[j] > 0) != (code[j - 1] > 0):
            r += 1
            starts[r] = j
            missing_before[r] = lost
            if r > 0:
                stops[r - 1] = j
        c = code[j]
        if c > 0 and (worst[r] == 0 or c < worst[r]):
            worst[r] = c
        lost += missing[j]
    if runs > 0:
        stops[runs - 1] = n
    return starts, stops, missing_before, worst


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
    ticks = np.int64(0)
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


# ----------------------------------------------------------------------------------------------
# The Whittle fit of `app.pipeline.whittle`: Fisher scoring with Marquardt damping, one spectrum
# at a time. Shapes: 0 "discrete" (an AR(2), eq. 4.1), 1 "continuous" (a sampled second-order
# mode, eq. 5.8). Parameters p = (theta, log(sigma T), log H, log V, beta); the model is in the
# docstring of `app.pipeline.whittle`.
# ----------------------------------------------------------------------------------------------

WHITTLE_N_PARAMS = 5


@njit(cache=True, nogil=True, inline="always")
def _peak_denominator(theta: float, decay: float, shape: int) -> tuple[float, float, float]:
    """``Q(w = theta)`` and its log-derivatives in theta and u = log(decay)."""
    if shape == 0:
        r = np.exp(-decay)
        far = 1.0 - 2.0 * r * np.cos(2.0 * theta) + r * r
        dlog_dr = -2.0 / (1.0 - r) + (2.0 * r - 2.0 * np.cos(2.0 * theta)) / far
        return (1.0 - r) ** 2 * far, 4.0 * r * np.sin(2.0 * theta) / far, dlog_dr * (-r * decay)
    d2 = decay * decay
    far = d2 + 4.0 * theta * theta
    return d2 * far, 8.0 * theta / far, 2.0 + 2.0 * d2 / far


@njit(cache=True, nogil=True)
def _whittle_pass(
    p: NDArray[np.float64],
    observed: NDArray[np.float64],
    cos_w: NDArray[np.float64],
    sin_w: NDArray[np.float64],
    w: NDArray[np.float64],
    shape: int,
    score: NDArray[np.float64],
    fisher: NDArray[np.float64],
    with_derivatives: bool,
) -> float:
    """One pass over the bins at parameters `p`: the Whittle loss ``sum log P + I / P``, and,
    if asked, the score ``sum (I/P - 1) dlogP/dp`` into `score` and ``sum dlogP/dp dlogP/dp^T``
    into `fisher` (its lower triangle; the caller mirrors it).

    The floor ``V exp(beta x_j)``, x_j = -1 .. 1 evenly, grows by a constant factor per bin, and
    cos/sin(w -+ theta) come from the bins' own cos/sin by the angle-sum rules: no transcendental
    function per bin but the loss's log (rounding differs from the direct forms by a few ulp).
    """
    m = w.size
    k = WHITTLE_N_PARAMS
    theta, decay, height = p[0], np.exp(p[1]), np.exp(p[2])
    floor = np.exp(p[3] - p[4])
    floor_step = np.exp(2.0 * p[4] / (m - 1))
    q_peak, dpeak_dtheta, dpeak_du = _peak_denominator(theta, decay, shape)
    c_t, s_t = np.cos(theta), np.sin(theta)
    r = np.exp(-decay)
    d2 = decay * decay
    if with_derivatives:
        score[:] = 0.0
        fisher[:, :] = 0.0
    d = np.empty(k)
    loss = 0.0
    for j in range(m):
        if shape == 0:
            cos_m = cos_w[j] * c_t + sin_w[j] * s_t
            cos_p = cos_w[j] * c_t - sin_w[j] * s_t
            q1 = 1.0 - 2.0 * r * cos_m + r * r
            q2 = 1.0 - 2.0 * r * cos_p + r * r
        else:
            q1 = d2 + (w[j] - theta) ** 2
            q2 = d2 + (w[j] + theta) ** 2
        q = q1 * q2
        resonance = height * q_peak / q
        total = resonance + floor
        ratio = observed[j] / total
        loss += np.log(total) + ratio
        if with_derivatives:
            if shape == 0:
                sin_m = sin_w[j] * c_t - cos_w[j] * s_t
                sin_p = sin_w[j] * c_t + cos_w[j] * s_t
                dq_dtheta = q2 * (-2.0 * r * sin_m) + q1 * (2.0 * r * sin_p)
                dq_dr = q2 * (2.0 * r - 2.0 * cos_m) + q1 * (2.0 * r - 2.0 * cos_p)
                dq_du = dq_dr * (-r * decay)  # dr/du = -r sigma T
            else:
                dq_dtheta = q2 * (-2.0 * (w[j] - theta)) + q1 * (2.0 * (w[j] + theta))
                dq_du = (q1 + q2) * 2.0 * d2
            share = resonance / total
            d[0] = share * (dpeak_dtheta - dq_dtheta / q)
            d[1] = share * (dpeak_du - dq_du / q)
            d[2] = share
            d[3] = floor / total
            d[4] = d[3] * (-1.0 + 2.0 * j / (m - 1))
            for a in range(k):
                score[a] += (ratio - 1.0) * d[a]
                for b in range(a + 1):
                    fisher[a, b] += d[a] * d[b]
        floor *= floor_step
    return loss


@njit(cache=True, nogil=True)
def _solve_spd(a: NDArray[np.float64], b: NDArray[np.float64], x: NDArray[np.float64]) -> bool:
    """x = a^-1 b for a small symmetric positive-definite a (its lower triangle), by Cholesky;
    False if it is not positive definite (or not finite)."""
    n = b.size
    low = np.zeros((n, n))
    for i in range(n):
        for k in range(i + 1):
            s = a[i, k]
            for j in range(k):
                s -= low[i, j] * low[k, j]
            if i == k:
                if not s > 0.0:
                    return False
                low[i, i] = np.sqrt(s)
            else:
                low[i, k] = s / low[k, k]
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= low[i, j] * x[j]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= low[j, i] * x[j]
        x[i] = s / low[i, i]
    return True


@njit(cache=True, nogil=True)
def whittle_fit(
    observed: NDArray[np.float64],
    w: NDArray[np.float64],
    n_averaged: NDArray[np.float64],
    params: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    shape: int,
    iterations: int,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Fisher scoring on every row of `observed` (n, m), from and into `params` (n, 5).

    Per iteration ``p <- p + (F + lam diag F)^-1 s``, score ``s = sum (I/P - 1) dlogP/dp``,
    ``F = sum dlogP/dp dlogP/dp^T``, the step clipped to [lower, upper] and kept only if the
    Whittle loss does not rise. Marquardt's damping instead of step halving: a rejected step
    raises lam tenfold and is tried again (up to 8 times), leaning towards the gradient and
    shrinking, which also tames directions the data barely determine (a floor far below a strong
    resonance); an accepted one lowers lam threefold. A fit has settled once an iteration gains
    less than 1e-6 in the loss (which rises by 1/2 per standard error) or moves theta by less
    than 1 % of its standard error (such a floor can keep sinking towards zero for many steps
    without changing the answer); 1/sqrt(F_00) is a lower bound of that error: a stricter test,
    and free.

    Returns whether each fit settled, the Fisher information F of one periodogram at the final
    parameters (n, 5, 5), ``(F^-1)_00`` (the variance of theta; NaN where F is not positive
    definite, for the caller to treat), and the iterations each took.
    """
    n = observed.shape[0]
    k = WHITTLE_N_PARAMS
    cos_w, sin_w = np.cos(w), np.sin(w)
    fisher = np.empty((k, k))
    system = np.empty((k, k))
    score = np.empty(k)
    step = np.empty(k)
    trial = np.empty(k)
    settled = np.zeros(n, dtype=np.bool_)
    information = np.empty((n, k, k))
    theta_variance = np.full(n, np.nan)
    unit = np.zeros(k)
    unit[0] = 1.0
    used = np.zeros(n, dtype=np.int64)
    for s in range(n):
        obs = observed[s]
        cur = params[s]
        damping = 1e-3  # Levenberg-Marquardt, relative to the Fisher diagonal
        for it in range(iterations):
            loss = _whittle_pass(cur, obs, cos_w, sin_w, w, shape, score, fisher, True)
            new_loss = loss
            accepted = False
            for _attempt in range(8):
                system[:, :] = fisher
                for a in range(k):
                    system[a, a] += damping * (fisher[a, a] + 1e-12)
                if _solve_spd(system, score, step):
                    for a in range(k):
                        trial[a] = min(max(cur[a] + step[a], lower[a]), upper[a])
                    t_loss = _whittle_pass(trial, obs, cos_w, sin_w, w, shape, score, system, False)
                    if t_loss <= loss:
                        accepted = True
                        new_loss = t_loss
                        damping = max(damping / 3.0, 1e-7)
                        break
                damping *= 10.0
            used[s] = it + 1
            moved = 0.0
            if accepted:
                moved = abs(trial[0] - cur[0])
                cur[:] = trial
            theta_sd = 1.0 / np.sqrt((fisher[0, 0] + 1e-12) * n_averaged[s])
            if not (loss - new_loss > 1e-6 and moved > 1e-2 * theta_sd):
                settled[s] = True
                break
        _whittle_pass(cur, obs, cos_w, sin_w, w, shape, score, fisher, True)
        for a in range(k):
            for b in range(a + 1):
                information[s, a, b] = fisher[a, b]
                information[s, b, a] = fisher[a, b]
        if _solve_spd(fisher, unit, step):
            theta_variance[s] = step[0]
    return settled, information, theta_variance, used


@njit(cache=True, nogil=True)
def whittle_peak_level(params: NDArray[np.float64], shape: int) -> NDArray[np.float64]:
    """The resonance's gain S = H Q(theta) for each row of `params`."""
    out = np.empty(params.shape[0])
    for s in range(params.shape[0]):
        out[s] = (
            np.exp(params[s, 2]) * _peak_denominator(params[s, 0], np.exp(params[s, 1]), shape)[0]
        )
    return out
