"""The verdict and its words (app/pipeline/judgement.py), on both bases."""

import numpy as np
import pytest

from app.pipeline.detection import OK, UNCALIBRATED, UNKNOWN, WARNING, DetectionConfig
from app.pipeline.judgement import (
    NO_CALIBRATION,
    RECENT_MIN_ESTIMATES,
    RECENT_RELATIVE_S,
    RELATIVE_LOW_HZ,
    RELATIVE_RULE,
    SPEC_REASON,
    Basis,
    judge_against_nominal,
    judge_wheels_against_each_other,
    nothing_to_judge,
    recent_relative_lows,
    time_relative_warnings,
)
from app.pipeline.vehicle import WHEELS
from tests.pipeline.tracks_helpers import drive

CONFIG = DetectionConfig()


def test_without_a_calibration_a_wheel_is_judged_against_the_median_of_the_others():
    means = {"RR": 43.0, "FL": 45.0, "FR": 45.4, "RL": 44.6}
    judged = judge_wheels_against_each_other(means)
    assert judged.basis == Basis.OTHER_WHEELS and list(judged.wheels) == list(WHEELS)
    assert judged.status == WARNING and judged.low_wheels == ["RR"]
    # RR: the median of 45.0, 45.4, 44.6 is 45.0, so it sits 2.0 Hz below.
    assert judged.wheels["RR"].deviation_hz == pytest.approx(-2.0, abs=1e-9)
    assert judged.wheels["RR"].reason == (
        "2.00 Hz below the median of the other wheels: probably lower pressure"
    )
    # FR: the median of 45.0, 44.6, 43.0 is 44.6: 0.8 Hz above.
    assert judged.wheels["FR"].reason == "0.80 Hz above the median of the other wheels"
    assert judged.summary == (
        f"RR sits more than {RELATIVE_LOW_HZ:g} Hz below the other wheels: probably lower pressure."
    )
    assert judged.notes == [RELATIVE_RULE] and f"{RELATIVE_LOW_HZ:g} Hz" in RELATIVE_RULE


@pytest.mark.parametrize(
    ("below_hz", "status"),
    [(RELATIVE_LOW_HZ - 0.01, OK), (RELATIVE_LOW_HZ + 0.01, WARNING)],
    ids=["just-inside", "just-beyond"],
)
def test_the_relative_threshold_is_strict(below_hz, status):
    judged = judge_wheels_against_each_other({"FL": 45.0, "FR": 45.0, "RL": 45.0 - below_hz})
    assert judged.wheels["RL"].status == status, below_hz
    assert judged.wheels["FL"].status == OK


def test_an_even_number_of_others_takes_the_middle_of_the_two():
    judged = judge_wheels_against_each_other({"FL": 44.0, "FR": 46.0, "RL": 42.2})
    # RL against FL and FR: median 45.0, 2.8 below; FL against 46.0 and 42.2: median 44.1.
    assert judged.wheels["RL"].deviation_hz == pytest.approx(-2.8)
    assert judged.wheels["FL"].deviation_hz == pytest.approx(-0.1)


def test_wheels_without_estimates_or_partners_are_unknown():
    judged = judge_wheels_against_each_other({"FL": None, "FR": 45.0, "RL": 44.8, "RR": None})
    assert judged.wheels["FL"].status == UNKNOWN
    assert judged.wheels["FL"].reason == "no resonance estimates on this wheel"
    assert judged.wheels["FR"].status == OK and judged.status == OK
    alone = judge_wheels_against_each_other({"FL": 45.0})
    assert alone.status == UNKNOWN and alone.wheels["FL"].reason == "no other wheel to compare with"
    assert alone.summary.startswith("Too few resonance estimates to compare the wheels")


def test_a_drive_whose_spec_does_not_fit_is_not_judged():
    judged = judge_wheels_against_each_other({"FL": 30.0, "FR": 45.0}, spec_fits=False)
    assert judged.status == UNKNOWN
    assert {w.reason for w in judged.wheels.values()} == {SPEC_REASON}
    assert judged.summary == "Not judged: the declared ABS spec does not fit this drive."


def test_nothing_to_judge_says_why_on_both_bases():
    calibrated = nothing_to_judge(calibrated=True, why="no processed drive since the calibration")
    assert calibrated.status == UNKNOWN and calibrated.basis == Basis.CALIBRATION
    bare = nothing_to_judge(calibrated=False, why="no processed drive yet")
    assert bare.status == UNCALIBRATED and bare.notes == [NO_CALIBRATION, "no processed drive yet"]


def test_a_loss_in_one_tire_is_said_with_its_size_and_which_test_found_it(nominal):
    # -1 Hz (10 %) in FR on a +0.3 Hz day: within the absolute allowance, so only the relative
    # test (wheel vs the others, which cancels the day) can find it.
    judged = judge_against_nominal(
        [drive(seed=23, shift={"FR": -1.0}, drift=0.3)], nominal, config=CONFIG
    )
    fr = judged.wheels["FR"]
    assert judged.basis == Basis.CALIBRATION and judged.low_wheels == ["FR"]
    assert fr.evidence is not None and fr.warning == fr.evidence.warning
    assert fr.evidence.absolute.alarm is None and fr.evidence.warned_by == "relative"
    assert not fr.evidence.recovered
    calibrated_hz = nominal.wheels["FR"].resonance_hz
    assert fr.reason == (
        f"{-fr.deviation_hz:.2f} Hz below its calibrated {calibrated_hz:.2f} Hz; low pressure "
        "detected relative to the other wheels"
    )
    assert judged.summary == (
        "On this drive, FR has lost pressure (resonance below the calibrated value)."
    )
    ok = judged.wheels["FL"]
    assert ok.status == OK
    assert ok.reason == (
        f"within the allowance of its calibrated {nominal.wheels['FL'].resonance_hz:.2f} Hz"
    )


def test_on_a_tie_the_absolute_test_is_named(nominal):
    # A 2 Hz step on a +0.3 Hz day crosses both thresholds; the earlier (or, on a tie, the
    # absolute) one is the warning, and the reason names it.
    step = {"RL": lambda t: np.where(t >= 100, -2.0, 0.0)}
    judged = judge_against_nominal(
        [drive(seed=21, shift=step, drift=0.3, seconds=600.0)], nominal, config=CONFIG
    )
    evidence = judged.wheels["RL"].evidence
    first = min(
        (evidence.relative.alarm.cumulative_s, "relative"),
        (evidence.absolute.alarm.cumulative_s, "absolute"),
        key=lambda pair: (pair[0], pair[1] != "absolute"),
    )[1]
    assert evidence.warned_by == first
    words = {"absolute": "against its calibrated value", "relative": "relative to the other wheels"}
    assert judged.wheels["RL"].reason.endswith(words[first])


def test_a_loss_on_all_four_is_found_against_the_calibrated_values(nominal):
    judged = judge_against_nominal(
        [drive(seed=22, shift=dict.fromkeys(WHEELS, -2.0), drift=-0.3)],
        nominal,
        config=CONFIG,
        cumulative=True,
    )
    assert judged.low_wheels == list(WHEELS)
    assert {w.evidence.warned_by for w in judged.wheels.values()} == {"absolute"}
    assert all(w.reason.endswith("against its calibrated value") for w in judged.wheels.values())
    assert judged.summary.startswith("Since the calibration, FL, FR, RL, RR have lost pressure")


def test_a_warning_stays_after_re_inflation_and_says_the_evidence_has_gone(nominal):
    # 3 minutes 2 Hz low, then 15 minutes back at nominal: the warning latches, as in a car.
    low = {"FR": lambda t: np.where(t < 180, -2.0, 0.0)}
    judged = judge_against_nominal(
        [drive(seed=41, shift=low, seconds=1080.0)], nominal, config=CONFIG
    )
    fr = judged.wheels["FR"]
    assert fr.status == WARNING and fr.evidence.recovered, (
        fr.evidence.absolute.statistic,
        fr.evidence.relative.statistic,
    )
    assert "its resonance has come back since" in fr.reason
    assert fr.reason.endswith("if the tire was re-inflated, calibrate again to clear it")
    still_low = judge_against_nominal(
        [drive(seed=41, shift={"FR": -2.0}, seconds=600.0)], nominal, config=CONFIG
    )
    assert not still_low.wheels["FR"].evidence.recovered


def test_unjudged_drives_and_short_drives_say_why(nominal):
    judged = judge_against_nominal([], nominal, config=CONFIG, unjudged_wheels=["FL", "RR"])
    assert judged.status == UNKNOWN
    assert {w: v.reason for w, v in judged.wheels.items()} == {"FL": SPEC_REASON, "RR": SPEC_REASON}
    short = judge_against_nominal([drive(seed=24, seconds=6.0)], nominal, config=CONFIG)
    assert short.status == UNKNOWN
    assert short.wheels["FL"].reason.startswith("too few resonance estimates (")
    assert (
        short.summary == "On this drive, not every wheel could be judged (see why on each wheel)."
    )


def _tracks(rng, *, n=60, step_s=5.0, low=None, from_s=0.0, drop_hz=0.0):
    """Four wheels' resonance tracks at 45 Hz with 0.3 Hz of scatter; `low` drops `drop_hz`
    from `from_s` on."""
    out = {}
    for wheel in WHEELS:
        t_s = np.arange(n) * step_s + rng.uniform(0, 1)  # each wheel on its own times
        f_hz = 45.0 + rng.normal(0.0, 0.3, n)
        if wheel == low:
            f_hz = f_hz - np.where(t_s >= from_s, drop_hz, 0.0)
        out[wheel] = (t_s, f_hz)
    return out


def _first_crossing_brute_force(tracks, wheel):
    """The same definition, one time at a time: the wheel's mean so far against the median
    of the other wheels' means so far."""
    grid = sorted({float(t) for t_s, _ in tracks.values() for t in t_s})
    for t in grid:
        means = {w: f[t_s <= t].mean() for w, (t_s, f) in tracks.items() if (t_s <= t).any()}
        if wheel in means and len(means) > 1:
            others = [m for w, m in means.items() if w != wheel]
            if np.median(others) - means[wheel] > RELATIVE_LOW_HZ:
                return t
    return None


def test_a_puncture_within_a_drive_is_timed_after_it_starts_and_by_the_drive_end():
    rng = np.random.default_rng(3)
    tracks = _tracks(rng, low="RR", from_s=100.0, drop_hz=4.0)  # 300 s of estimates
    means = {w: float(f.mean()) for w, (_, f) in tracks.items()}
    judged = judge_wheels_against_each_other(means)
    assert judged.low_wheels == ["RR"], judged.wheels
    timed = time_relative_warnings(judged, tracks)
    at_s = timed.wheels["RR"].warning.at_s
    # Its mean so far falls 1.5 Hz below once 4 Hz has held for 3/5 of the time driven so
    # far: about 100 s / (1 - 1.5 / 4) = 160 s.
    np.testing.assert_allclose(at_s, 160.0, atol=15.0, err_msg="the puncture's warning time")
    assert at_s == _first_crossing_brute_force(tracks, "RR"), "the definition, step by step"
    assert timed.wheels["RR"].warning.drive_index == 0
    for wheel in ("FL", "FR", "RL"):
        assert timed.wheels[wheel].warning is None and timed.wheels[wheel] == judged.wheels[wheel]
    assert (timed.status, timed.summary, timed.low_wheels) == (
        judged.status,
        judged.summary,
        judged.low_wheels,
    ), "timing a warning changes nothing else"


@pytest.mark.parametrize("seed", range(20))
def test_every_warning_of_a_drive_gets_a_time_no_later_than_its_last_estimate(seed):
    rng = np.random.default_rng(seed)
    low = WHEELS[seed % 4]
    tracks = _tracks(
        rng, n=int(rng.integers(3, 80)), low=low, from_s=rng.uniform(0, 200), drop_hz=5.0
    )
    means = {w: float(f.mean()) for w, (_, f) in tracks.items()}
    judged = judge_wheels_against_each_other(means)
    timed = time_relative_warnings(judged, tracks)
    last_s = max(float(t.max()) for t, _ in tracks.values())
    for wheel in judged.low_wheels:
        warning = timed.wheels[wheel].warning
        assert warning is not None, (seed, wheel)
        assert warning.at_s <= last_s and warning.at_s == _first_crossing_brute_force(
            tracks, wheel
        ), (seed, wheel, warning)


def test_a_drive_without_a_warning_is_returned_as_it_was():
    rng = np.random.default_rng(1)
    tracks = _tracks(rng)
    judged = judge_wheels_against_each_other({w: float(f.mean()) for w, (_, f) in tracks.items()})
    assert judged.status == OK and time_relative_warnings(judged, tracks) is judged


def test_a_track_whose_times_and_values_differ_in_size_is_refused_by_name():
    t_s = np.arange(10.0)
    tracks = {w: (t_s, np.full(10, 45.0)) for w in ("FL", "FR", "RL")}
    tracks["RR"] = (t_s, np.full(9, 40.0))
    judged = judge_wheels_against_each_other({"FL": 45.0, "FR": 45.0, "RL": 45.0, "RR": 40.0})
    with pytest.raises(ValueError, match=r"tracks_hz\['RR'\]"):
        time_relative_warnings(judged, tracks)


def _first_recent_crossing_brute_force(tracks, wheel):
    """`recent_relative_lows`' definition, one time at a time: each wheel's mean over
    (t - RECENT_RELATIVE_S, t], where it has RECENT_MIN_ESTIMATES estimates there."""
    grid = sorted({float(t) for t_s, _ in tracks.values() for t in t_s})
    for t in grid:
        means = {}
        for w, (t_s, f) in tracks.items():
            inside = (t_s > t - RECENT_RELATIVE_S) & (t_s <= t)
            if inside.sum() >= RECENT_MIN_ESTIMATES:
                means[w] = f[inside].mean()
        others = [m for w, m in means.items() if w != wheel]
        if wheel in means and others and np.median(others) - means[wheel] > RELATIVE_LOW_HZ:
            return t
    return None


def test_a_leak_late_in_a_drive_is_found_over_its_recent_driving_where_the_mean_is_not():
    rng = np.random.default_rng(5)
    # 10 min at one estimate every 2 s; RR loses 3 Hz over 60 s from 400 s on.
    tracks = {}
    for wheel in WHEELS:
        t_s = np.arange(300) * 2.0 + rng.uniform(0, 1)
        f_hz = 45.0 + rng.normal(0.0, 0.3, t_s.size)
        if wheel == "RR":
            f_hz -= 3.0 * np.clip((t_s - 400.0) / 60.0, 0.0, 1.0)
        tracks[wheel] = (t_s, f_hz)
    means = {w: float(f.mean()) for w, (_, f) in tracks.items()}
    assert judge_wheels_against_each_other(means).status == OK, "the drive's mean: within 1.5 Hz"
    lows = recent_relative_lows(tracks)
    assert [w for w, at in lows.items() if at is not None] == ["RR"], lows
    # The 2-min mean is 1.5 Hz low once the ramp's area reaches 180 Hz s: 60 s of ramp (90)
    # plus 30 s at 3 Hz, 490 s.
    np.testing.assert_allclose(lows["RR"], 490.0, atol=8.0, err_msg="when the stretch is low")
    assert lows["RR"] == _first_recent_crossing_brute_force(tracks, "RR"), "the definition"
    judged = judge_wheels_against_each_other(means, recent_low_at_s=lows)
    assert judged.status == WARNING and judged.low_wheels == ["RR"], judged.wheels
    rr = judged.wheels["RR"]
    assert rr.warning.at_s == lows["RR"] and rr.warning.drive_index == 0, rr
    assert "over 120 s of driving by 4" in rr.reason and rr.deviation_hz > -RELATIVE_LOW_HZ, rr
    timed = time_relative_warnings(judged, tracks)
    assert timed.wheels["RR"].warning == rr.warning, "no mean so far crosses: the stretch's time"


@pytest.mark.parametrize("seed", range(10))
def test_nominal_scatter_never_makes_a_recent_stretch_low(seed):
    rng = np.random.default_rng(seed)
    tracks = _tracks(rng, n=400, step_s=2.0)
    assert recent_relative_lows(tracks) == dict.fromkeys(WHEELS), seed


def test_a_stretch_with_too_few_estimates_is_not_compared():
    t_s = np.arange(0.0, 600.0, 2.0)
    sparse = np.arange(0.0, 600.0, 5.0)  # 24 per 120 s
    assert RECENT_MIN_ESTIMATES > 120.0 / 5.0
    tracks = {w: (t_s, np.full(t_s.size, 45.0)) for w in ("FL", "FR", "RL")}
    tracks["RR"] = (sparse, np.full(sparse.size, 40.0))
    assert recent_relative_lows(tracks)["RR"] is None, "too few estimates on the wheel"
    dense = {"RR": (t_s, np.full(t_s.size, 40.0)), "FL": (sparse, np.full(sparse.size, 45.0))}
    assert recent_relative_lows(dense) == {"RR": None, "FL": None}, "none on the other wheel"
    assert recent_relative_lows({"RR": (t_s, np.full(t_s.size, 40.0))}) == {"RR": None}
    tracks["RR"] = (t_s, np.full(t_s.size, 40.0))
    # The first full stretch: the 30th estimate, at 58 s.
    assert recent_relative_lows(tracks)["RR"] == 2.0 * (RECENT_MIN_ESTIMATES - 1)


def test_the_earlier_of_a_stretch_and_the_mean_so_far_times_a_warning():
    t_s = np.arange(0.0, 300.0, 2.0)
    tracks = {w: (t_s, np.full(t_s.size, 45.0)) for w in ("FL", "FR", "RL")}
    tracks["RR"] = (t_s, np.where(t_s < 100.0, 45.0, 40.0))
    means = {w: float(f.mean()) for w, (_, f) in tracks.items()}
    so_far = time_relative_warnings(judge_wheels_against_each_other(means), tracks)
    mean_at_s = so_far.wheels["RR"].warning.at_s
    for recent_s, want in ((mean_at_s - 20.0, mean_at_s - 20.0), (mean_at_s + 20.0, mean_at_s)):
        judged = judge_wheels_against_each_other(means, recent_low_at_s={"RR": recent_s})
        timed = time_relative_warnings(judged, tracks)
        assert timed.wheels["RR"].warning.at_s == want, (recent_s, timed.wheels["RR"].warning)


def test_a_recent_track_whose_times_and_values_differ_in_size_is_refused_by_name():
    t_s = np.arange(10.0)
    with pytest.raises(ValueError, match=r"tracks_hz\['FR'\]"):
        recent_relative_lows({"FL": (t_s, t_s), "FR": (t_s, t_s[:-1])})
