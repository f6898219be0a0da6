"""Down-sampling that keeps only the resonance band, Algorithm 4.2.

At 240 Hz the band [30, 60] Hz is isolated and moved to [0, 30] Hz at 60 Hz by
low-pass + decimate-by-2, high-pass + decimate-by-2 (which folds the band backwards, eq. 4.25),
then multiplying by (-1)^k, which shifts the spectrum by half the new rate and undoes the fold
(eqs. 4.26-4.27). A resonance at f ends up at ``f - fs/8`` (eq. 4.28; 30 Hz at 240 Hz), so an
estimate made on the down-sampled signal maps back with ``+ fs/8`` (eq. 5.23).

Nothing here assumes 240 Hz: for any rate the kept band is [fs/8, fs/4].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check


@dataclass(frozen=True)
class BandSignal:
    """A down-sampled signal whose frequency f corresponds to ``f + offset_hz`` originally."""

    values: NDArray[np.float64]
    fs_hz: float
    offset_hz: float


def downsample_band(y: NDArray[np.float64], *, fs_hz: float, filter_order: int = 2) -> BandSignal:
    """Algorithm 4.2: keep [fs/8, fs/4], return it at fs/4 with the spectrum un-reversed.

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
        Uniformly sampled signal.
    fs_hz : float
        Its sample rate, Hz (240 in the thesis).
    filter_order : int
        Order of the Butterworth low-pass (step 1) and high-pass (step 3), both with normalised
        cut-off 0.5; the thesis uses 2 (Example 4.5). They are causal, as on the ECU.

    Returns
    -------
    BandSignal
        ``fs_hz / 4`` samples per second, ``offset_hz = fs_hz / 8``.
    """
    x = check.as_float_1d(y, "y", min_length=8)
    fs_hz = check.positive(fs_hz, "fs_hz")
    order = check.integer_at_least(filter_order, "filter_order", 1)
    low = scipy.signal.butter(order, 0.5, btype="lowpass", output="sos")
    high = scipy.signal.butter(order, 0.5, btype="highpass", output="sos")
    half = scipy.signal.sosfilt(low, x)[::2]  # steps 1-2: remove > fs/4, now at fs/2
    quarter = scipy.signal.sosfilt(high, half)[::2]  # steps 3-4: remove < fs/8, band folds
    quarter[1::2] *= -1.0  # step 5: (-1)^k reverses the folded spectrum
    return BandSignal(values=quarter, fs_hz=fs_hz / 4, offset_hz=fs_hz / 8)
