"""Seeded simulators: the thesis' test signals and whole test drives with known ground truth.

* `simulate_ar_model`: chapter 4's M1/M2, eq. (4.1): an AR(2) resonance plus a white noise floor.
* `simulate_interpolation_signal`: section 3.5's signal, eqs. (3.21)-(3.25).
* `simulate_drive`: a drive of up to four wheels, from speed profile to raw ABS counters.

The resonance frequency everywhere is the thesis' (4.15): the angle of the resonance's poles,
``f_d = f_0 sqrt(1 - zeta^2)`` for a continuous mode, which does not depend on the sample rate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from app.pipeline import _validation as check
from app.pipeline.resonance import ar2_pole_frequency_hz

# Scenarios name their ABS spec and wheels with these, so they are re-exported from here too.
from app.pipeline.vehicle import TESTVEHICLE_1 as TESTVEHICLE_1
from app.pipeline.vehicle import TESTVEHICLE_2 as TESTVEHICLE_2
from app.pipeline.vehicle import WHEELS as WHEELS
from app.pipeline.vehicle import AbsSpec as AbsSpec


@dataclass(frozen=True)
class ArModel:
    """``A(q) = 1 + a1 q^-1 + a2 q^-2`` driven by unit white noise (lambda_e = 1)."""

    a1: float
    a2: float

    def resonance_hz(self, fs_hz: float) -> float:
        """The pole-angle frequency, eq. (4.15)."""
        return float(ar2_pole_frequency_hz(self.a1, self.a2, fs_hz))


M1 = ArModel(-0.7, 0.93)  # eq. (4.4), normal tire: 45.81 Hz at 240 Hz
M2 = ArModel(-0.85, 0.93)  # eq. (4.5), faulty tire: 42.57 Hz at 240 Hz


def simulate_ar_model(
    model: ArModel,
    *,
    n_samples: int,
    lambda_v: float,
    lambda_e: float = 1.0,
    seed: int | Sequence[int] | np.random.Generator = 0,
) -> NDArray[np.float64]:
    """One realisation of ``y = e / A(q) + v``, eq. (4.1), in steady state.

    `lambda_e` and `lambda_v` are the variances of the driving noise e and the floor v; `seed`
    is anything `numpy.random.default_rng` takes (a sequence keys independent streams).
    """
    n = check.integer_at_least(n_samples, "n_samples", 1)
    if lambda_v < 0 or lambda_e <= 0:
        raise ValueError("lambda_v must be >= 0 and lambda_e > 0")
    rng = np.random.default_rng(seed)
    burn_in = 1000  # poles at radius 0.96 forget their start within a few hundred samples
    e = rng.standard_normal(n + burn_in) * np.sqrt(lambda_e)
    x = scipy.signal.lfilter([1.0], [1.0, model.a1, model.a2], e)[burn_in:]
    return np.asarray(x + np.sqrt(lambda_v) * rng.standard_normal(n))


@dataclass(frozen=True)
class InterpolationSignal:
    """Section 3.5's test case: events ``t_s`` with values ``x``, and the desired signal."""

    t_s: NDArray[np.float64]
    x: NDArray[np.float64]

    @staticmethod
    def desired(t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """``x_d(t) = omega(t) + s(t)``, eq. (3.22) with (3.25)."""
        return 50.0 + 5.0 * np.sin(2 * np.pi * 0.05 * t_s) + np.sin(2 * np.pi * 40.0 * t_s)


def simulate_interpolation_signal(
    *, duration_s: float, teeth: int = 48, noise_variance: float = 1.0, seed: int = 0
) -> InterpolationSignal:
    """Sample eq. (3.21) at the instants of eq. (3.23), ``k alpha = int_0^t omega``, (3.25).

    ``omega(t) = 50 + 5 sin(2 pi 0.05 t)`` has a closed-form integral, so the event instants are
    found by Newton's method on it rather than on a fine grid.
    """
    duration_s = check.positive(duration_s, "duration_s")
    teeth = check.integer_at_least(teeth, "teeth", 2)
    rng = np.random.default_rng(seed)
    alpha = 2 * np.pi / teeth
    w = 2 * np.pi * 0.05

    def angle(t: NDArray[np.float64]) -> NDArray[np.float64]:
        return 50.0 * t + 5.0 / w * (1.0 - np.cos(w * t))

    levels = alpha * np.arange(1, int(angle(np.array(duration_s)) / alpha) + 1)
    t = np.asarray(levels / 50.0, dtype=np.float64)
    for _ in range(30):
        t = t - (angle(t) - levels) / (50.0 + 5.0 * np.sin(w * t))
    x = (
        InterpolationSignal.desired(t)
        + np.sin(2 * np.pi * 90.0 * t)
        + np.sqrt(noise_variance) * rng.standard_normal(t.size)
    )
    return InterpolationSignal(t_s=t, x=x)


# ----------------------------------------------------------------------------------------------
# Whole drives
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Leg:
    """Drive at `speed_kmh` for `duration_s` (reached with the scenario's acceleration)."""

    duration_s: float
    speed_kmh: float


@dataclass(frozen=True)
class WheelSetup:
    """One wheel: pressure (fraction of nominal) at the start and end, tire resonance at nominal.

    The pressure moves linearly from `start_pressure` to `end_pressure` between the times of
    `change_s` (seconds into the drive; the whole drive when None), so a puncture is a short
    change and a slow leak a long one. `radius_offset` is the tire's own rolling-radius deviation
    at nominal pressure (relative; tires of one size differ by a few 0.1 %), a property of the
    vehicle that a calibration learns. `ring_seed` makes the ABS ring's tooth errors a property
    of the wheel rather than of the drive: drives with the same ring seed share one ring, each
    log beginning at a random tooth of it, as real logs do.
    """

    start_pressure: float = 1.0
    end_pressure: float | None = None
    nominal_resonance_hz: float = 45.0
    change_s: tuple[float, float] | None = None
    radius_offset: float = 0.0
    ring_seed: int | None = None

    @property
    def final_pressure(self) -> float:
        return self.start_pressure if self.end_pressure is None else self.end_pressure

    def pressure_at(self, t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pressure fraction at times `t_s` of a drive that ends at ``t_s[-1]``."""
        t_end = float(t_s[-1]) if t_s.size else 0.0
        a, b = self.change_s if self.change_s is not None else (0.0, t_end)
        # A change of zero length is a step (a puncture).
        frac = (t_s >= a).astype(np.float64) if b <= a else np.clip((t_s - a) / (b - a), 0, 1)
        return self.start_pressure + (self.final_pressure - self.start_pressure) * frac


@dataclass(frozen=True)
class Nuisances:
    """What real roads and cars add to a drive; all off by default, `realistic()` turns them on.

    Attributes
    ----------
    resonance_drift_hz : float
        Offset of every tire's resonance on this day (temperature, tire wear, load): the
        "another day" drift, common to all four wheels.
    excitation_change_s : (float, float), optional
        The road surface changes after a random span in this range, seconds; each surface scales
        the road excitation (torsional and vertical) by a log-normal factor.
    excitation_log_sd : float
        Standard deviation of the log of that factor.
    engine_order_rad_s : float
        Amplitude of the engine's 2nd order (4-cylinder firing) in the driven wheels' speed; its
        frequency is 2 x rpm / 60 with rpm from the speed and a five-speed gearbox, so it crosses
        the resonance band at 45-60 km/h in top gear (Table 5.1: engine 10-100 Hz).
    driven_axle : {"front", "rear"}
    imbalance_rad_s : float
        Speed ripple at the wheel's rotation frequency at 80 km/h from an imbalanced wheel; it
        grows with the square of the speed (centrifugal force) and, being periodic in the wheel
        angle, looks like a speed-dependent tooth error (thesis section 6.2).
    curvature_rms_per_m : float
        RMS road curvature. In a curve the outer wheels turn faster by ``track_width / 2 R``,
        which the wheel-radius comparison (5.2) cancels by comparing the two axles.
    track_width_m : float
    traction_slip_per_m_s2 : float
        Longitudinal slip of the driven wheels per m/s^2 of traction (acceleration plus driving
        resistance): both driven wheels turn faster together.
    radius_jitter : float
        Standard deviation of each wheel's relative rolling-radius change from drive to drive
        (load, tire temperature), on top of `WheelSetup.radius_offset`.
    """

    resonance_drift_hz: float = 0.0
    excitation_change_s: tuple[float, float] | None = None
    excitation_log_sd: float = 0.5
    engine_order_rad_s: float = 0.0
    driven_axle: str = "front"
    imbalance_rad_s: float = 0.0
    curvature_rms_per_m: float = 0.0
    track_width_m: float = 1.55
    traction_slip_per_m_s2: float = 0.0
    radius_jitter: float = 0.0

    @classmethod
    def realistic(cls, *, resonance_drift_hz: float = 0.0, driven_axle: str = "front") -> Nuisances:
        """Levels chosen so each nuisance is visible in the data without dominating it."""
        return cls(
            resonance_drift_hz=resonance_drift_hz,
            excitation_change_s=(60.0, 120.0),
            engine_order_rad_s=0.004,
            driven_axle=driven_axle,
            imbalance_rad_s=0.007,
            curvature_rms_per_m=1 / 800,
            traction_slip_per_m_s2=0.002,
            radius_jitter=1e-4,
        )


@dataclass(frozen=True)
class DriveScenario:
    """Everything that defines a simulated drive; the same scenario and seed give the same bytes.

    Attributes
    ----------
    legs : sequence of Leg
        The speed profile; a leg at 0 km/h is a stop. Empty: random legs for `duration_s`.
    duration_s : float
        Length of a random profile (ignored when legs are given).
    speed_range_kmh : (float, float)
        Cruise speeds of a random profile.
    wheels : dict wheel name -> WheelSetup
    abs_spec : AbsSpec
    hz_per_pressure_fraction : float
        Resonance change per unit pressure fraction: 10 Hz means -0.1 Hz per % lost, the
        conservative figure (Figures 5.8-5.10 show a few Hz between 100 % and 70 %).
    hz_per_kmh : float
        Small speed dependence of the resonance around 80 km/h.
    damping_per_s : float
        Decay rate of the torsional mode, 1/s (pole radius exp(-rate / 240) ~ 0.96 at 240 Hz).
    resonance_rms_rad_s : float
        RMS of the torsional vibration in the wheel speed at 80 km/h; grows with speed (road
        excitation) and vanishes at standstill.
    vertical_rms_m : float
        RMS of the vertical tire deflection (mode near 15 Hz), which enters amplitude-modulated
        by the speed, eq. (5.16).
    noise_rms_rad_s : float
        White speed noise (road roughness, drivetrain) on the simulation grid, at 80 km/h.
    tooth_error_rms_fraction : float
        RMS tooth error as a fraction of the tooth angle; every error stays below 1 % (section
        2.2.3).
    missing_tooth_rate : float
        Probability that a tooth event is lost.
    acceleration_m_s2 : float
        Magnitude of accelerations between legs.
    wheel_radius_m : float
    nuisances : Nuisances
        Road, drivetrain and day-to-day effects (none by default).
    sim_rate_hz : float
        Grid on which the continuous wheel speed is simulated (piecewise constant between points).
    """

    legs: Sequence[Leg] = ()
    duration_s: float = 300.0
    speed_range_kmh: tuple[float, float] = (50.0, 110.0)
    wheels: dict[str, WheelSetup] = field(default_factory=lambda: {w: WheelSetup() for w in WHEELS})
    abs_spec: AbsSpec = TESTVEHICLE_1
    hz_per_pressure_fraction: float = 10.0
    hz_per_kmh: float = -0.005
    damping_per_s: float = 10.0
    resonance_rms_rad_s: float = 0.06
    vertical_rms_m: float = 2e-4
    noise_rms_rad_s: float = 0.05
    tooth_error_rms_fraction: float = 0.003
    missing_tooth_rate: float = 0.0
    acceleration_m_s2: float = 1.5
    wheel_radius_m: float = 0.31
    nuisances: Nuisances = field(default_factory=Nuisances)
    sim_rate_hz: float = 2400.0


@dataclass(frozen=True)
class SimulatedWheel:
    """Raw data and ground truth of one wheel.

    Attributes
    ----------
    counter : ndarray of uint64, shape (n_events,)
        What the ABS unit logs: the latched counter at each tooth event.
    event_t_s : ndarray, shape (n_events,)
        True event times, seconds from the start of the drive.
    tooth_errors_rad : ndarray, shape (teeth,)
        True delta_i (convention of `app.pipeline.tooth_errors`, tooth offset 0).
    truth_t_s, resonance_hz, pressure_fraction : ndarray, shape (n_truth,)
        True resonance (pole angle, 4.15) and pressure on a 10 Hz grid.
    missing_events : ndarray of int
        Indices (in the complete event sequence) of the tooth events dropped from `counter`.
    """

    name: str
    counter: NDArray[np.uint64]
    event_t_s: NDArray[np.float64]
    tooth_errors_rad: NDArray[np.float64]
    truth_t_s: NDArray[np.float64]
    resonance_hz: NDArray[np.float64]
    pressure_fraction: NDArray[np.float64]
    missing_events: NDArray[np.int64]

    def resonance_at(self, t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.interp(t_s, self.truth_t_s, self.resonance_hz)


@dataclass(frozen=True)
class SimulatedDrive:
    scenario: DriveScenario
    wheels: dict[str, SimulatedWheel]
    speed_t_s: NDArray[np.float64]
    speed_kmh: NDArray[np.float64]

    def logging_order(self, column: str = "counter") -> tuple[NDArray[np.str_], NDArray[Any]]:
        """Every wheel's tooth events as a logger writes them: one row per event, in time order,
        wheels interleaved. Returns the wheel name of each row and its `column`: "counter" (raw
        ABS counter, int64) or "time_s" (event time, s)."""
        if column not in ("counter", "time_s"):
            raise ValueError(f"column must be counter or time_s, got {column!r}")
        names = np.concatenate([np.full(w.counter.size, n) for n, w in self.wheels.items()])
        values = np.concatenate(
            [
                w.counter.astype(np.int64) if column == "counter" else w.event_t_s
                for w in self.wheels.values()
            ]
        )
        times = np.concatenate([w.event_t_s for w in self.wheels.values()])
        order = np.argsort(times, kind="stable")
        return names[order], values[order]


def speed_profile_kmh(
    scenario: DriveScenario, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vehicle speed on the simulation grid: legs joined by constant accelerations."""
    legs = list(scenario.legs)
    if not legs:
        remaining = check.positive(scenario.duration_s, "duration_s")
        low, high = scenario.speed_range_kmh
        while remaining > 0:
            leg_s = min(float(rng.uniform(30.0, 120.0)), remaining)
            legs.append(Leg(leg_s, float(rng.uniform(low, high))))
            remaining -= leg_s
    for i, leg in enumerate(legs):
        if leg.duration_s <= 0 or leg.speed_kmh < 0:
            raise ValueError(f"legs[{i}] needs duration_s > 0 and speed_kmh >= 0, got {leg}")
    fs = scenario.sim_rate_hz
    edges = np.round(np.cumsum([0.0] + [leg.duration_s for leg in legs]) * fs).astype(int)
    n = int(edges[-1])
    # Rate-limit the steps between legs to the acceleration, so speed is continuous.
    step_kmh = scenario.acceleration_m_s2 * 3.6 / fs
    speed = np.empty(n)
    current = legs[0].speed_kmh
    for leg, a, b in zip(legs, edges[:-1], edges[1:], strict=True):
        if b <= a:
            continue
        change = leg.speed_kmh - current
        k = np.arange(1, b - a + 1)
        speed[a:b] = current + np.sign(change) * np.minimum(k * step_kmh, abs(change))
        current = float(speed[b - 1])
    return np.arange(n) / fs, speed


def _tooth_errors(teeth: int, rms_fraction: float, rng: np.random.Generator) -> NDArray[np.float64]:
    alpha = 2 * np.pi / teeth
    delta = rng.standard_normal(teeth) * rms_fraction * alpha
    delta -= delta.mean()
    limit = 0.0095 * alpha  # section 2.2.3: |delta_i| < alpha / 100
    peak = np.abs(delta).max()
    if peak > limit:
        delta *= limit / peak
    return delta - delta.mean()


def _time_varying_resonance(
    freq_hz: NDArray[np.float64], rate_per_s: float, fs: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Unit-variance AR(2) with poles ``exp((-rate +- i 2 pi f(t)) / fs)``, f varying slowly.

    Coefficients are updated once per block of 0.1 s with the filter state carried across, which
    is exact for a piecewise-constant f and smooth enough for a tire that deflates over minutes.
    """
    n = freq_hz.size
    out = np.empty(n)
    radius = np.exp(-rate_per_s / fs)
    block = max(int(0.1 * fs), 1)
    zi = np.zeros(2)
    noise = rng.standard_normal(n)
    for a in range(0, n, block):
        b = min(a + block, n)
        theta = 2 * np.pi * float(freq_hz[a]) / fs
        den = [1.0, -2 * radius * np.cos(theta), radius * radius]
        # Scale so the stationary variance is 1 whatever f: var = (1 + r^2) / ((1 - r^2) |...|).
        a1, a2 = den[1], den[2]
        var = (1 + a2) / ((1 - a2) * ((1 + a2) ** 2 - a1 * a1))
        seg, zi = scipy.signal.lfilter([1.0 / np.sqrt(var)], den, noise[a:b], zi=zi)
        out[a:b] = seg
    return out


@dataclass(frozen=True)
class _RoadEffects:
    """The parts of `Nuisances` that every wheel of the car shares: the road surface, curves,
    traction and the engine speed, on the simulation grid."""

    excitation: NDArray[np.float64]
    curvature_per_m: NDArray[np.float64]
    slip: NDArray[np.float64]
    engine_hz: NDArray[np.float64]

    @classmethod
    def simulate(
        cls,
        t: NDArray[np.float64],
        speed_kmh: NDArray[np.float64],
        nuisances: Nuisances,
        rng: np.random.Generator,
    ) -> _RoadEffects:
        n = t.size
        fs = 1.0 / (t[1] - t[0]) if n > 1 else 1.0
        excitation = np.ones(n)
        if nuisances.excitation_change_s is not None:
            low, high = nuisances.excitation_change_s
            edges = [0.0]
            while edges[-1] < t[-1]:
                edges.append(edges[-1] + float(rng.uniform(low, high)))
            levels = np.exp(nuisances.excitation_log_sd * rng.standard_normal(len(edges)))
            levels /= np.exp(nuisances.excitation_log_sd**2 / 2)  # mean level 1
            step = levels[np.searchsorted(edges, t, side="right") - 1]
            # A new surface takes a couple of seconds to reach all four wheels.
            excitation = _smooth(step, fs, 2.0)
        curvature = np.zeros(n)
        if nuisances.curvature_rms_per_m > 0:
            # Curves last ~15 s: AR(1) on a coarse 1 Hz grid, interpolated.
            coarse_t = np.arange(0.0, t[-1] + 2.0, 1.0)
            a = np.exp(-1.0 / 15.0)
            e = rng.standard_normal(coarse_t.size) * np.sqrt(1 - a * a)
            k = scipy.signal.lfilter([1.0], [1.0, -a], e, zi=[rng.standard_normal() * a])[0]
            curvature = np.interp(t, coarse_t, k * nuisances.curvature_rms_per_m)
        slip = np.zeros(n)
        if nuisances.traction_slip_per_m_s2 > 0:
            v = speed_kmh / 3.6
            accel = np.gradient(_smooth(v, fs, 0.5), 1.0 / fs) if n > 1 else np.zeros(n)
            resistance = 6e-4 * v * v  # rolling and air resistance, ~0.3 m/s^2 at 80 km/h
            slip = nuisances.traction_slip_per_m_s2 * (accel + resistance) * (v > 0.5)
        # rpm per km/h of a five-speed gearbox; the highest gear that keeps >= 1300 rpm.
        ratios = np.array([110.0, 62.0, 42.0, 32.0, 26.0])
        rpm_all = speed_kmh[:, None] * ratios[None, :]
        usable = rpm_all >= 1300.0
        gear = np.where(usable.any(axis=1), 4 - np.argmax(usable[:, ::-1], axis=1), 0)
        rpm = np.maximum(rpm_all[np.arange(n), gear], 800.0)  # idle when (nearly) stopped
        return cls(excitation, curvature, slip, 2.0 * rpm / 60.0)

    def speed_factor(self, wheel: str, nuisances: Nuisances) -> NDArray[np.float64] | float:
        """Multiplier of a wheel's speed from curves (left/right) and traction slip (driven)."""
        factor: NDArray[np.float64] | float = 1.0
        if nuisances.curvature_rms_per_m > 0:
            side = -1.0 if wheel.endswith("L") else 1.0  # positive curvature: a left turn
            factor = 1.0 + side * self.curvature_per_m * nuisances.track_width_m / 2
        if nuisances.traction_slip_per_m_s2 > 0 and _driven(wheel, nuisances):
            factor = factor * (1.0 + self.slip)
        return factor

    def drivetrain_ripple(
        self,
        wheel: str,
        omega0: NDArray[np.float64],
        nuisances: Nuisances,
        rng: np.random.Generator,
        fs: float,
    ) -> NDArray[np.float64]:
        """Engine order on driven wheels plus wheel imbalance, rad/s."""
        ripple = np.zeros(omega0.size)
        if nuisances.engine_order_rad_s > 0 and _driven(wheel, nuisances):
            phase = 2 * np.pi * np.cumsum(self.engine_hz) / fs + rng.uniform(0, 2 * np.pi)
            ripple += nuisances.engine_order_rad_s * np.sin(phase) * (omega0 > 0.5)
        if nuisances.imbalance_rad_s > 0:
            amplitude = nuisances.imbalance_rad_s * float(rng.uniform(0.3, 1.0))
            wheel_angle = np.cumsum(omega0) / fs + rng.uniform(0, 2 * np.pi)
            ripple += amplitude * (omega0 / (80 / 3.6 / 0.31)) ** 2 * np.sin(wheel_angle)
        return ripple


def _driven(wheel: str, nuisances: Nuisances) -> bool:
    return wheel.startswith("F") == (nuisances.driven_axle == "front")


def _smooth(x: NDArray[np.float64], fs: float, seconds: float) -> NDArray[np.float64]:
    """Moving average over `seconds` (edges held)."""
    width = max(int(seconds * fs), 1)
    if width == 1 or x.size < 2:
        return x
    padded = np.concatenate((np.full(width // 2, x[0]), x, np.full(width - width // 2 - 1, x[-1])))
    c = np.concatenate(([0.0], np.cumsum(padded)))
    return (c[width:] - c[:-width]) / width


def simulate_drive(scenario: DriveScenario | None = None, *, seed: int = 0) -> SimulatedDrive:
    """Simulate a drive: speed profile, wheel vibrations, tooth events, ABS counters, truth.

    Per wheel, on a grid of `sim_rate_hz`:
    ``omega(t) = v(t)/r - v(t)/r^2 delta_r(t) + s(t) + e(t)`` (eq. 5.16 plus noise), where s is the
    torsional resonance whose pole angle is ``f_nom + k_p (p(t) - 1) + k_v (v - 80 km/h)``; the
    wheel angle is its integral, and tooth event k happens when the angle reaches
    ``sum_{j<=k} (alpha + delta_{j mod L})`` (eq. 2.26). Event times are then quantized by the
    counter clock (2.16) and wrapped to `counter_bits` (2.23). Vibrations scale with speed, so a
    stopped wheel is still.
    """
    scenario = scenario or DriveScenario()
    if not scenario.wheels:
        raise ValueError("scenario.wheels must name at least one wheel")
    for name in scenario.wheels:
        if name not in WHEELS:
            raise ValueError(f"unknown wheel {name!r}; wheels are {', '.join(WHEELS)}")
    nuisances = scenario.nuisances
    if nuisances.driven_axle not in ("front", "rear"):
        raise ValueError(
            f"nuisances.driven_axle must be front or rear, got {nuisances.driven_axle!r}"
        )
    spec = scenario.abs_spec
    rng = np.random.default_rng(seed)
    t, speed_kmh = speed_profile_kmh(scenario, rng)
    fs = scenario.sim_rate_hz
    v = speed_kmh / 3.6
    # Nuisances draw from streams of their own, so a scenario without them keeps its bytes.
    road = _RoadEffects.simulate(t, speed_kmh, nuisances, np.random.default_rng([seed, 999]))
    excitation = speed_kmh / 80.0 * road.excitation  # grows with speed, zero at standstill
    alpha = 2 * np.pi / spec.teeth
    truth_step = max(int(fs / 10), 1)
    wheels: dict[str, SimulatedWheel] = {}
    for index, (name, setup) in enumerate(scenario.wheels.items()):
        wheel_rng = np.random.default_rng([seed, index])
        nuisance_rng = np.random.default_rng([seed, 1000 + index])
        pressure = setup.pressure_at(t)
        f_res = (
            setup.nominal_resonance_hz
            + nuisances.resonance_drift_hz
            + scenario.hz_per_pressure_fraction * (pressure - 1.0)
            + scenario.hz_per_kmh * (speed_kmh - 80.0)
        )
        # A softer tire also rolls on a slightly smaller radius (the wheel-radius effect, 5.1).
        jitter = nuisances.radius_jitter * float(nuisance_rng.standard_normal())
        radius = (
            scenario.wheel_radius_m
            * (1.0 + setup.radius_offset + jitter)
            * (1.0 - 0.01 * (1.0 - pressure))
        )
        omega0 = v / radius * road.speed_factor(name, nuisances)
        torsional = (
            scenario.resonance_rms_rad_s
            * excitation
            * _time_varying_resonance(f_res, scenario.damping_per_s, fs, wheel_rng)
        )
        vertical = scenario.vertical_rms_m * _time_varying_resonance(
            np.full(t.size, 15.0), 30.0, fs, wheel_rng
        )
        omega = omega0 - omega0 / radius * vertical * excitation + torsional
        omega += scenario.noise_rms_rad_s * excitation * wheel_rng.standard_normal(t.size)
        omega += road.drivetrain_ripple(name, omega0, nuisances, nuisance_rng, fs)
        np.maximum(omega, 0.0, out=omega)  # a wheel does not turn backwards on its own
        angle = np.empty(t.size + 1)
        angle[0] = 0.0
        np.cumsum(omega / fs, out=angle[1:])
        delta = _tooth_errors(spec.teeth, scenario.tooth_error_rms_fraction, wheel_rng)
        if setup.ring_seed is not None:
            ring = _tooth_errors(
                spec.teeth,
                scenario.tooth_error_rms_fraction,
                np.random.default_rng([setup.ring_seed, 77]),
            )
            delta = np.roll(ring, -int(nuisance_rng.integers(spec.teeth)))
        start_angle = float(wheel_rng.uniform(0, alpha))
        n_events = int((angle[-1] - start_angle) / alpha * 0.999)
        k = np.arange(n_events)
        # Angle of event k: start + sum over intervals 1..k of (alpha + delta[j % L]).
        levels = (
            start_angle + alpha * k + np.concatenate(([0.0], np.cumsum(delta[k[1:] % spec.teeth])))
        )
        cell = np.searchsorted(angle, levels, side="right") - 1
        cell = np.clip(cell, 0, t.size - 1)
        within = (levels - angle[cell]) / np.maximum(angle[cell + 1] - angle[cell], 1e-300)
        event_t = (cell + np.clip(within, 0.0, 1.0)) / fs
        missing = np.flatnonzero(wheel_rng.random(n_events) < scenario.missing_tooth_rate)
        missing = missing[(missing > 0) & (missing < n_events - 1)]
        kept_t = np.delete(event_t, missing)
        clock_offset = float(wheel_rng.uniform(0, 2**spec.counter_bits))
        ticks = np.floor(kept_t / spec.clock_period_s + clock_offset).astype(np.uint64)
        counter = ticks & np.uint64((1 << spec.counter_bits) - 1)
        wheels[name] = SimulatedWheel(
            name=name,
            counter=counter,
            event_t_s=kept_t,
            tooth_errors_rad=delta,
            truth_t_s=t[::truth_step].copy(),
            resonance_hz=f_res[::truth_step].copy(),
            pressure_fraction=pressure[::truth_step].copy(),
            missing_events=missing.astype(np.int64),
        )
    return SimulatedDrive(
        scenario=scenario,
        wheels=wheels,
        speed_t_s=t[::truth_step].copy(),
        speed_kmh=speed_kmh[::truth_step].copy(),
    )
