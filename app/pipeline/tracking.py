"""A resonance track over a whole drive: an estimate every block of valid driving.

Each valid segment's corrected wheel speed (uniform, `fs_hz`) is high-passed once, cut into
blocks of `block_s` (2 s), and each block's periodogram kept on the resonance band. The estimate
at a block averages the periodograms of the valid blocks within ``window_s`` around it (Bartlett's
method; blocks may come from neighbouring segments across a short stop) and fits the `auto`
resonance-plus-floor model to the average. Averaging K periodograms before fitting is the Whittle
likelihood of the K blocks together, so the Fisher information, and with it each estimate's
standard error, scales with K.

This replaces the thesis' per-sample RLS (section 5.3.2), which needs ~30 s to settle and whose
estimate is biased towards 45 Hz; that one remains available as `rls_ar2_track`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.interpolation import UniformSignal
from app.pipeline.whittle import (
    DEFAULT_BAND_HZ,
    SHAPES,
    HighPass,
    SpectrumFit,
    fit_resonance_spectra,
)


@dataclass(frozen=True)
class TrackConfig:
    """Resolution of the resonance track.

    Attributes
    ----------
    band_hz : (float, float)
        Where the torsional resonance is looked for (Table 5.1: 40-50 Hz, with margin).
    block_s : float
        Spacing of the estimates, and the length of each periodogram, seconds.
    window_s : float
        Span of driving averaged into one estimate, seconds. Longer is steadier and slower to
        follow a deflation.
    shape : {"continuous", "discrete"}
        Resonance shape fitted (see `fit_resonance_spectra`); a tire is a continuous mode.
    min_bandwidth_hz : float
        Narrower fitted peaks are lines, not a tire, and are left out of the track. A tire's
        torsional mode is heavily damped (pole radius ~0.96 at 240 Hz, section 5.2: a half-power
        width of ~3 Hz); a tooth-error harmonic at steady speed, or an engine order, is as narrow
        as the 2-s periodogram lets it be (fitted widths of 0.01-0.3 Hz). A ring declared with
        the wrong tooth count leaves its harmonics in the corrected speed, and without this
        check they read as a steady, plausible resonance.
    """

    band_hz: tuple[float, float] = DEFAULT_BAND_HZ
    block_s: float = 2.0
    window_s: float = 10.0
    shape: str = "continuous"
    min_bandwidth_hz: float = 1.0

    def __post_init__(self) -> None:
        check.positive(self.block_s, "block_s")
        if self.min_bandwidth_hz < 0:
            raise ValueError(f"min_bandwidth_hz must be >= 0, got {self.min_bandwidth_hz}")
        check.choice(self.shape, "shape", SHAPES)
        if self.window_s < self.block_s:
            raise ValueError(f"window_s must be >= block_s, got {self.window_s} < {self.block_s}")


@dataclass(frozen=True)
class ResonanceTrack:
    """Estimates at block centres, seconds on the drive's time axis.

    `bandwidth_hz` is each fitted peak's half-power width (decay rate / pi); `n_lines` counts
    the windows whose fit converged on a peak narrower than `TrackConfig.min_bandwidth_hz`,
    which are not in the track.
    """

    t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    std_hz: NDArray[np.float64]
    speed_rad_s: NDArray[np.float64]
    n_blocks: NDArray[np.int64]
    bandwidth_hz: NDArray[np.float64]
    n_lines: int = 0

    @classmethod
    def empty(cls) -> ResonanceTrack:
        z = np.zeros(0)
        return cls(z, z, z, z, np.zeros(0, dtype=np.int64), z)


def resonance_track(
    signals: Sequence[UniformSignal],
    *,
    config: TrackConfig | None = None,
    min_speed_rad_s: float = 0.0,
    input_gain: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> ResonanceTrack:
    """Resonance estimates every `block_s` of valid driving, with standard errors.

    Parameters
    ----------
    signals : sequence of UniformSignal
        Corrected wheel speed of each valid segment, rad/s, all at the same rate, in time order.
    config : TrackConfig, optional
    min_speed_rad_s : float
        Blocks whose mean speed is lower are skipped (too few tooth events per output sample).
    input_gain : callable, optional
        Power response of whatever produced `signals` (the interpolation), as a function of
        frequency in Hz; divided out in the fit.

    Returns
    -------
    ResonanceTrack
    """
    config = config or TrackConfig()
    if not signals:
        return ResonanceTrack.empty()
    fs_hz = signals[0].fs_hz
    if any(s.fs_hz != fs_hz for s in signals):
        raise ValueError("signals must share one sample rate")
    band = check.band(config.band_hz, fs_hz, "config.band_hz")
    block = round(config.block_s * fs_hz)
    freqs = np.asarray(np.fft.rfftfreq(block, 1.0 / fs_hz), dtype=np.float64)
    inside = np.flatnonzero((freqs >= band[0]) & (freqs <= band[1]))
    if inside.size < 8:
        raise ValueError("config.block_s is too short to resolve config.band_hz")
    highpass = HighPass.for_band(band, fs_hz)

    powers, centres, speeds = [], [], []
    for sig in signals:
        n_blocks = sig.values.size // block
        if n_blocks == 0:
            continue
        x = sig.values[: n_blocks * block]
        finite = np.isfinite(x)
        if not finite.all():
            # Isolated grid points without events in the kernel's reach; bridge them for the
            # filter, and leave their blocks out below.
            idx = np.flatnonzero(finite)
            x = np.interp(np.arange(x.size), idx, x[idx])
        block_ok = finite.reshape(n_blocks, block).all(axis=1)
        speed = x.reshape(n_blocks, block).mean(axis=1)
        filtered = highpass.apply(x - speed.mean()).reshape(n_blocks, block)
        spectrum = np.fft.rfft(filtered, axis=1)[:, inside]
        power = (spectrum.real**2 + spectrum.imag**2) / block
        keep = block_ok & (speed >= min_speed_rad_s)
        powers.append(power[keep])
        centres.append((sig.t0_s + (np.arange(n_blocks) + 0.5) * config.block_s)[keep])
        speeds.append(speed[keep])
    if not powers or sum(p.shape[0] for p in powers) == 0:
        return ResonanceTrack.empty()
    power = np.concatenate(powers)
    t = np.concatenate(centres)
    speed = np.concatenate(speeds)

    half = (config.window_s - config.block_s) / 2 + 1e-9
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    cumulative = np.vstack([np.zeros(power.shape[1]), np.cumsum(power, axis=0)])
    count = hi - lo
    mean_power = (cumulative[hi] - cumulative[lo]) / count[:, None]
    cum_speed = np.concatenate(([0.0], np.cumsum(speed)))
    window_speed = (cum_speed[hi] - cum_speed[lo]) / count

    gain = highpass.power_gain(freqs[inside])
    if input_gain is not None:
        gain = gain * input_gain(freqs[inside])
    fit = _fit_windows(mean_power, freqs[inside], fs_hz, gain, count, config)
    bandwidth = -np.log(fit.pole_radius) * fs_hz / np.pi
    line = fit.converged & (bandwidth < config.min_bandwidth_hz)
    ok = fit.converged & ~line
    return ResonanceTrack(
        t_s=t[ok],
        resonance_hz=fit.resonance_hz[ok],
        std_hz=fit.std_hz[ok],
        speed_rad_s=window_speed[ok],
        n_blocks=count[ok].astype(np.int64),
        bandwidth_hz=bandwidth[ok],
        n_lines=int(line.sum()),
    )


def _fit_windows(
    power: NDArray[np.float64],
    freqs_hz: NDArray[np.float64],
    fs_hz: float,
    gain: NDArray[np.float64],
    count: NDArray[np.int64],
    config: TrackConfig,
) -> SpectrumFit:
    """Fit every window, most of them warm-started from a neighbour.

    Windows overlap by all but one block, so a neighbour's solution is a far better start than
    one read off the noisy spectrum: every `stride`-th window (no overlap between them) is fitted
    cold, the rest start from the nearest of those. Any warm fit that fails is refitted cold.
    """
    n = power.shape[0]
    stride = max(round(config.window_s / config.block_s), 1)
    fit = partial(
        fit_resonance_spectra, freqs_hz=freqs_hz, fs_hz=fs_hz, gain=gain, shape=config.shape
    )
    averaged = count.astype(np.float64)
    anchors = np.arange(0, n, stride)
    cold = fit(power[anchors], n_averaged=averaged[anchors])
    nearest = np.clip(np.rint(np.arange(n) / stride).astype(np.int64), 0, anchors.size - 1)
    fallback = np.flatnonzero(~cold.converged)
    start = cold.params[nearest]
    if fallback.size:
        # An anchor that failed is no start: use the closest anchor that converged, if any.
        good = np.flatnonzero(cold.converged)
        if good.size:
            pick = good[np.abs(good[None, :] - nearest[:, None]).argmin(axis=1)]
            start = cold.params[pick]
    warm = fit(power, n_averaged=averaged, start=start)
    retry = np.flatnonzero(~warm.converged)
    if retry.size == 0:
        return warm
    again = fit(power[retry], n_averaged=averaged[retry])
    fields = {}
    for name in SpectrumFit.__dataclass_fields__:
        merged = np.array(getattr(warm, name), copy=True)
        merged[retry] = getattr(again, name)
        fields[name] = merged
    return SpectrumFit(**fields)
