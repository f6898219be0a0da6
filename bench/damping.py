"""What the tires' damping tells the change finder: how far a drive's bandwidths move from a
calibration's on the same tires, on a set damped otherwise, and on four tires losing pressure.

    python -m bench.damping [--seeds 4] [--output docs/damping.md]

Each simulated vehicle is calibrated from one 5-minute drive (`CALIBRATION`, damping 10 /s),
then driven 5-minute drives (50-110 km/h, the day's drift ±0.3 Hz) through the whole pipeline
in this process; each row is `app.pipeline.changes.bandwidth_change` and `find_change` of
those drives against the calibration, as the worker's change scan reads them.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from datetime import datetime

import numpy as np

from app.pipeline._report import emit
from app.pipeline.changes import BANDWIDTH_CHANGE, bandwidth_change, drive_levels, find_change
from app.pipeline.nominal import learn_nominal
from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario, drive_scenario
from app.pipeline.vehicle import WHEELS, speed_kmh
from bench.detection import tracks_and_teeth

FIVE_MIN = Scenario("nominal", duration_s=300.0, speed_range_kmh=(50.0, 110.0))
# (label, damping of the set, pressure lost on all four, the set's resonances against the old)
CASES = (
    ("the calibrated set", 10.0, 0.0, 0.0),
    ("another compound, damped 30 % less", 7.0, 0.0, 0.0),
    ("another compound, damped 40 % more", 14.0, 0.0, 0.0),
    ("another compound, damped 40 % more, 1 Hz lower", 14.0, 0.0, -1.0),
    ("the calibrated set, all four 10 % low", 10.0, 0.1, 0.0),
    ("the calibrated set, all four 20 % low", 10.0, 0.2, 0.0),
)


def _tracks(
    v_index: int, scenario: Scenario, seed: int, damping_per_s: float, shift_hz: float = 0.0
):
    vehicle = VEHICLES[v_index].with_tires(
        shifts_hz=dict.fromkeys(WHEELS, shift_hz), damping_per_s=damping_per_s
    )
    _, tracks, _ = tracks_and_teeth(vehicle, drive_scenario(vehicle, scenario, seed), seed)
    return tracks


def _one(job: tuple[int, int, int, float, float, float]) -> tuple[int, int, int, dict]:
    v_index, case, seed, damping, lost, shift_hz = job
    vehicle = VEHICLES[v_index]
    calibration = _tracks(v_index, CALIBRATION, 1, 10.0)
    nominal = learn_nominal(
        [calibration], names=["calibration"], rolling_radius_m=vehicle.wheel_radius_m
    )
    scenario = replace(FIVE_MIN, losses=dict.fromkeys(WHEELS, lost) if lost else {})
    tracks = _tracks(v_index, scenario, seed, damping, shift_hz)
    levels = drive_levels(tracks, nominal)
    spread = []  # single estimates' scatter about the wheel's median, relative
    for track in tracks.values():
        keep = speed_kmh(track.speed_rad_s, vehicle.wheel_radius_m) >= 30.0
        bw = track.bandwidth_hz[keep]
        spread.append(float(np.std(bw / np.median(bw))))
    finding = find_change(levels, nominal)
    drive_bw = {w: levels[w].bandwidth_hz or np.nan for w in WHEELS}
    record_bw = {w: nominal.wheels[w].bandwidth_hz or np.nan for w in WHEELS}
    return (
        v_index,
        case,
        seed,
        {
            "change": bandwidth_change(levels, nominal),
            "wheel_moves": [drive_bw[w] / record_bw[w] - 1.0 for w in WHEELS],
            "estimate_spread": float(np.mean(spread)),
            "kind": finding.kind,
            "confirm": finding.confirm,
            "bandwidth_hz": float(np.mean(list(drive_bw.values()))),
        },
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.damping", description=__doc__)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    jobs = [
        (v, c, 31 + k, damping, lost, shift_hz)
        for v in range(len(VEHICLES))
        for c, (_, damping, lost, shift_hz) in enumerate(CASES)
        for k in range(args.seeds)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(_one, jobs))
    lines = [
        "# What the tires' damping tells the change finder",
        "",
        f"`python -m bench.damping --seeds {args.seeds}` on this machine, "
        f"{datetime.now():%Y-%m-%d}. Each vehicle calibrated from one 5-minute drive at the "
        "simulator's damping of 10 /s; then 5-minute drives (50-110 km/h, the day ±0.3 Hz), "
        f"{args.seeds} seeds a row. The change finder calls a set another type when every wheel "
        f"moved the same way by {BANDWIDTH_CHANGE:.0%} or more (`bandwidth_change`, the least "
        "moved wheel).",
        "",
        "| vehicle | drives | bandwidth (mean of wheels) | each wheel's move, range "
        "| bandwidth_change, range | found |",
        "|---|---|---|---|---|---|",
    ]
    for v_index, vehicle in enumerate(VEHICLES):
        for c, (label, *_) in enumerate(CASES):
            mine = [r for v, case, _, r in runs if v == v_index and case == c]
            moves = [m for r in mine for m in r["wheel_moves"]]
            changes = [r["change"] for r in mine]
            found = sorted(
                {
                    "nothing"
                    if r["kind"] is None
                    else f"{r['kind']}{' (to confirm)' if r['confirm'] else ''}"
                    for r in mine
                }
            )
            lines.append(
                f"| {vehicle.name}: {label} | {len(mine)} "
                f"| {np.mean([r['bandwidth_hz'] for r in mine]):.2f} Hz "
                f"| {min(moves):+.1%} to {max(moves):+.1%} "
                f"| {min(changes):+.1%} to {max(changes):+.1%} | {', '.join(found)} |"
            )
    spread = np.mean([r["estimate_spread"] for *_, r in runs])
    lines += [
        "",
        f"A single estimate's bandwidth scatters by {spread:.0%} about its wheel's median "
        "(tests/pipeline/tracks_helpers.py draws 15 %). The simulator's damping does not depend "
        "on pressure, so the rows of tires losing pressure show only that the rule does not "
        "invent a change; a real tire may damp otherwise when soft, which is why a set whose "
        "damping moved while all four resonances fell is only proposed, for an engineer to "
        "confirm.",
    ]
    emit("\n".join(lines) + "\n", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
