"""Learning each tire's nominal (app/pipeline/nominal.py): spread, slope, refusals."""

from dataclasses import replace

import numpy as np
import pytest

from app.pipeline.nominal import Nominal, NominalError, learn_nominal
from tests.pipeline.tracks_helpers import NOMINAL, RADIUS_M, drive


def test_calibration_learns_nominal_spread_and_slope(nominal):
    for wheel, cal in nominal.wheels.items():
        at_ref = NOMINAL[wheel] - 0.005 * (cal.reference_speed_kmh - 80)
        assert abs(cal.resonance_hz - at_ref) < 3 * cal.resonance_hz_se + 1e-3, wheel
        assert 0.02 < cal.resonance_hz_se < 0.1, "5 min: good to ~0.05 Hz"
        assert cal.speed_slope_se is not None
        assert abs(cal.speed_slope_hz_per_kmh + 0.005) < 3 * cal.speed_slope_se, wheel
        assert 0.7 < cal.noise_scale < 1.3, "standard errors honest: scale ~1"
        assert cal.resonance_hz_std == pytest.approx(0.2, rel=0.3), "the single-estimate spread"
        assert cal.driving_s == pytest.approx(300.0, abs=2.0)
    assert nominal.radius is not None and abs(nominal.radius.epsilon) < 1e-9


def test_a_constant_speed_shows_no_slope():
    flat = learn_nominal([drive(seed=2, speed_kmh=90.0)], names=["d"], rolling_radius_m=RADIUS_M)
    for cal in flat.wheels.values():
        assert cal.speed_slope_hz_per_kmh == 0.0 and cal.speed_slope_se is None
        assert cal.reference_speed_kmh == pytest.approx(90.0)


def test_calibration_refusals_name_the_drive_and_wheel():
    short = drive(seed=3, seconds=60.0)
    with pytest.raises(NominalError, match=r"drive 8: FL has only 60 s .* needs 120 s") as e:
        learn_nominal([drive(seed=1), short], names=["drive 7", "drive 8"], rolling_radius_m=0.31)
    assert e.value.drive_index == 1
    slow = drive(seed=3, speed_kmh=20.0)
    with pytest.raises(NominalError, match="above 30 km/h"):
        learn_nominal([slow], names=["drive 9"], rolling_radius_m=RADIUS_M)
    soft = drive(seed=4, shift={"RL": -2.0})  # RL was at 80 %
    with pytest.raises(NominalError, match=r"disagree on RL by 2\.\d\d Hz") as e:
        learn_nominal([drive(seed=1), soft], names=["drive 7", "drive 8"], rolling_radius_m=0.31)
    assert "was RL of drive 8 at nominal pressure" in str(e.value)
    three = [drive(seed=1), drive(seed=5), drive(seed=6, shift={"FR": -1.5})]
    with pytest.raises(NominalError, match=r"drive 6: FR sits -1\.\d\d Hz") as e:
        learn_nominal(three, names=["drive 4", "drive 5", "drive 6"], rolling_radius_m=0.31)
    assert e.value.drive_index == 2
    low_day = drive(seed=4, drift=-1.5)  # all four tires low: a drift no day explains
    with pytest.raises(NominalError, match="on all wheels together"):
        learn_nominal([drive(seed=1), low_day], names=["a", "b"], rolling_radius_m=RADIUS_M)
    with pytest.raises(NominalError, match="at least one drive"):
        learn_nominal([], names=[], rolling_radius_m=RADIUS_M)
    with pytest.raises(ValueError, match="rolling_radius_m"):
        learn_nominal([drive(seed=1)], names=["a"], rolling_radius_m=0.0)


def test_two_days_calibrate_together_and_average_the_day(nominal):
    days = [drive(seed=1, drift=0.25), drive(seed=7, drift=-0.25)]
    both = learn_nominal(days, names=["a", "b"], rolling_radius_m=RADIUS_M)
    for wheel, cal in both.wheels.items():
        assert abs(cal.resonance_hz - nominal.wheels[wheel].resonance_hz) < 0.15
        assert cal.resonance_hz_se > 0.1, "the day-to-day scatter is part of its uncertainty"


def test_nominal_round_trips_through_a_dict(nominal):
    assert Nominal.from_dict(nominal.to_dict()) == nominal


def test_each_wheel_keeps_its_tires_damping_and_an_old_record_has_none(nominal):
    # 150 estimates scattering by 15 % each: the median is good to about 1.5 %.
    for wheel, cal in nominal.wheels.items():
        assert cal.bandwidth_hz == pytest.approx(3.3, rel=0.05), (wheel, cal.bandwidth_hz)
    damped = learn_nominal(
        [drive(seed=4, bandwidth_hz={"RL": 4.5})], names=["d"], rolling_radius_m=RADIUS_M
    )
    assert damped.wheels["RL"].bandwidth_hz == pytest.approx(4.5, rel=0.05)
    assert damped.wheels["FL"].bandwidth_hz == pytest.approx(3.3, rel=0.05)
    without = {w: replace(t, bandwidth_hz=np.zeros(0)) for w, t in drive(seed=4).items()}
    mixed = learn_nominal([without, drive(seed=5)], names=["a", "b"], rolling_radius_m=RADIUS_M)
    assert all(c.bandwidth_hz is None for c in mixed.wheels.values()), (
        "a drive without bandwidths: the record cannot say the tires' damping"
    )
    stored = nominal.to_dict()
    for values in stored["wheels"].values():
        del values["bandwidth_hz"]  # a record learned before the field was kept
    assert all(c.bandwidth_hz is None for c in Nominal.from_dict(stored).wheels.values())
