"""The truth of a wheel's pressure and the outcome classes, against cases worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from app.pipeline.outcomes import (
    OutcomeClass,
    Procedure,
    ProcedureDrive,
    drive_outcomes,
    false_warnings_per_hour_upper,
    judge_procedure,
    nominal_driving_s,
    profile_clock,
)
from app.pipeline.truth import PressureEvent, TruthKind, loss_pct, wheel_truth

NOMINAL = {w: 230.0 for w in ("FL", "FR", "RL", "RR")}
NOMINAL_TRUTH = wheel_truth(230.0, 236.0)  # warmer after the drive: no change


def test_pressure_is_before_then_linear_between_events_then_the_last_event():
    valve = wheel_truth(
        230.0, 176.0, [PressureEvent(130.0, 176.0), PressureEvent(120.0, 230.0)]
    )  # opened at 120 s, closed at 130 s; given out of order
    assert valve.kind is TruthKind.KNOWN
    got = valve.pressure_kpa([0.0, 119.9, 120.0, 125.0, 130.0, 400.0])
    np.testing.assert_allclose(
        got, [230, 230, 230, 203, 176, 176], err_msg="before, ramp from 120 s to 130 s, hold"
    )
    assert valve.loss_start_s() == 120.0, "a ramp's loss starts where it begins"
    step = wheel_truth(230.0, 176.0, [PressureEvent(120.0, 176.0)])
    np.testing.assert_allclose(
        step.pressure_kpa([119.0, 120.0, 121.0]), [230, 176, 176], err_msg="one event: a step"
    )
    assert step.loss_start_s() == 120.0
    unmeasured_start = wheel_truth(None, None, [PressureEvent(60.0, 200.0)])
    assert math.isnan(unmeasured_start.pressure_kpa(10.0)), "no 'before': unknown until 60 s"
    assert unmeasured_start.pressure_kpa(70.0) == 200.0


def test_readings_alone_give_constant_unknown_time_or_no_truth():
    assert NOMINAL_TRUTH.kind is TruthKind.KNOWN, "warming up is not a change"
    np.testing.assert_allclose(NOMINAL_TRUTH.pressure_kpa([0.0, 900.0]), 230.0, err_msg="before")
    assert wheel_truth(230.0, 226.0).kind is TruthKind.KNOWN, "within the gauge's tolerance"
    slow_leak = wheel_truth(230.0, 190.0)
    assert slow_leak.kind is TruthKind.UNKNOWN_TIME and slow_leak.loss_start_s() is None
    assert math.isnan(slow_leak.pressure_kpa(0.0)), "never guessed"
    only_before = wheel_truth(176.0, None)
    assert only_before.kind is TruthKind.KNOWN, "measured, then driven: that pressure throughout"
    np.testing.assert_allclose(only_before.pressure_kpa([0.0, 600.0]), 176.0, err_msg="before")
    assert wheel_truth(None, 180.0).kind is TruthKind.NONE, "an end alone says nothing of when"
    assert wheel_truth(None, None).kind is TruthKind.NONE


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.0, 230.0, ()), "before_kpa"),
        ((230.0, 2500.0, ()), "after_kpa"),
        ((230.0, None, (PressureEvent(-1.0, 200.0),)), r"events\[0\].t_s"),
        ((230.0, None, (PressureEvent(1.0, -5.0),)), r"events\[0\].pressure_kpa"),
        ((230.0, None, (PressureEvent(5.0, 200.0), PressureEvent(5.0, 190.0))), "at 5.0 s"),
    ],
)
def test_bad_truth_is_refused_naming_what(args, message):
    with pytest.raises(ValueError, match=message):
        wheel_truth(*args)


def test_each_class():
    # RL deflated 25 % at 120 s and warned at 300 s; FR nominal and warned at 50 s (false);
    # FL nominal and silent; RR never measured.
    truths = {
        "FL": NOMINAL_TRUTH,
        "FR": NOMINAL_TRUTH,
        "RL": wheel_truth(230.0, 172.5, [PressureEvent(120.0, 172.5)]),
        "RR": wheel_truth(None, None),
    }
    got = drive_outcomes(truths, NOMINAL, {"FR": 50.0, "RL": 300.0, "RR": 10.0})
    assert got["FL"].outcome is OutcomeClass.CORRECT_SILENCE
    assert got["FR"].outcome is OutcomeClass.FALSE_WARNING, "warned before RL's loss started"
    assert got["RR"].outcome is OutcomeClass.NO_TRUTH and got["RR"].warning_at_s == 10.0
    rl = got["RL"]
    assert rl.outcome is OutcomeClass.HIT
    assert rl.true_loss_pct == pytest.approx(25.0), rl
    assert (rl.loss_start_s, rl.detection_time_s) == (120.0, 180.0), rl
    assert rl.lost_pct_when_warned == pytest.approx(25.0), rl
    missed = drive_outcomes(truths, NOMINAL, {})
    assert missed["RL"].outcome is OutcomeClass.MISS and missed["RL"].detection_time_s is None


def test_the_detection_time_in_driving_seconds_leaves_out_a_stop():
    truths = {"RL": wheel_truth(230.0, 172.5, [PressureEvent(100.0, 172.5)])}

    def stopped_from_150_to_210_s(start_s: float, end_s: float) -> float:
        stop = max(0.0, min(end_s, 210.0) - max(start_s, 150.0))
        return end_s - start_s - stop

    got = drive_outcomes(truths, NOMINAL, {"RL": 400.0}, driving_s=stopped_from_150_to_210_s)
    assert (got["RL"].detection_time_s, got["RL"].detection_driving_s) == (300.0, 240.0)


def test_a_warning_on_another_wheel_in_place_of_the_lossy_one_is_wrong_wheel_on_both():
    truths = {"FL": NOMINAL_TRUTH, "RR": wheel_truth(230.0, 172.5, [PressureEvent(60.0, 172.5)])}
    got = drive_outcomes(truths, NOMINAL, {"FL": 200.0})
    assert got["RR"].outcome is OutcomeClass.WRONG_WHEEL, got
    assert got["FL"].outcome is OutcomeClass.WRONG_WHEEL, got
    # The same warning before the loss began was no answer to it: a false warning and a miss.
    early = drive_outcomes(truths, NOMINAL, {"FL": 30.0})
    assert (early["FL"].outcome, early["RR"].outcome) == (
        OutcomeClass.FALSE_WARNING,
        OutcomeClass.MISS,
    ), early


def test_a_warning_before_the_event_is_a_false_warning_not_an_early_hit():
    truths = {"RL": wheel_truth(230.0, 172.5, [PressureEvent(120.0, 172.5)])}
    got = drive_outcomes(truths, NOMINAL, {"RL": 115.0})["RL"]
    assert got.outcome is OutcomeClass.FALSE_WARNING and got.detection_time_s is None, got
    carried = drive_outcomes(truths, NOMINAL, {"RL": 0.0})["RL"]
    assert carried.outcome is OutcomeClass.FALSE_WARNING, "a warning on since the start"


def test_a_loss_below_the_threshold_counts_as_nominal():
    truths = {"RL": wheel_truth(230.0, 211.6, [PressureEvent(120.0, 211.6)])}  # 8 %
    assert drive_outcomes(truths, NOMINAL, {"RL": 300.0})["RL"].outcome is (
        OutcomeClass.FALSE_WARNING
    )
    assert drive_outcomes(truths, NOMINAL, {})["RL"].outcome is OutcomeClass.CORRECT_SILENCE
    lower = drive_outcomes(truths, NOMINAL, {"RL": 300.0}, loss_threshold_pct=5.0)["RL"]
    assert lower.outcome is OutcomeClass.HIT and lower.true_loss_pct == pytest.approx(8.0)


def test_a_loss_at_an_unknown_time_is_judged_by_its_reading_after_without_a_time():
    truths = {"FR": wheel_truth(230.0, 184.0)}  # 20 % down, nobody noted when
    warned = drive_outcomes(truths, NOMINAL, {"FR": 500.0})["FR"]
    assert warned.outcome is OutcomeClass.HIT and warned.true_loss_pct == pytest.approx(20.0)
    assert warned.loss_start_s is None and warned.detection_time_s is None, warned
    assert warned.lost_pct_when_warned is None, "the pressure at 500 s is not known"
    assert drive_outcomes(truths, NOMINAL, {})["FR"].outcome is OutcomeClass.MISS


def test_the_loss_is_against_the_nominal_not_the_reading_before():
    truths = {"FL": wheel_truth(207.0, 207.0)}  # driven 10 % under its nominal all along
    got = drive_outcomes(truths, NOMINAL, {"FL": 40.0})["FL"]
    assert got.true_loss_pct == pytest.approx(10.0) and got.outcome is OutcomeClass.HIT
    assert (got.loss_start_s, got.detection_time_s) == (0.0, 40.0), "low from the start"
    np.testing.assert_allclose(loss_pct([230.0, 207.0, 253.0], 230.0), [0, 10, -10], atol=1e-12)


def test_the_false_warning_bound_is_the_poisson_upper_limit():
    assert false_warnings_per_hour_upper(0, 3.0) == pytest.approx(-math.log(0.05) / 3, rel=1e-9)
    assert round(false_warnings_per_hour_upper(0, 3.0), 1) == 1.0, "the issue's '1.0 per hour'"
    # Against the definition: the rate at which P(N <= k) = 5 %.
    for k, hours in ((1, 10.0), (4, 2.5)):
        rate = false_warnings_per_hour_upper(k, hours)
        np.testing.assert_allclose(
            stats.poisson.cdf(k, rate * hours), 0.05, rtol=1e-9, err_msg=f"{k} in {hours} h"
        )
    assert false_warnings_per_hour_upper(0, 0.0) is None
    with pytest.raises(ValueError, match="false_warnings"):
        false_warnings_per_hour_upper(-1, 1.0)


# --- the clock and the procedures -------------------------------------------------------------

R141_ONE = Procedure("UN R141: one tire", 20.0, 1, 1, 600.0, 40.0, 120.0)
R141_FOUR = Procedure("UN R141: all four tires", 20.0, 4, 4, 3600.0, 40.0, 120.0)


def profile(*legs: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A 10 Hz speed profile of (seconds, km/h) legs; a leg at 0 km/h is a stop (a gap)."""
    t, v, now = [], [], 0.0
    for seconds, kmh in legs:
        n = round(seconds * 10)
        if kmh > 0:
            t.append(now + np.arange(n) / 10)
            v.append(np.full(n, kmh))
        now += n / 10
    return np.concatenate(t), np.concatenate(v)


def test_the_band_clock_counts_only_driving_in_the_band():
    band = profile_clock(*profile((100, 30.0), (60, 0.0), (200, 80.0), (100, 130.0)))
    clock = band(40.0, 120.0)
    assert clock(0.0, 460.0) == pytest.approx(200.0), "30 km/h, the stop and 130 km/h left out"
    assert clock(200.0, 300.0) == pytest.approx(100.0)
    assert band(0.0, 1e9)(0.0, 460.0) == pytest.approx(400.0), "all driving, not the stop"
    assert clock(300.0, 200.0) == 0.0
    with pytest.raises(ValueError, match="differ in length"):
        profile_clock([0.0, 0.1], [50.0])


def one_tire_drive(
    drive_id: int, warned_at_s: float | None, legs, *, lossy=("RL",)
) -> ProcedureDrive:
    loss = wheel_truth(230.0, 172.5, [PressureEvent(60.0, 172.5)])  # 25 % at 60 s
    truths = {w: (loss if w in lossy else NOMINAL_TRUTH) for w in ("FL", "FR", "RL", "RR")}
    warnings = {w: warned_at_s for w in lossy} if warned_at_s is not None else {}
    t, v = profile(*legs)
    return ProcedureDrive(
        drive_id, drive_outcomes(truths, NOMINAL, warnings), float(t[-1]), profile_clock(t, v)
    )


def test_a_procedure_passes_fails_or_does_not_apply():
    legs = ((60, 50.0), (1200, 90.0))
    passed = judge_procedure(R141_ONE, [one_tire_drive(1, 400.0, legs)])
    assert passed.verdict == "pass" and passed.passed_drive_ids == [1], passed
    late = judge_procedure(
        R141_ONE, [one_tire_drive(1, 400.0, legs), one_tire_drive(2, 800.0, legs)]
    )
    assert late.verdict == "fail" and late.failed_drive_ids == [2], late
    assert any("RL warned after 12.3 min" in r and "limit 10 min" in r for r in late.reasons), late
    silent = judge_procedure(R141_ONE, [one_tire_drive(3, None, legs)])
    assert silent.verdict == "fail" and "not warned within 10 min" in silent.reasons[1], silent
    short = judge_procedure(R141_ONE, [one_tire_drive(4, None, ((60, 50.0), (300, 90.0)))])
    assert short.verdict == "not_applicable" and "not judged, 5.0 min" in short.reasons[1], short
    two = one_tire_drive(5, 300.0, legs, lossy=("RL", "RR"))
    not_its_test = judge_procedure(R141_ONE, [two])
    assert not_its_test.verdict == "not_applicable", "two tires: not its test"
    assert "not 1 tire(s) 20 % or more below nominal" in not_its_test.reasons[-1], not_its_test
    assert judge_procedure(R141_FOUR, [two]).verdict == "not_applicable"


def test_only_driving_in_the_procedures_speed_band_counts():
    # 8 min at 130 km/h after the loss, then 5 min at 90: warned at 13 min of driving.
    legs = ((60, 50.0), (480, 130.0), (600, 90.0))
    drive = one_tire_drive(6, 60.0 + 780.0, legs)
    r141 = judge_procedure(R141_ONE, [drive])
    assert r141.verdict == "pass", f"5 min inside 40-120 km/h: {r141}"
    fmvss = Procedure("FMVSS 138", 25.0, 1, 4, 1200.0, 50.0, 100.0)
    assert judge_procedure(fmvss, [drive]).verdict == "pass"
    wide = Procedure("lab, any speed", 20.0, 1, 1, 600.0, 0.0, 250.0)
    wide_verdict = judge_procedure(wide, [drive])
    assert wide_verdict.verdict == "fail" and "13.0 min" in wide_verdict.reasons[1], wide_verdict


def test_a_drive_with_a_tire_of_no_truth_is_left_out_and_says_so():
    loss = wheel_truth(230.0, 172.5, [PressureEvent(60.0, 172.5)])
    truths = {"FL": wheel_truth(None, None), "FR": NOMINAL_TRUTH, "RL": loss, "RR": NOMINAL_TRUTH}
    t, v = profile((60, 50.0), (1200, 90.0))
    drive = ProcedureDrive(
        9, drive_outcomes(truths, NOMINAL, {"RL": 300.0}), float(t[-1]), profile_clock(t, v)
    )
    verdict = judge_procedure(R141_ONE, [drive])
    assert verdict.verdict == "not_applicable" and "a tire with no truth" in verdict.reasons[-1]


def test_all_four_tires_each_within_the_limit():
    legs = ((60, 50.0), (4000, 90.0))
    four = ("FL", "FR", "RL", "RR")
    assert judge_procedure(R141_FOUR, [one_tire_drive(7, 3000.0, legs, lossy=four)]).verdict == (
        "pass"
    )
    truths = {w: wheel_truth(230.0, 172.5, [PressureEvent(60.0, 172.5)]) for w in four}
    t, v = profile(*legs)
    three_warned = drive_outcomes(truths, NOMINAL, {"FL": 900.0, "FR": 900.0, "RL": 900.0})
    verdict = judge_procedure(
        R141_FOUR, [ProcedureDrive(8, three_warned, float(t[-1]), profile_clock(t, v))]
    )
    assert verdict.verdict == "fail" and "RR not warned within 60 min" in verdict.reasons[1]


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"loss_pct": 0.0}, "loss_pct"),
        ({"tires_min": 3, "tires_max": 2}, "tires_min"),
        ({"tires_max": 5}, "tires_max"),
        ({"time_limit_s": 0.0}, "time_limit_s"),
        ({"speed_min_kmh": 130.0}, "speed_min_kmh"),
    ],
)
def test_a_bad_procedure_is_refused_naming_the_field(fields, name):
    base = {
        "name": "x",
        "loss_pct": 20.0,
        "tires_min": 1,
        "tires_max": 1,
        "time_limit_s": 600.0,
        "speed_min_kmh": 40.0,
        "speed_max_kmh": 120.0,
    }
    with pytest.raises(ValueError, match=name):
        Procedure(**(base | fields))


def test_a_wheel_warned_in_place_of_the_lossy_one_is_not_counted_as_lossy():
    """Review find: the nominal FL, classed wrong wheel, was counted as a lossy tire of
    unknown start, so the drive had no nominal driving at all and the detection table had two
    lossy tires where the truth has one."""
    truths = {"FL": NOMINAL_TRUTH, "RR": wheel_truth(230.0, 172.5, [PressureEvent(60.0, 172.5)])}
    got = drive_outcomes(truths, NOMINAL, {"FL": 200.0})
    assert [w for w, o in got.items() if o.lossy] == ["RR"], got
    assert nominal_driving_s(got, lambda a, b: max(0.0, b - a), 300.0) == 60.0
    assert (
        nominal_driving_s(
            drive_outcomes({"FR": wheel_truth(230.0, 184.0)}, NOMINAL, {}),
            lambda a, b: b - a,
            300.0,
        )
        == 0.0
    ), "a loss at an unknown time: no driving known to be nominal"
    assert (
        nominal_driving_s(
            drive_outcomes({"FL": wheel_truth(None, None)}, NOMINAL, {}), lambda a, b: b - a, 300.0
        )
        == 0.0
    ), "no truth at all"
    assert (
        nominal_driving_s(
            drive_outcomes({"FL": NOMINAL_TRUTH}, NOMINAL, {}), lambda a, b: b - a, 300.0
        )
        == 300.0
    )
