"""Resonance tracks like the pipeline's, for the tests of the pressure judgement: four wheels at
known nominals with the estimator's correlated noise, a speed profile, and shifts per wheel."""

import numpy as np

from app.pipeline.nominal import learn_nominal
from app.pipeline.tracks import WheelTrack
from app.pipeline.vehicle import WHEELS

RADIUS_M = 0.31
NOMINAL = {"FL": 45.2, "FR": 44.9, "RL": 45.5, "RR": 45.0}
BANDWIDTH_HZ = 3.3  # the pipeline's reading of the simulator's damping of 10 /s


def kmh_to_rad_s(v_kmh):
    return np.asarray(v_kmh, dtype=float) / 3.6 / RADIUS_M


def track(
    f_hz,
    seconds=300.0,
    seed=0,
    std_hz=0.2,
    speed_kmh=80.0,
    speed_factor=1.0,
    block_s=2.0,
    window=5,
    bandwidth_hz=BANDWIDTH_HZ,
):
    """A track like the pipeline's: one estimate per 2-s block, each the mean of the window's
    5 blocks (so neighbours share 4/5 of their noise), with its standard error; a bandwidth per
    estimate scattering by 15 % (as the pipeline's do, docs/detection.md); and a 10 Hz speed
    profile. `f_hz` and `speed_kmh` may be functions of time."""
    rng = np.random.default_rng(seed)
    n = int(seconds / block_s)
    t = (np.arange(n) + 0.5) * block_s
    blocks = rng.normal(0.0, std_hz * np.sqrt(window), n + window - 1)
    noise = np.convolve(blocks, np.ones(window) / window, mode="valid")
    v = speed_kmh(t) if callable(speed_kmh) else np.full(n, speed_kmh)
    f = (f_hz(t) if callable(f_hz) else np.full(n, f_hz)) + noise
    profile_t = np.arange(0.05, seconds, 0.1)
    profile_v = speed_kmh(profile_t) if callable(speed_kmh) else np.full(profile_t.size, speed_kmh)
    return WheelTrack(
        t_s=t,
        resonance_hz=f,
        std_hz=np.full(n, std_hz),
        speed_rad_s=kmh_to_rad_s(v),
        profile_t_s=profile_t,
        profile_speed_rad_s=kmh_to_rad_s(profile_v) * speed_factor,
        bandwidth_hz=bandwidth_hz * (1.0 + 0.15 * rng.standard_normal(n)),
    )


def drive(seed=0, shift=None, drift=0.0, seconds=300.0, slope=-0.005, speed_kmh=None, **kw):
    """Four wheels at their nominal (+ the day's drift, + a speed slope), `shift` per wheel;
    `bandwidth_hz` may be one for all wheels or a dict per wheel."""
    shift = shift or {}
    speed = speed_kmh or (lambda t: 80 + 25 * np.sin(2 * np.pi * t / 200))
    out = {}
    for i, wheel in enumerate(WHEELS):
        base = NOMINAL[wheel] + drift

        def f(t, base=base, wheel=wheel):
            s = shift.get(wheel, 0.0)
            change = s(t) if callable(s) else s
            v = speed(t) if callable(speed) else speed
            return base + slope * (v - 80) + change

        own = dict(kw)
        if isinstance(own.get("bandwidth_hz"), dict):
            own["bandwidth_hz"] = own["bandwidth_hz"].get(wheel, BANDWIDTH_HZ)
        out[wheel] = track(f, seconds=seconds, seed=seed * 10 + i, speed_kmh=speed, **own)
    return out


def learned_nominal():
    """The nominal learned from one 5-min drive of `drive(seed=1)`."""
    return learn_nominal([drive(seed=1)], names=["drive 1"], rolling_radius_m=RADIUS_M)
