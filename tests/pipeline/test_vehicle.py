import numpy as np
import pytest

from app.pipeline.vehicle import (
    DEFAULT_ROLLING_RADIUS_M,
    TESTVEHICLE_1,
    rolling_radius_from_tire,
    speed_kmh,
)


@pytest.mark.parametrize(
    ("tire", "radius_m"),
    [
        # rim / 2 + 0.93 sidewall: 7.5 in + 0.93 x 126.75 mm
        ("Conti Premium Contact 195/65 R15", 0.308),
        ("Pirelli P6000 205/55R15", 0.2953),
        ("225/45 ZR17 91W", 0.3103),
    ],
)
def test_rolling_radius_from_an_iso_tire_size(tire, radius_m):
    assert rolling_radius_from_tire(tire) == pytest.approx(radius_m, abs=5e-4)


def test_no_size_no_radius():
    assert rolling_radius_from_tire(None) is None
    assert rolling_radius_from_tire("winter tires") is None
    assert 0.28 < DEFAULT_ROLLING_RADIUS_M < 0.34


def test_speed_kmh_is_omega_times_radius():
    np.testing.assert_allclose(speed_kmh(np.array([0.0, 10.0]), 0.3), [0.0, 10.8], rtol=1e-12)
    assert TESTVEHICLE_1.describe() == "48 teeth, 0.4 µs clock"
