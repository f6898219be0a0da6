"""bench.detection_campaign's reading of a direct run, the truth it notes, and its comparison:
the cross-check of docs/detection.md is only as good as these."""

from __future__ import annotations

from app.pipeline.scenarios import Scenario
from bench.detection import Run
from bench.detection_campaign import comparison, direct_classes, truth_of


def run(expected=(), warned=None, loss_start_s=0.0, scenario="s", seed=1) -> Run:
    return Run("V70", scenario, seed, 0.1, tuple(expected), warned or {}, {}, loss_start_s, 0.0, {})


def test_each_class_is_read_as_the_outcome_rules_say():
    assert direct_classes(run(["RL"], {"RL": 14.0}, loss_start_s=2.0)) == {
        "FL": ("correct_silence", None),
        "FR": ("correct_silence", None),
        "RL": ("hit", 12.0),
        "RR": ("correct_silence", None),
    }
    missed = direct_classes(run(["RL"], {}))
    assert missed["RL"] == ("miss", None), missed
    swapped = direct_classes(run(["RL"], {"RR": 30.0}))
    assert swapped["RL"] == ("wrong_wheel", None) and swapped["RR"] == ("wrong_wheel", None)
    early = direct_classes(run(["FR"], {"FR": 100.0}, loss_start_s=120.0))
    assert early["FR"] == ("false_warning", None), "warned before its loss began"
    nominal = direct_classes(run([], {"FL": 5.0}))
    assert nominal["FL"] == ("false_warning", None), nominal


def test_the_truth_noted_is_the_gauge_before_and_after_and_a_loss_during_the_drive():
    low = truth_of(Scenario("low", losses={"RL": 0.2}))
    assert low == (
        {
            "FL": {"before": 220.0, "after": 220.0},
            "FR": {"before": 220.0, "after": 220.0},
            "RL": {"before": 176.0, "after": 176.0},
            "RR": {"before": 220.0, "after": 220.0},
        },
        [],
    ), low
    pressures, events = truth_of(Scenario("leak", losses={"FR": 0.4}, loss_s=(120.0, 1320.0)))
    assert pressures["FR"] == {"before": 220.0, "after": 132.0}, pressures
    assert [(e["t_s"], e["wheel"], e["pressure_kpa"]) for e in events] == [
        (120.0, "FR", 220.0),
        (1320.0, "FR", 132.0),
    ], events


def test_a_wheel_of_another_class_or_time_is_counted_as_a_disagreement():
    runs = [
        run(["RL"], {"RL": 14.0}, scenario="20 %", seed=1),
        run(["RL"], {"RL": 16.0}, scenario="20 %", seed=2),
    ]
    silent = ("correct_silence", None)
    same = {"FL": silent, "FR": silent, "RL": ("hit", 14.0), "RR": silent}
    via_api = {"V70 | 20 % | 1": same, "V70 | 20 % | 2": same | {"RL": ("hit", 16.0)}}
    table, disagreements = comparison(runs, via_api)
    assert disagreements == 0 and table[-1].endswith("| 8 / 8 |"), table
    via_api["V70 | 20 % | 2"] = same | {"RL": ("hit", 17.0)}
    _, later = comparison(runs, via_api)
    via_api["V70 | 20 % | 2"] = same | {"RL": ("miss", None)}
    _, missed = comparison(runs, via_api)
    assert (later, missed) == (1, 1), (later, missed)
