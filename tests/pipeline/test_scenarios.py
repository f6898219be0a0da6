import numpy as np
import pytest

from app.pipeline.scenarios import (
    CALIBRATION,
    VEHICLES,
    Scenario,
    drive_scenario,
    loss_scenarios,
    nominal_scenarios,
    random_legs,
)
from app.pipeline.vehicle import WHEELS


def test_random_legs_fill_the_duration_and_stop_when_asked():
    rng = np.random.default_rng(1)
    legs = random_legs(900.0, (30.0, 70.0), rng, stop_every_s=120.0)
    assert sum(leg.duration_s for leg in legs) == pytest.approx(900.0)
    stops = [leg for leg in legs if leg.speed_kmh == 0]
    assert len(stops) >= 4 and all(10 <= s.duration_s <= 40 for s in stops)
    assert all(30 <= leg.speed_kmh <= 70 for leg in legs if leg.speed_kmh)


def test_a_loss_scenario_sets_exactly_its_wheels():
    vehicle = VEHICLES[0]
    scenario = Scenario("two", {"FL": 0.2, "RR": 0.2}, duration_s=60.0)
    sim = drive_scenario(vehicle, scenario, seed=3)
    for wheel in WHEELS:
        setup = sim.wheels[wheel]
        lossy = wheel in scenario.losses
        assert setup.final_pressure == pytest.approx(0.8 if lossy else 1.0)
        assert setup.start_pressure == setup.final_pressure, "a tire that starts the drive low"
        assert setup.ring_seed == vehicle.ring_seeds[wheel], "the vehicle's own rings"
    assert abs(sim.nuisances.resonance_drift_hz) <= 0.3


def test_the_scenario_lists_cover_the_goals():
    losses = loss_scenarios()
    counts = sorted({len(s.losses) for s in losses})
    assert counts == [1, 2, 3, 4]
    assert {0.1, 0.15, 0.2} <= {max(s.losses.values()) for s in losses}
    assert any(s.loss_s and s.loss_s[1] - s.loss_s[0] == 1200 for s in losses), "a 20-min leak"
    drifts = {s.drift_hz for s in nominal_scenarios()}
    assert {0.3, -0.3} <= drifts, "another day, both ways"
    assert any(s.stop_every_s for s in nominal_scenarios()), "stops"
    assert CALIBRATION.drift_hz == 0.0 and not CALIBRATION.lossy


def test_a_car_with_other_tires_moves_their_resonance_and_radius_and_keeps_its_rings():
    from app.pipeline.scenarios import VEHICLES

    car = VEHICLES[0]
    moved = car.with_tires(came_from={"FL": "RR", "RR": "FL", "FR": "FR", "RL": "RL"})
    assert moved.nominal_hz == car.nominal_hz | {"FL": 45.0, "RR": 45.2}, moved.nominal_hz
    assert moved.radius_offset["FL"] == car.radius_offset["RR"]
    assert moved.ring_seeds == car.ring_seeds, "the rings stay on their hubs"
    new = car.with_tires(shifts_hz={"RL": -2.0})
    assert new.nominal_hz["RL"] == pytest.approx(43.5) and new.radius_offset == car.radius_offset
    with pytest.raises(ValueError, match="distinct wheel"):
        car.with_tires(came_from={"FL": "RR", "RR": "RR", "FR": "FR", "RL": "RL"})
