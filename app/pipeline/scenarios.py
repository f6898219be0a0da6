"""Detection scenarios on simulated vehicles: calibration drives, nominal days and pressure losses.

A `SimVehicle` fixes what belongs to the car rather than to a drive: the ABS spec, each tire's
nominal resonance and rolling-radius offset, each wheel's toothed ring and the driven axle.
A `Scenario` says what happens on one drive: which tires lose how much and when, the speeds,
stops, and the day's drift. Everything uses `Nuisances.realistic()` (road surfaces, engine
orders, imbalance, curves, slip) and the conservative sensitivity of -0.1 Hz per % of pressure.
The detection benchmark, the tests and the demo fleet all draw from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from app.pipeline.simulate import DriveScenario, Leg, Nuisances, WheelSetup
from app.pipeline.vehicle import TESTVEHICLE_1, TESTVEHICLE_2, WHEELS, AbsSpec


@dataclass(frozen=True)
class SimVehicle:
    """A simulated car: its spec and the properties of its own tires and rings."""

    name: str
    spec: AbsSpec
    nominal_hz: dict[str, float]
    radius_offset: dict[str, float]
    ring_seeds: dict[str, int]
    driven_axle: str = "front"
    wheel_radius_m: float = 0.31
    damping_per_s: float = 10.0  # of its set of tires (one type): bandwidth ~ damping / pi

    def with_tires(
        self,
        came_from: dict[str, str] | None = None,
        shifts_hz: dict[str, float] | None = None,
        damping_per_s: float | None = None,
    ) -> SimVehicle:
        """This car with its tires moved (wheel -> the wheel its tire came from: a tire's
        resonance and rolling radius go with it) and/or replaced by tires `shifts_hz` off the
        ones they replace, of a type damped at `damping_per_s` when given; its rings stay on
        their hubs."""
        came_from = came_from or {w: w for w in WHEELS}
        if sorted(came_from) != sorted(WHEELS) or sorted(came_from.values()) != sorted(WHEELS):
            raise ValueError(f"came_from must map each of {WHEELS} to a distinct wheel")
        shifts_hz = shifts_hz or {}
        return replace(
            self,
            nominal_hz={w: self.nominal_hz[came_from[w]] + shifts_hz.get(w, 0.0) for w in WHEELS},
            radius_offset={w: self.radius_offset[came_from[w]] for w in WHEELS},
            damping_per_s=self.damping_per_s if damping_per_s is None else damping_per_s,
        )

    def wheels(
        self,
        losses: dict[str, float] | None = None,
        change_s: tuple[float, float] | None = None,
        start_low: bool = True,
    ) -> dict[str, WheelSetup]:
        """Wheel setups with `losses` (wheel -> fraction of pressure lost). The loss happens over
        `change_s`; without it the tire starts the drive low (when `start_low`) or loses it
        linearly over the whole drive."""
        setups = {}
        for wheel in WHEELS:
            lost = (losses or {}).get(wheel, 0.0)
            start, end = 1.0, 1.0 - lost
            if lost and change_s is None and start_low:
                start = end
            setups[wheel] = WheelSetup(
                start_pressure=start,
                end_pressure=end,
                nominal_resonance_hz=self.nominal_hz[wheel],
                change_s=change_s if lost else None,
                radius_offset=self.radius_offset[wheel],
                ring_seed=self.ring_seeds[wheel],
            )
        return setups


VEHICLES = (
    SimVehicle(
        name="V70 (48 teeth, 0.4 µs)",
        spec=TESTVEHICLE_1,
        nominal_hz={"FL": 45.2, "FR": 44.9, "RL": 45.5, "RR": 45.0},
        radius_offset={"FL": 0.001, "FR": -0.0015, "RL": 0.0005, "RR": 0.0},
        ring_seeds={"FL": 11, "FR": 12, "RL": 13, "RR": 14},
        driven_axle="front",
    ),
    SimVehicle(
        name="V40 (43 teeth, 1.66 µs)",
        spec=TESTVEHICLE_2,
        nominal_hz={"FL": 47.1, "FR": 46.8, "RL": 47.3, "RR": 46.6},
        radius_offset={"FL": -0.0005, "FR": 0.0008, "RL": 0.0, "RR": -0.001},
        ring_seeds={"FL": 21, "FR": 22, "RL": 23, "RR": 24},
        driven_axle="front",
        wheel_radius_m=0.295,
    ),
)


@dataclass(frozen=True)
class Scenario:
    """One kind of drive.

    Attributes
    ----------
    name : str
    losses : dict wheel -> fraction lost
        Empty for a nominal drive.
    duration_s : float
    speed_range_kmh : (float, float)
        Cruise speeds of the random legs.
    loss_s : (float, float), optional
        When the pressure goes: over this span (a slow leak), or None for a tire that starts
        the drive low (it lost its air while parked).
    drift_hz : float, optional
        The day's common drift of all resonances; None draws it uniformly from ±`max_drift_hz`.
    stop_every_s : float, optional
        A 10-40 s stop (0 km/h) after legs adding up to about this long: city driving.
    """

    name: str
    losses: dict[str, float] = field(default_factory=dict)
    duration_s: float = 300.0
    speed_range_kmh: tuple[float, float] = (40.0, 130.0)
    loss_s: tuple[float, float] | None = None
    drift_hz: float | None = None
    max_drift_hz: float = 0.3
    stop_every_s: float | None = None

    @property
    def lossy(self) -> bool:
        return bool(self.losses)


def random_legs(
    duration_s: float,
    speed_range_kmh: tuple[float, float],
    rng: np.random.Generator,
    stop_every_s: float | None = None,
) -> list[Leg]:
    """Cruise legs of 30-120 s at uniform random speeds, with stops if asked."""
    low, high = speed_range_kmh
    legs: list[Leg] = []
    remaining, since_stop = duration_s, 0.0
    while remaining > 0:
        if stop_every_s is not None and since_stop >= stop_every_s and remaining > 60:
            stop = float(rng.uniform(10, 40))
            legs.append(Leg(stop, 0.0))
            remaining -= stop
            since_stop = 0.0
            continue
        leg = min(float(rng.uniform(30.0, 120.0)), remaining)
        legs.append(Leg(leg, float(rng.uniform(low, high))))
        remaining -= leg
        since_stop += leg
    return legs


def drive_scenario(vehicle: SimVehicle, scenario: Scenario, seed: int) -> DriveScenario:
    """The simulator's scenario for `scenario` on `vehicle`; the seed fixes legs and drift."""
    rng = np.random.default_rng([seed, 4242])
    drift = (
        scenario.drift_hz
        if scenario.drift_hz is not None
        else float(rng.uniform(-scenario.max_drift_hz, scenario.max_drift_hz))
    )
    return DriveScenario(
        legs=random_legs(scenario.duration_s, scenario.speed_range_kmh, rng, scenario.stop_every_s),
        wheels=vehicle.wheels(scenario.losses, change_s=scenario.loss_s),
        abs_spec=vehicle.spec,
        wheel_radius_m=vehicle.wheel_radius_m,
        damping_per_s=vehicle.damping_per_s,
        nuisances=Nuisances.realistic(resonance_drift_hz=drift, driven_axle=vehicle.driven_axle),
    )


CALIBRATION = Scenario(
    "calibration drive", duration_s=300.0, speed_range_kmh=(50.0, 110.0), drift_hz=0.0
)


def loss_scenarios() -> Sequence[Scenario]:
    """The pressure losses the detector must find (issue goals: 20 % in any 1-4 tires within
    60 s, 10 % in one within 5 min, a 100 -> 60 % leak over 20 min warned between 95 % and 80 %)."""
    twenty = 0.2
    return (
        Scenario("20 % in one tire", {"RL": twenty}, duration_s=180.0),
        Scenario("20 % in two, same side", {"FL": twenty, "RL": twenty}, duration_s=180.0),
        Scenario("20 % in two, same axle", {"RL": twenty, "RR": twenty}, duration_s=180.0),
        Scenario("20 % in two, diagonal", {"FR": twenty, "RL": twenty}, duration_s=180.0),
        Scenario("20 % in three", {"FL": twenty, "FR": twenty, "RR": twenty}, duration_s=180.0),
        Scenario("20 % in all four", dict.fromkeys(WHEELS, twenty), duration_s=180.0),
        Scenario("15 % in one tire", {"FR": 0.15}, duration_s=240.0),
        Scenario("10 % in one tire", {"FL": 0.10}, duration_s=420.0),
        Scenario(
            "slow leak 100 -> 60 % over 20 min",
            {"RR": 0.4},
            duration_s=25 * 60.0,
            loss_s=(120.0, 120.0 + 20 * 60.0),
        ),
        Scenario(
            "puncture: 20 % in 10 s after 2 min",
            {"FR": twenty},
            duration_s=300.0,
            loss_s=(120.0, 130.0),
        ),
    )


def nominal_scenarios() -> Sequence[Scenario]:
    """Nominal driving the detector must never warn on: other days (±0.3 Hz), all speeds, stops."""
    return (
        Scenario(
            "nominal, another day (+0.3 Hz)",
            duration_s=900.0,
            drift_hz=0.3,
            speed_range_kmh=(30.0, 150.0),
        ),
        Scenario(
            "nominal, another day (-0.3 Hz)",
            duration_s=900.0,
            drift_hz=-0.3,
            speed_range_kmh=(30.0, 150.0),
        ),
        Scenario("nominal, random day", duration_s=900.0, speed_range_kmh=(30.0, 150.0)),
        Scenario(
            "nominal, city with stops",
            duration_s=900.0,
            speed_range_kmh=(30.0, 70.0),
            stop_every_s=120.0,
        ),
    )
