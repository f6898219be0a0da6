"""What the wheel-against-wheel test over recent driving trades: how far below the others a
nominal wheel's mean over a stretch sits, and how soon a leak that begins during learning is
seen, for stretches of 60, 120 and 180 s, against the drive's mean so far.

    python -m bench.window_noise [--seeds 2] [--output docs/window-noise.md]

Every simulated vehicle's nominal scenarios (`nominal_scenarios`: other days, all speeds,
city stops), `--seeds` each, and bench.learning's leak (RR 100 -> 60 % over 20 min from 60 s,
a 25-min drive of the V70), through the whole pipeline in this process.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from datetime import datetime

import numpy as np

from app.pipeline._report import emit
from app.pipeline.judgement import (
    RECENT_MIN_ESTIMATES,
    RECENT_RELATIVE_S,
    RELATIVE_LOW_HZ,
    judge_wheels_against_each_other,
    recent_relative_deviation,
    time_relative_warnings,
)
from app.pipeline.scenarios import VEHICLES, Scenario, drive_scenario, nominal_scenarios
from bench.detection import tracks_and_teeth

SPANS_S = (60.0, 120.0, 180.0)
LEAK = Scenario("RR leak", {"RR": 0.4}, duration_s=1500.0, loss_s=(60.0, 1260.0))


def _one(job: tuple[int, Scenario, int]) -> tuple[int, str, int, dict]:
    v_index, scenario, seed = job
    vehicle = VEHICLES[v_index]
    _, tracks, _ = tracks_and_teeth(vehicle, drive_scenario(vehicle, scenario, seed), seed)
    hz = {w: (t.t_s, t.resonance_hz) for w, t in tracks.items()}
    found: dict = {}
    for span_s in SPANS_S:
        # The verdict's minimum count is for 120 s; other spans keep its density.
        least = round(RECENT_MIN_ESTIMATES * span_s / RECENT_RELATIVE_S)
        grid_s, deviation = recent_relative_deviation(hz, span_s=span_s, min_estimates=least)
        lowest = min(float(np.nanmin(d)) for d in deviation.values())
        rr = deviation.get("RR", np.zeros(0))
        with np.errstate(invalid="ignore"):
            at = np.flatnonzero(rr < -RELATIVE_LOW_HZ)
        found[span_s] = (lowest, float(grid_s[at[0]]) if at.size else None)
    means = {w: float(np.mean(f)) for w, (_, f) in hz.items()}
    so_far = time_relative_warnings(judge_wheels_against_each_other(means), hz)
    warning = so_far.wheels["RR"].warning
    found["so far"] = (None, None if warning is None else warning.at_s)
    return v_index, scenario.name, seed, found


def _lost_pct(at_s: float | None) -> str:
    if at_s is None:
        return "not warned"
    start_s, end_s = LEAK.loss_s or (0.0, 0.0)
    lost = 40.0 * min(1.0, max(0.0, at_s - start_s) / (end_s - start_s))
    return f"{at_s:.0f} s, {lost:.1f} % lost"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.window_noise", description=__doc__)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    nominal = [
        (v, s, 11 + k)
        for v in range(len(VEHICLES))
        for s in nominal_scenarios()
        for k in range(args.seeds)
    ]
    leaks = [(0, LEAK, 61 + k) for k in range(3)]
    with ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(_one, nominal + leaks))
    lines = [
        "# Wheel against wheel over recent driving",
        "",
        f"`python -m bench.window_noise --seeds {args.seeds}` on this machine, "
        f"{datetime.now():%Y-%m-%d}. The verdict uses {RECENT_RELATIVE_S:.0f} s and "
        f"{RELATIVE_LOW_HZ:g} Hz (`app.pipeline.judgement`).",
        "",
        f"## Nominal drives: the lowest a wheel's mean over a stretch sat below the others' "
        f"({len(nominal)} drives)",
        "",
        "| vehicle | drives | " + " | ".join(f"{s:.0f} s" for s in SPANS_S) + " |",
        "|---|---|" + "---|" * len(SPANS_S),
    ]
    for v_index, vehicle in enumerate(VEHICLES):
        mine = [found for v, name, _, found in runs if v == v_index and name != LEAK.name]
        cells = [f"{min(f[s][0] for f in mine):+.2f} Hz" for s in SPANS_S]
        lines.append(f"| {vehicle.name} | {len(mine)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## RR leaks 100 -> 60 % over 20 min from 60 s (bench.learning's scenario): first warned",
        "",
        "| seed | mean so far (before) | " + " | ".join(f"{s:.0f} s" for s in SPANS_S) + " |",
        "|---|---|" + "---|" * len(SPANS_S),
    ]
    for _, name, seed, found in runs:
        if name == LEAK.name:
            cells = [_lost_pct(found[s][1]) for s in SPANS_S]
            lines.append(
                f"| {seed} | {_lost_pct(found['so far'][1])} | " + " | ".join(cells) + " |"
            )
    emit("\n".join(lines) + "\n", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
