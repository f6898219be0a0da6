"""What a drive says changed since the calibration (app/pipeline/changes.py): swaps found with
their pattern, new tires, and nothing on nominal days, a leak or a set that only fell."""

from dataclasses import replace

import numpy as np
import pytest

from app.pipeline.changes import (
    SWAP_PATTERNS,
    bandwidth_change,
    drive_levels,
    find_change,
    misfit,
    permuted,
)
from tests.pipeline.tracks_helpers import NOMINAL, drive, learned_nominal

CALIBRATED = learned_nominal()


def moved(permutation):
    """Shifts that give each wheel the nominal of the wheel its tire came from."""
    return {w: NOMINAL[permutation[w]] - NOMINAL[w] for w in NOMINAL}


def test_the_levels_are_the_drives_resonance_at_the_reference_speed():
    levels = drive_levels(drive(seed=5, drift=0.2), CALIBRATED)
    for wheel, level in levels.items():
        assert level.hz == pytest.approx(NOMINAL[wheel] + 0.2, abs=4 * level.se_hz + 0.02), (
            wheel,
            level,
        )
        assert 0.01 < level.se_hz < 0.1 and level.n == 150, level
    short = drive_levels(drive(seed=5, seconds=100.0), CALIBRATED)
    assert short == {}, "50 estimates a wheel: too few for a level"


@pytest.mark.parametrize(
    "name", ["FR and RL swapped", "front and rear swapped", "FL and RL swapped"]
)
def test_a_swap_is_found_with_its_pattern_whatever_the_day(name):
    permutation = SWAP_PATTERNS[name]
    for seed, drift in ((11, 0.3), (12, -0.3)):
        levels = drive_levels(drive(seed=seed, shift=moved(permutation), drift=drift), CALIBRATED)
        found = find_change(levels, CALIBRATED)
        assert found.kind == "swap" and found.name == name, (seed, found)
        assert found.permutation == permutation
        assert found.common_hz == pytest.approx(drift, abs=0.1), found


def test_a_swap_of_tires_closer_than_the_noise_is_not_seen():
    # FL 45.2 and RR 45.0: 0.2 Hz apart, within what one wheel scatters from day to day; such
    # a swap cannot raise a warning either.
    levels = drive_levels(
        drive(seed=13, shift=moved(SWAP_PATTERNS["FL and RR swapped"])), CALIBRATED
    )
    assert find_change(levels, CALIBRATED).kind is None


def test_nominal_days_a_leak_and_a_set_that_only_fell_are_no_change():
    for seed in range(20, 30):
        levels = drive_levels(
            drive(seed=seed, drift=np.random.default_rng(seed).uniform(-0.3, 0.3)), CALIBRATED
        )
        assert find_change(levels, CALIBRATED).kind is None, seed
    leak = drive_levels(drive(seed=31, shift={"RL": -1.5}), CALIBRATED)
    found = find_change(leak, CALIBRATED)
    assert found.kind is None and found.misfit_now > 100, "a leak: the detector's to judge"
    fell = drive_levels(
        drive(seed=32, shift={"FL": -1.0, "FR": -1.4, "RL": -0.6, "RR": -1.2}), CALIBRATED
    )
    assert find_change(fell, CALIBRATED).kind is None, "no pressure loss raises a resonance"


def test_new_tires_are_a_change_no_pattern_explains_or_all_four_risen():
    shifts = {"FL": 1.2, "FR": -0.4, "RL": 0.6, "RR": -1.1}
    found = find_change(drive_levels(drive(seed=33, shift=shifts), CALIBRATED), CALIBRATED)
    assert found.kind == "new_tires" and found.permutation is None, found
    assert found.misfit_best > 11.34, "no pattern fits"
    # A new set of one type: the pattern kept, all four 0.8-1.2 Hz up; no day does that.
    risen = {"FL": 1.0, "FR": 0.8, "RL": 1.2, "RR": 0.9}
    found = find_change(drive_levels(drive(seed=35, shift=risen), CALIBRATED), CALIBRATED)
    assert found.kind == "new_tires" and found.common_hz == pytest.approx(0.975, abs=0.1), found
    day = find_change(drive_levels(drive(seed=36, drift=0.3), CALIBRATED), CALIBRATED)
    assert day.kind is None, "a warm day's +0.3 Hz is not new tires"


def test_the_permuted_calibration_carries_each_tires_nominal_to_its_new_wheel():
    pattern = SWAP_PATTERNS["front and rear swapped"]
    after = permuted(CALIBRATED, pattern)
    for wheel in NOMINAL:
        assert after.wheels[wheel] == CALIBRATED.wheels[pattern[wheel]], wheel
    assert after.radius is None, "the radii moved with the tires: learned again"
    swapped = drive_levels(drive(seed=34, shift=moved(pattern)), CALIBRATED)
    assert misfit(swapped, after, {w: w for w in NOMINAL})[0] < 11.34, "fits once applied"
    with pytest.raises(ValueError, match="distinct wheel"):
        permuted(CALIBRATED, {"FL": "RR", "RR": "RR", "FR": "FR", "RL": "RL"})


def test_a_drive_at_the_calibrated_values_is_a_reinflation_and_a_low_or_odd_one_is_not():
    from app.pipeline.changes import reinflated

    for seed, drift in ((41, 0.0), (42, 0.3), (43, -0.3)):
        levels = drive_levels(drive(seed=seed, drift=drift), CALIBRATED)
        assert reinflated(levels, CALIBRATED), (seed, drift)
    still_low = drive_levels(drive(seed=44, shift={"RL": -1.0}), CALIBRATED)
    assert not reinflated(still_low, CALIBRATED), "a tire still 10 % low"
    all_low = drive_levels(drive(seed=45, drift=-1.0), CALIBRATED)
    assert not reinflated(all_low, CALIBRATED), "all four 10 % low: beyond the day's 0.35 Hz"
    swapped = drive_levels(
        drive(seed=46, shift=moved(SWAP_PATTERNS["FR and RL swapped"])), CALIBRATED
    )
    assert not reinflated(swapped, CALIBRATED)
    three = {w: v for w, v in drive_levels(drive(seed=47), CALIBRATED).items() if w != "RR"}
    assert not reinflated(three, CALIBRATED), "a wheel without a level: cannot tell"


def test_a_ring_that_lines_up_with_no_shift_of_the_calibrated_one_is_another_ring():
    from app.pipeline.changes import ring_changed

    rng = np.random.default_rng(7)
    ring = rng.normal(0.0, 1e-3, 48)
    std = np.full(48, 1e-4)
    turned = np.roll(ring, 17) + rng.normal(0.0, 1e-4, 48)  # the same ring, numbered from elsewhere
    assert not ring_changed(turned, std, ring), "the same ring at another shift"
    other = rng.normal(0.0, 1e-3, 48)
    assert ring_changed(other, std, ring), "another ring's pattern"
    assert not ring_changed(other, np.full(48, 1e-3), ring), "too noisy to tell: a short drive"
    assert not ring_changed(rng.normal(0.0, 1e-3, 43), np.full(43, 1e-4), ring), (
        "another tooth count is another ABS spec, not a ring to learn again"
    )
    with pytest.raises(ValueError, match="one pattern"):
        ring_changed(other, std[:10], ring)


def test_another_type_of_tire_is_told_by_its_damping_and_a_fallen_set_needs_confirming():
    # Held resonances, every wheel damped 36 % more (or 30 % less): a set of another compound.
    for seed, bandwidth, drift in ((51, 4.5, 0.2), (52, 2.3, -0.3)):
        found = find_change(
            drive_levels(drive(seed=seed, drift=drift, bandwidth_hz=bandwidth), CALIBRATED),
            CALIBRATED,
        )
        assert found.kind == "new_tires" and not found.confirm, (seed, found)
        assert found.bandwidth_change == pytest.approx(bandwidth / 3.3 - 1, abs=0.06), found
        assert found.evidence()["bandwidth_change"] == round(found.bandwidth_change, 3)
    # The same, 1 Hz lower: four tires losing 10 % look alike in resonance; an engineer says.
    fell = find_change(
        drive_levels(drive(seed=53, drift=-1.0, bandwidth_hz=4.5), CALIBRATED), CALIBRATED
    )
    assert fell.kind == "new_tires" and fell.confirm, fell
    one_low = drive_levels(drive(seed=54, shift={"RL": -2.0}, bandwidth_hz=4.5), CALIBRATED)
    found = find_change(one_low, CALIBRATED)
    assert found.kind == "new_tires" and found.confirm, "never learned by itself with one low"


def test_one_wheels_damping_or_a_record_without_any_is_no_new_set():
    for seed in range(60, 70):
        levels = drive_levels(drive(seed=seed), CALIBRATED)
        assert abs(bandwidth_change(levels, CALIBRATED)) < 0.05, seed
    one = drive_levels(drive(seed=71, bandwidth_hz={"RL": 5.0}), CALIBRATED)
    assert bandwidth_change(one, CALIBRATED) < 0.05, "one tire is not a set"
    assert find_change(one, CALIBRATED).kind is None
    old = replace(
        CALIBRATED,
        wheels={w: replace(n, bandwidth_hz=None) for w, n in CALIBRATED.wheels.items()},
    )
    levels = drive_levels(drive(seed=72, bandwidth_hz=4.5), old)
    assert bandwidth_change(levels, old) is None
    assert find_change(levels, old).kind is None, "without the record's damping: as before"
    fell = drive_levels(drive(seed=73, drift=-1.0), CALIBRATED)
    assert find_change(fell, CALIBRATED).kind is None, "fell, damping unchanged: a loss"
