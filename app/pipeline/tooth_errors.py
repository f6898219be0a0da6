"""Tooth (sensor) error estimation and the corrected wheel speed, thesis chapter 2.

Conventions used throughout:

* Interval ``k`` of a wheel is the time between input events ``k - 1`` and ``k``; its measured
  angle is ``alpha + delta[(k + tooth_offset) % teeth]`` with ``alpha = 2*pi/teeth``. So
  ``tooth_errors_rad[i]`` is the error of the interval that ends at an event whose index ``k``
  satisfies ``(k + tooth_offset) % teeth == i`` (``tooth_offset`` is 0 unless tooth events went
  missing, see `app.pipeline.events`).
* Tooth errors sum to zero (eq. 2.39): the teeth of a ring always add up to one revolution.

Two methods attenuate the errors. Auto-calibration (AC) estimates ``delta`` itself from the
linear regression of eq. (2.57) and corrects the speed with eq. (2.59). The Fourier-series method
(FS) of eqs. (2.62)-(2.65) instead removes only the error harmonics that fall into a band of
interest at the current speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline._kernels import revolution_speeds, tooth_measurement_sums
from app.pipeline.events import Segment

AC_METHODS = ("batch", "rls", "lms")


@dataclass(frozen=True)
class ToothErrorEstimate:
    """Result of `estimate_tooth_errors`.

    Attributes
    ----------
    tooth_errors_rad : ndarray, shape (teeth,)
        Estimated ``delta_i``, radians; sums to zero.
    samples_per_tooth : ndarray of int, shape (teeth,)
        Revolutions that contributed to each tooth's estimate.
    tooth_error_std_rad : ndarray, shape (teeth,)
        Standard error of each (batch) estimate from the scatter of its measurements; NaN for the
        recursive methods, whose effective memory is set by the forgetting factor instead.
    history_rad : ndarray, shape (n_revolutions, teeth)
        For the recursive methods, the estimate after each whole revolution (empty for batch).
    tooth_offsets : tuple of int
        Per input segment, the tooth offset the estimate used: the segment's own
        ``tooth_offset`` unless its tooth-error pattern showed the numbering had slipped (see
        `estimate_tooth_errors`). Correct each segment's speed with these.
    prior_shift : int or None
        With a `ToothErrorPrior`: the circular shift that lined the prior's numbering up with
        this drive's (``prior[(i + shift) % teeth]`` is tooth i here), or None when no prior was
        given or its pattern could not be found in the data (then the estimate is the drive's
        own).
    """

    tooth_errors_rad: NDArray[np.float64]
    samples_per_tooth: NDArray[np.int64]
    tooth_error_std_rad: NDArray[np.float64]
    method: str
    tooth_offsets: tuple[int, ...] = ()
    history_rad: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 0)))
    prior_shift: int | None = None


@dataclass(frozen=True)
class ToothErrorPrior:
    """Tooth errors of the same ring learned before (a vehicle's calibration), in the numbering
    of the drive they came from; `estimate_tooth_errors` finds the shift to this drive's.

    Attributes
    ----------
    tooth_errors_rad, tooth_error_std_rad : ndarray, shape (teeth,)
        The errors and their standard errors, radians.
    floor_rad : float
        Added in quadrature to `tooth_error_std_rad`: how much a ring's errors may have moved since
        (temperature, a sensor re-fitted). It keeps a long drive's own data in charge.
    """

    tooth_errors_rad: NDArray[np.float64]
    tooth_error_std_rad: NDArray[np.float64]
    floor_rad: float = 5e-6

    def __post_init__(self) -> None:
        errors = check.as_float_1d(self.tooth_errors_rad, "prior.tooth_errors_rad", min_length=2)
        std = check.as_float_1d(self.tooth_error_std_rad, "prior.tooth_error_std_rad", min_length=2)
        if errors.shape != std.shape:
            raise ValueError(
                "prior.tooth_errors_rad and prior.tooth_error_std_rad differ in length"
            )
        if (std < 0).any() or self.floor_rad <= 0:
            raise ValueError("prior standard errors must be >= 0 and floor_rad > 0")


def circular_correlation(
    pattern: NDArray[np.float64], reference: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``corr[k]``: correlation of ``pattern[(i + k) % n]`` with ``reference[i]``, every k at once
    (one FFT), so ``argmax`` is the shift that lines `pattern`'s numbering up with `reference`'s.
    Zero where either pattern is flat."""
    a = np.asarray(pattern, dtype=np.float64) - np.mean(pattern)
    b = np.asarray(reference, dtype=np.float64) - np.mean(reference)
    if a.shape != b.shape:
        raise ValueError(f"pattern and reference differ in length: {a.size} and {b.size}")
    norm = np.linalg.norm(a) * np.linalg.norm(b)
    if norm == 0:
        return np.zeros(a.size)
    return np.fft.irfft(np.fft.rfft(a) * np.conj(np.fft.rfft(b)), n=a.size) / norm


def revolution_speed_rad_s(
    t_s: NDArray[np.float64], *, teeth: int, centred: bool = True
) -> NDArray[np.float64]:
    """Mean speed over one revolution around each interval, eq. (2.37).

    Parameters
    ----------
    t_s : ndarray, shape (n_events,)
        Event times of one valid segment, seconds.
    teeth : int
        Teeth on the ring, L.
    centred : bool
        True uses the revolution centred on the interval, which cancels a constant acceleration
        (section 2.3.1). The thesis writes ``t[k + L/2] - t[k - L/2]``, centred on the *event*;
        here the window is centred on the interval's midpoint ``k - 1/2`` exactly (for even L, the
        mean of the two revolutions either side). False uses the last revolution,
        ``t[k] - t[k - L]``, for time-critical use; its bias is ~10x larger (Figure 2.10).

    Returns
    -------
    ndarray, shape (n_events - 1,)
        Entry ``k - 1`` belongs to interval ``k``; NaN where the revolution leaves the data.
    """
    teeth = check.integer_at_least(teeth, "teeth", 2)
    return np.asarray(revolution_speeds(np.asarray(t_s, dtype=np.float64), teeth, bool(centred)))


def estimate_tooth_errors(
    t_s: NDArray[np.float64],
    *,
    teeth: int,
    segments: Sequence[Segment] | None = None,
    method: str = "batch",
    centred: bool = True,
    forgetting: float = 0.995,
    step: float = 0.005,
    prior: ToothErrorPrior | None = None,
) -> ToothErrorEstimate:
    """Estimate the tooth errors by auto-calibration, eqs. (2.44) and (2.57).

    Each interval gives a measurement ``y_k = alpha - omega0_k * dt_k = -delta + r_k`` (2.44),
    where ``omega0_k`` is the revolution speed of eq. (2.37); the rest term ``r_k`` averages out
    as the speed varies (2.51)-(2.55). The regression splits into one offset per tooth (2.40).

    Parameters
    ----------
    t_s : ndarray, shape (n_events,)
        Event times, seconds (typically `EventTimeline.t_s`).
    teeth : int
        Teeth on the ring, L >= 2.
    segments : sequence of Segment, optional
        Valid stretches; all of `t_s` as one segment when omitted. Their measurements pool.
        Segments are pooled by their tooth numbering. A stop with a wrapped counter or a lost
        event can shift that numbering unseen, and pooling misaligned segments would smear every
        tooth's estimate; so each further segment's own per-tooth means are compared with the
        longest segment's at every circular shift, and a clearly better shift (correlation
        > 0.6 and 0.2 above the counted one) replaces the counted offset.
    method : {"batch", "rls", "lms"}
        "batch" is the constrained least-squares solution over all data (Kay 1993, pp. 251-254):
        ``delta_i = -mean_i(y) + mu / n_i`` with ``mu`` chosen so ``sum(delta) = 0``. "rls" is
        recursive least squares with exponential forgetting, which for a per-tooth offset is an
        exponentially weighted mean; "lms" is the least-mean-squares update of eq. (2.64)'s form,
        ``theta <- theta + step * (-y - theta)``. The recursive estimates are projected onto
        ``sum(delta) = 0`` after every revolution, the constrained-LS counterpart of (2.58).
    centred : bool
        Centred (default) or causal revolution, see `revolution_speed_rad_s`.
    forgetting : float
        RLS forgetting factor per revolution, in (0, 1]; memory ~ 1 / (1 - forgetting) revolutions.
    step : float
        LMS step size per revolution, in (0, 1).
    prior : ToothErrorPrior, optional
        The ring's errors from earlier drives ("batch" only). The drive's own per-tooth means
        are lined up with it by circular correlation and each tooth's estimate becomes the
        precision-weighted mean of the two, so a short drive inherits a long calibration's
        accuracy while a long drive is still ruled by its own data. When the prior's pattern is
        not clearly found in the data (correlation < 0.5, or < 0.2 above the next shift) it is
        ignored and `ToothErrorEstimate.prior_shift` is None.

    Returns
    -------
    ToothErrorEstimate

    Raises
    ------
    ValueError
        For malformed arguments or fewer than one usable measurement per tooth.
    """
    teeth = check.integer_at_least(teeth, "teeth", 2)
    method = check.choice(method, "method", AC_METHODS)
    t_s = check.as_float_1d(t_s, "t_s", min_length=2)
    if not 0 < forgetting <= 1:
        raise ValueError(f"forgetting must lie in (0, 1], got {forgetting}")
    check.in_open_interval(step, "step", 0.0, 1.0)
    if segments is None:
        segments = (Segment(start=0, stop=t_s.size, tooth_offset=0),)
    if prior is not None:
        if method != "batch":
            raise ValueError("prior needs method='batch'")
        if np.asarray(prior.tooth_errors_rad).size != teeth:
            raise ValueError(
                f"prior has {np.asarray(prior.tooth_errors_rad).size} tooth errors, "
                f"but teeth is {teeth}"
            )

    alpha = 2 * np.pi / teeth
    blocks: list[_Block] = []
    block_segment: list[int] = []
    for index, seg in enumerate(segments):
        t = t_s[seg.start : seg.stop]
        # Interval 1 of the segment ends at input event start + 1.
        first_tooth = (seg.start + 1 + seg.tooth_offset) % teeth
        sums, sumsq, counts = tooth_measurement_sums(t, teeth, bool(centred), first_tooth)
        if counts.sum() == 0:
            continue
        y = np.empty(0)
        if method != "batch":
            omega0 = revolution_speeds(t, teeth, bool(centred))
            ok = np.flatnonzero(np.isfinite(omega0))
            lo, hi = int(ok[0]), int(ok[-1]) + 1
            y = alpha - omega0[lo:hi] * np.diff(t[lo : hi + 1])  # eq. (2.44)
            first_tooth = (first_tooth + lo) % teeth
        blocks.append(_Block(sums, sumsq, counts, y, first_tooth))
        block_segment.append(index)
    if not blocks:
        raise ValueError(
            f"t_s has no full revolution of valid events to estimate {teeth} tooth errors from"
        )
    shifts = _align_blocks(blocks, teeth)
    offsets = [seg.tooth_offset for seg in segments]
    for index, k in zip(block_segment, shifts, strict=True):
        offsets[index] = (offsets[index] + k) % teeth
    if method == "batch":
        result = _batch_estimate(blocks, shifts, teeth)
        if prior is not None:
            result = _combine_with_prior(result, prior)
    else:
        shifted = [(b.y, (b.first_tooth + k) % teeth) for b, k in zip(blocks, shifts, strict=True)]
        result = _recursive_estimate(
            shifted, teeth, method=method, forgetting=forgetting, step=step
        )
    return replace(result, tooth_offsets=tuple(offsets))


@dataclass(frozen=True)
class _Block:
    """One segment's measurements: per-tooth sums in its counted numbering, and (for the
    recursive methods) the measurements themselves with the tooth of the first."""

    sums: NDArray[np.float64]
    sumsq: NDArray[np.float64]
    counts: NDArray[np.int64]
    y: NDArray[np.float64]
    first_tooth: int


def _align_blocks(blocks: list[_Block], teeth: int) -> list[int]:
    """Circular shift to add to each block's tooth numbering so its error pattern matches."""
    shifts = [0] * len(blocks)
    if len(blocks) < 2:
        return shifts
    means = []
    for b in blocks:
        mean = np.where(b.counts > 0, b.sums / np.maximum(b.counts, 1), 0.0)
        means.append(mean - b.sums.sum() / max(b.counts.sum(), 1))
    sizes = [int(b.counts.sum()) for b in blocks]
    ref_index = int(np.argmax(sizes))
    ref = means[ref_index]
    ref_norm = np.linalg.norm(ref)
    for i, m in enumerate(means):
        # Ten revolutions are enough for the pattern to stand out of the noise.
        if i == ref_index or sizes[i] < 10 * teeth or ref_norm == 0:
            continue
        if np.linalg.norm(m) == 0:
            continue
        corr = circular_correlation(m, ref)  # tooth j + k of this block vs tooth j of the ref
        best = int(np.argmax(corr))
        if best != 0 and corr[best] > 0.6 and corr[best] - corr[0] > 0.2:
            shifts[i] = -best % teeth
    # Keep the numbering of the earliest well-observed segment, which the input's event index
    # defines, and move the others (the reference included) to match it.
    anchor = next(i for i, n in enumerate(sizes) if n >= 10 * teeth or i == ref_index)
    aligned = {ref_index} | {i for i, n in enumerate(sizes) if n >= 10 * teeth}
    base = shifts[anchor]
    return [(k - base) % teeth if i in aligned else k for i, k in enumerate(shifts)]


def _batch_estimate(blocks: list[_Block], shifts: list[int], teeth: int) -> ToothErrorEstimate:
    sums = np.zeros(teeth)
    sumsq = np.zeros(teeth)
    counts = np.zeros(teeth, dtype=np.int64)
    for b, k in zip(blocks, shifts, strict=True):
        # Counted tooth j is tooth (j + k) % teeth after alignment.
        sums += np.roll(b.sums, k)
        sumsq += np.roll(b.sumsq, k)
        counts += np.roll(b.counts, k)
    if (counts == 0).any():
        raise ValueError("t_s has too few valid events: some teeth have no measurement")
    mean = sums / counts
    inv_n = 1.0 / counts
    mu = mean.sum() / inv_n.sum()
    delta = -mean + mu * inv_n  # constrained LS, sum(delta) == 0 exactly
    var = np.maximum(sumsq / counts - mean**2, 0.0) * counts / np.maximum(counts - 1, 1)
    return ToothErrorEstimate(
        tooth_errors_rad=delta,
        samples_per_tooth=counts,
        tooth_error_std_rad=np.sqrt(var / counts),
        method="batch",
    )


def _combine_with_prior(own: ToothErrorEstimate, prior: ToothErrorPrior) -> ToothErrorEstimate:
    """Precision-weighted mean of the drive's own estimate and the lined-up prior."""
    corr = circular_correlation(np.asarray(prior.tooth_errors_rad), own.tooth_errors_rad)
    order = np.argsort(corr)[::-1]
    best, runner_up = float(corr[order[0]]), float(corr[order[1]])
    # A ring's pattern is random, so the wrong shifts correlate near 0 +- 1/sqrt(teeth); the
    # right one stands out unless the drive is too short to show its own pattern at all.
    if best < 0.5 or best - runner_up < 0.2:
        return own
    shift = int(order[0])
    prior_delta = np.roll(np.asarray(prior.tooth_errors_rad, dtype=np.float64), -shift)
    prior_var = np.roll(np.asarray(prior.tooth_error_std_rad, dtype=np.float64), -shift) ** 2
    prior_var = prior_var + prior.floor_rad**2
    own_var = np.maximum(own.tooth_error_std_rad**2, 1e-30)
    weight = (1.0 / own_var) / (1.0 / own_var + 1.0 / prior_var)
    delta = weight * own.tooth_errors_rad + (1.0 - weight) * prior_delta
    return replace(
        own,
        tooth_errors_rad=delta - delta.mean(),  # sum(delta) == 0 again (2.39)
        tooth_error_std_rad=np.sqrt(1.0 / (1.0 / own_var + 1.0 / prior_var)),
        prior_shift=shift,
    )


def pool_tooth_errors(
    estimates: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One ring's tooth errors from several drives, each ``(errors, standard errors)`` in rad.

    Drives number the teeth from wherever their log began, so each pattern is first lined up
    with the most precise one by circular correlation; then each tooth is the precision-weighted
    mean. The result is in the most precise drive's numbering.

    Raises
    ------
    ValueError
        If the patterns differ in length or one cannot be lined up with the reference
        (correlation below 0.5): not the same ring, or a wrong tooth count.
    """
    if not estimates:
        raise ValueError("estimates must hold at least one (tooth_errors_rad, tooth_error_std_rad)")
    errors = [check.as_float_1d(e, "tooth_errors_rad", min_length=2) for e, _ in estimates]
    stds = [check.as_float_1d(s, "tooth_error_std_rad", min_length=2) for _, s in estimates]
    if len({e.size for e in errors} | {s.size for s in stds}) != 1:
        raise ValueError("every tooth-error estimate must have the same number of teeth")
    ref = int(np.argmin([np.nanmean(s**2) for s in stds]))
    num = np.zeros(errors[0].size)
    den = np.zeros(errors[0].size)
    for index, (e, s) in enumerate(zip(errors, stds, strict=True)):
        corr = circular_correlation(e, errors[ref])
        shift = int(np.argmax(corr))
        if index != ref and corr[shift] < 0.5:
            raise ValueError(
                f"estimate {index} does not match the tooth-error pattern of estimate {ref} "
                f"(best correlation {corr[shift]:.2f})"
            )
        var = np.maximum(np.nan_to_num(np.roll(s, -shift) ** 2, nan=1.0), 1e-30)
        num += np.roll(e, -shift) / var
        den += 1.0 / var
    delta = num / den
    return delta - delta.mean(), np.sqrt(1.0 / den)


def _recursive_estimate(
    blocks: list[tuple[NDArray[np.float64], int]],
    teeth: int,
    *,
    method: str,
    forgetting: float,
    step: float,
) -> ToothErrorEstimate:
    # Whole revolutions in tooth order; the partial first and last revolution of a segment are
    # left out (at most two revolutions per segment) so every row updates every tooth once.
    rows = []
    for y, first_tooth in blocks:
        skip = (-first_tooth) % teeth  # entries until the first interval of tooth 0
        usable = (y.size - skip) // teeth * teeth
        if usable > 0:
            rows.append(y[skip : skip + usable].reshape(-1, teeth))
    if not rows:
        raise ValueError("t_s has too few valid events: no complete revolution in any segment")
    measurements = -np.concatenate(rows, axis=0)  # each row: one measurement of delta per tooth
    # Imported here: the web pools calibrations' tooth errors with this module and would
    # otherwise load scipy.signal (a second of CPU) at every start.
    import scipy.signal

    if method == "rls":
        # Exponentially weighted mean: theta_n = sum(l^(n-j) m_j) / sum(l^(n-j)), which is what
        # scalar RLS with forgetting l computes from a diffuse start.
        num = scipy.signal.lfilter([1.0], [1.0, -forgetting], measurements, axis=0)
        den = scipy.signal.lfilter([1.0], [1.0, -forgetting], np.ones(measurements.shape[0]))
        history = num / den[:, None]
    else:
        history = scipy.signal.lfilter([step], [1.0, -(1.0 - step)], measurements, axis=0)
    history -= history.mean(axis=1, keepdims=True)  # projection onto sum(delta) == 0
    n_rev = measurements.shape[0]
    return ToothErrorEstimate(
        tooth_errors_rad=history[-1].copy(),
        samples_per_tooth=np.full(teeth, n_rev, dtype=np.int64),
        tooth_error_std_rad=np.full(teeth, np.nan),
        method=method,
        history_rad=history,
    )


def tooth_sequence(values: NDArray[np.float64], first_tooth: int, n: int) -> NDArray[np.float64]:
    """``values[(first_tooth + j) % len(values)]`` for j = 0 .. n-1, by tiling (no index array)."""
    teeth = values.size
    reps = -(-(n + first_tooth) // teeth)
    return np.tile(values, reps)[first_tooth : first_tooth + n]


def corrected_speed_rad_s(
    t_s: NDArray[np.float64],
    tooth_errors_rad: NDArray[np.float64],
    *,
    first_tooth: int = 1,
) -> NDArray[np.float64]:
    """Wheel speed per interval corrected for tooth errors, eq. (2.59).

    Parameters
    ----------
    t_s : ndarray, shape (n_events,)
        Event times of one valid segment, seconds.
    tooth_errors_rad : ndarray, shape (teeth,)
        ``delta_i``; all zeros gives the uncorrected speed ``alpha / dt`` of eq. (2.15).
    first_tooth : int
        Tooth of the first interval (the one ending at event 1 of this array); 1 for a segment that
        starts at input event 0 with no missing teeth.

    Returns
    -------
    ndarray, shape (n_events - 1,)
        ``(alpha + delta) / dt``, rad/s.
    """
    delta = check.as_float_1d(tooth_errors_rad, "tooth_errors_rad", min_length=2)
    t_s = np.asarray(t_s, dtype=np.float64)
    dt = np.diff(t_s)
    if (dt <= 0).any():
        raise ValueError("t_s must be strictly increasing within a segment")
    angle = tooth_sequence(delta, first_tooth % delta.size, dt.size)
    angle += 2 * np.pi / delta.size
    angle /= dt
    return angle


@dataclass(frozen=True)
class FourierSeriesCorrection:
    """Result of `fourier_series_correction`.

    ``harmonics`` are the orders m whose coefficients were estimated, ``cos_coef``/``sin_coef``
    the a_m, b_m of eq. (2.62) for the series of ``-delta`` (radians), and ``speed_rad_s`` the
    corrected speed per interval, eq. (2.65).
    """

    speed_rad_s: NDArray[np.float64]
    harmonics: NDArray[np.int64]
    cos_coef: NDArray[np.float64]
    sin_coef: NDArray[np.float64]


def fourier_series_correction(
    t_s: NDArray[np.float64],
    *,
    teeth: int,
    first_tooth: int = 1,
    band_hz: tuple[float, float] = (30.0, 60.0),
) -> FourierSeriesCorrection:
    """Remove only the tooth-error harmonics that fall into `band_hz`, eqs. (2.60)-(2.65).

    The harmonic set follows the speed: at interval k the order m is removed when
    ``m * omega0_k / (2*pi)`` lies in the band (2.60). Coefficients are estimated by batch least
    squares over the segment for every order that enters the band at some speed in it; they are
    properties of the ring, so one set serves all speeds.

    Parameters
    ----------
    t_s : ndarray, shape (n_events,)
        Event times of one valid segment, seconds.
    teeth : int
    first_tooth : int
        Tooth of the interval ending at event 1 of `t_s`.
    band_hz : (float, float)
        Band to clear of harmonics, Hz.

    Returns
    -------
    FourierSeriesCorrection
    """
    teeth = check.integer_at_least(teeth, "teeth", 2)
    t_s = check.as_float_1d(t_s, "t_s", min_length=teeth + 3)
    low, high = band_hz
    if not 0 < low < high:
        raise ValueError(f"band_hz must satisfy 0 < low < high, got {band_hz!r}")
    dt = np.diff(t_s)
    if (dt <= 0).any():
        raise ValueError("t_s must be strictly increasing within a segment")
    alpha = 2 * np.pi / teeth
    omega_c = alpha / dt  # eq. (2.15)
    omega0 = revolution_speed_rad_s(t_s, teeth=teeth, centred=True)
    ok = np.isfinite(omega0)
    if not ok.any():
        raise ValueError("t_s is shorter than a revolution plus one tooth")
    # Edges without a full revolution take the nearest estimate, for choosing harmonics only.
    idx = np.flatnonzero(ok)
    omega_sel = np.interp(np.arange(omega0.size), idx, omega0[idx])
    rev_hz = omega_sel / (2 * np.pi)
    orders = np.arange(1, teeth // 2 + 1)
    active = (orders[None, :] * rev_hz[:, None] >= low) & (
        orders[None, :] * rev_hz[:, None] <= high
    )
    used = orders[active.any(axis=0)]
    speed = omega_c.copy()
    if used.size == 0:
        return FourierSeriesCorrection(speed, used, np.zeros(0), np.zeros(0))
    k = np.arange(1, t_s.size) + (first_tooth - 1)  # physical tooth numbering of each interval
    phase = 2 * np.pi / teeth * np.outer(k, used)
    regressors = np.concatenate([np.cos(phase), np.sin(phase)], axis=1) / dt[:, None]
    y = omega_c - omega0  # eq. (2.61)
    coef, *_ = np.linalg.lstsq(regressors[ok], y[ok], rcond=None)
    contribution = regressors * coef[None, :]
    mask = np.concatenate([active[:, used - 1], active[:, used - 1]], axis=1)
    speed -= (contribution * mask).sum(axis=1)  # eq. (2.65), only the harmonics in the band
    m = used.size
    fitted = np.asarray(coef, dtype=np.float64)
    return FourierSeriesCorrection(speed, used.astype(np.int64), fitted[:m], fitted[m:])
