"""What the pressure judgement reads of a processed drive: each wheel's resonance track and
speed profile, and the wheel-radius comparison of eq. (5.2) computed from the profiles.

Both learning a nominal (`app.pipeline.nominal`) and judging against it
(`app.pipeline.detection`) read drives in this form.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.pipeline.vehicle import WHEELS

# The sign with which each wheel's loss moves eq. (5.2)'s eps: a soft FL or RR raises it.
RADIUS_SIGN = {"FL": 1.0, "FR": -1.0, "RL": -1.0, "RR": 1.0}


@dataclass(frozen=True)
class WheelTrack:
    """What the judgement reads of one wheel of one drive (all stored by the worker).

    Attributes
    ----------
    t_s, resonance_hz, std_hz, speed_rad_s : ndarray, shape (n,)
        The resonance track: window centres (s since the drive's start), estimates, their
        standard errors and the mean wheel speed of each window.
    profile_t_s, profile_speed_rad_s : ndarray, shape (m,)
        The wheel's speed profile (10 Hz, valid driving only), for the wheel-radius indicator.
    bandwidth_hz : ndarray, shape (n,) or (0,)
        Each estimate's fitted half-power bandwidth, the tire's damping: a property of the tire
        type, which the change finder compares (`app.pipeline.changes`); empty when unknown.
    """

    t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    std_hz: NDArray[np.float64]
    speed_rad_s: NDArray[np.float64]
    profile_t_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    profile_speed_rad_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    bandwidth_hz: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = np.asarray(self.t_s).size
        for name in ("resonance_hz", "std_hz", "speed_rad_s"):
            if np.asarray(getattr(self, name)).size != n:
                raise ValueError(f"WheelTrack.{name} must have as many entries as t_s ({n})")
        if np.asarray(self.bandwidth_hz).size not in (0, n):
            raise ValueError(f"WheelTrack.bandwidth_hz must be empty or have {n} entries")
        if np.asarray(self.profile_t_s).size != np.asarray(self.profile_speed_rad_s).size:
            raise ValueError("WheelTrack.profile_t_s and profile_speed_rad_s differ in length")

    @property
    def end_s(self) -> float:
        ends = [float(self.t_s[-1]) if self.t_s.size else 0.0]
        if self.profile_t_s.size:
            ends.append(float(self.profile_t_s[-1]))
        return max(ends)


DriveTracks = Mapping[str, WheelTrack]


def radius_epsilon(
    drive: DriveTracks, *, block_s: float = 2.0, min_speed_rad_s: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. (5.2) per block of `block_s`: ``w_FL / w_FR - w_RL / w_RR`` from mean wheel speeds.

    Returns block centres (s) and eps, for blocks that all four wheels cover fully (a profile
    sample every 0.1 s) at `min_speed_rad_s` or faster; empty arrays without all four wheels.
    """
    if any(w not in drive or drive[w].profile_t_s.size == 0 for w in WHEELS):
        return np.zeros(0), np.zeros(0)
    end = min(drive[w].profile_t_s[-1] for w in WHEELS)
    n_blocks = int(end // block_s) + 1  # a partial last block fails the coverage test below
    if n_blocks <= 0:
        return np.zeros(0), np.zeros(0)
    means = np.empty((4, n_blocks))
    full = np.ones(n_blocks, dtype=bool)
    for i, w in enumerate(WHEELS):
        t = drive[w].profile_t_s
        b = np.floor(t / block_s).astype(np.int64)
        inside = b < n_blocks
        counts = np.bincount(b[inside], minlength=n_blocks)
        sums = np.bincount(
            b[inside], weights=drive[w].profile_speed_rad_s[inside], minlength=n_blocks
        )
        step = float(np.median(np.diff(t))) if t.size > 1 else block_s
        full &= counts >= 0.9 * block_s / step
        means[i] = sums / np.maximum(counts, 1)
    full &= means.min(axis=0) >= max(min_speed_rad_s, 1e-6)
    fl, fr, rl, rr = means[:, full]
    t_s = np.asarray((np.flatnonzero(full) + 0.5) * block_s, dtype=np.float64)
    return t_s, fl / fr - rl / rr
