"""Exact event times for tests: a ring with known tooth errors on a known speed profile."""

import numpy as np


def ring_errors(teeth: int, rms_fraction: float = 0.003, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    delta = rng.standard_normal(teeth) * rms_fraction * 2 * np.pi / teeth
    return delta - delta.mean()


def event_times_constant_speed(
    omega_rad_s: float, n_events: int, delta: np.ndarray, t0: float = 0.0
) -> np.ndarray:
    """Times of events 0..n-1; interval k (ending at event k) spans alpha + delta[k % L]."""
    teeth = delta.size
    k = np.arange(1, n_events)
    angle = np.concatenate(([0.0], np.cumsum(2 * np.pi / teeth + delta[k % teeth])))
    return t0 + angle / omega_rad_s


def event_times_constant_acceleration(
    omega0_rad_s: float, accel_rad_s2: float, n_events: int, delta: np.ndarray
) -> np.ndarray:
    """Times where ``omega0 t + a t^2 / 2`` reaches each event angle (closed form)."""
    teeth = delta.size
    k = np.arange(1, n_events)
    angle = np.concatenate(([0.0], np.cumsum(2 * np.pi / teeth + delta[k % teeth])))
    if accel_rad_s2 == 0:
        return angle / omega0_rad_s
    return (-omega0_rad_s + np.sqrt(omega0_rad_s**2 + 2 * accel_rad_s2 * angle)) / accel_rad_s2
