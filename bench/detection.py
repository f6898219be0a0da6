"""Detection benchmark: pressure losses found (how fast, which wheels) and false alarms per hour.

    python -m bench.detection [--seeds 5] [--nominal-drives 6] [--output docs/detection.md]

Each simulated vehicle (`app.pipeline.scenarios.VEHICLES`: both ABS specs of Table 5.2) is
calibrated from one 5-minute nominal drive. Then every loss scenario runs with `--seeds` seeds
per vehicle, and `--nominal-drives` 15-minute nominal drives per vehicle and nominal scenario
(another day at +0.3 and -0.3 Hz, a random day, city driving with stops) check for false alarms.
Every drive goes through the whole chain (counters -> `process_wheel` -> `assess`), the same
functions the service calls; the calibration's tooth errors are each drive's prior, as in the
worker.

A detection time is seconds of driving from the start of the loss (the drive's start for a tire
that starts low) to the warning. "Correct wheels" counts the runs that warned exactly the lossy
wheels; any other wheel warned is a false alarm. The last part times `GET
/api/drives/{id}/assessment` of a stored 1-hour drive on a real server against `GET
/api/drives/{id}` in the same run.
"""

from __future__ import annotations

import argparse
import functools
import io
import os
import statistics
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from app.pipeline import process_wheel
from app.pipeline._report import emit
from app.pipeline.detection import DetectionConfig, assess
from app.pipeline.nominal import learn_nominal
from app.pipeline.scenarios import (
    CALIBRATION,
    VEHICLES,
    Scenario,
    SimVehicle,
    drive_scenario,
    loss_scenarios,
    nominal_scenarios,
)
from app.pipeline.simulate import simulate_drive
from app.pipeline.tooth_errors import ToothErrorPrior, pool_tooth_errors
from app.pipeline.tracks import WheelTrack


@dataclass(frozen=True)
class Run:
    vehicle: str
    scenario: str
    seed: int
    hours: float
    expected: tuple[str, ...]
    warned: dict[str, float]  # wheel -> warning time, s of driving into the drive
    warned_radius_off: dict[str, float]
    loss_start_s: float
    peak_ratio: float  # largest CUSUM statistic of a wheel that should not warn, / threshold
    loss_at_warning: dict[str, float]  # wheel -> fraction lost when its warning started


def tracks_and_teeth(vehicle: SimVehicle, scenario, seed: int, priors=None):
    sim = simulate_drive(scenario, seed=seed)
    tracks, teeth = {}, {}
    for wheel, w in sim.wheels.items():
        r = process_wheel(
            w.counter.astype(np.int64),
            teeth=vehicle.spec.teeth,
            clock_period_s=vehicle.spec.clock_period_s,
            counter_bits=vehicle.spec.counter_bits,
            tooth_error_prior=(priors or {}).get(wheel),
        )
        tracks[wheel] = WheelTrack(
            r.resonance_t_s,
            r.resonance_hz,
            r.resonance_std_hz,
            r.resonance_speed_rad_s,
            r.speed_t_s,
            r.speed_rad_s,
            r.resonance_bandwidth_hz,
        )
        teeth[wheel] = (r.tooth_errors_rad, r.tooth_error_std_rad)
    return sim, tracks, teeth


# Issue 24's scenarios (tire changes, swaps, re-inflation, learning) run through the product,
# with its worker and stored judgement, rather than this in-process detector.
LEARNING_SECTION = [
    "## Calibration without driver input",
    "",
    "Tire changes, swaps, re-inflation and learning are measured through the product (upload, "
    "worker, change scan, learning, the REST API), not by this in-process detector: "
    "`python -m bench.learning` ([learning.md](learning.md): each scenario and goal, and 20 h "
    "of a fleet's autumn) and `python -m bench.damping` ([damping.md](damping.md): the tires' "
    'damping as the cue for a set of another type). The rules are in the README, "Calibration '
    'without driver input".',
    "",
]


@functools.cache
def calibrate(v_index: int, seed: int = 1):
    """The vehicle's calibration (once per process): its nominal and tooth-error priors."""
    vehicle = VEHICLES[v_index]
    _, tracks, teeth = tracks_and_teeth(vehicle, drive_scenario(vehicle, CALIBRATION, seed), seed)
    nominal = learn_nominal(
        [tracks], names=["calibration"], rolling_radius_m=vehicle.wheel_radius_m
    )
    priors = {}
    for wheel, estimate in teeth.items():
        errors, std = pool_tooth_errors([estimate])
        priors[wheel] = ToothErrorPrior(errors, std)
    return nominal, priors


def one_run(args: tuple[int, Scenario, int]) -> Run:
    v_index, scenario, seed = args
    vehicle = VEHICLES[v_index]
    nominal, priors = calibrate(v_index)
    sim, tracks, _ = tracks_and_teeth(
        vehicle, drive_scenario(vehicle, scenario, seed), seed, priors
    )
    config = DetectionConfig()
    result = assess([tracks], nominal, config=config)
    plain = assess([tracks], nominal, config=replace(config, fuse_radius=False))
    expected = tuple(w for w in sim.wheels if w in scenario.losses)
    warned = {w: v.warning.at_s for w, v in result.wheels.items() if v.warning is not None}
    warned_plain = {w: v.warning.at_s for w, v in plain.wheels.items() if v.warning is not None}
    innocent = [v for w, v in result.wheels.items() if w not in expected]
    peak = max((max(v.absolute.peak, v.relative.peak) for v in innocent), default=0.0)
    loss_start = scenario.loss_s[0] if scenario.loss_s else 0.0
    lost = {}
    for w, at in warned.items():
        truth = sim.wheels[w]
        # The track's clock runs from the wheel's first event; stops shorten it (a lower bound).
        lost[w] = float(1.0 - np.interp(at, truth.truth_t_s, truth.pressure_fraction))
    return Run(
        vehicle=vehicle.name,
        scenario=scenario.name,
        seed=seed,
        hours=float(sim.speed_t_s[-1]) / 3600,
        expected=expected,
        warned=warned,
        warned_radius_off=warned_plain,
        loss_start_s=loss_start,
        peak_ratio=peak / config.threshold,
        loss_at_warning=lost,
    )


def all_jobs(seeds: int, nominal_drives: int) -> list[tuple[int, Scenario, int]]:
    """(vehicle index, scenario, seed) of every drive, the long ones first (so a pool does not
    end waiting on one)."""
    jobs = []
    for v in range(len(VEHICLES)):
        for scenario in loss_scenarios():
            jobs += [(v, scenario, 100 + s) for s in range(seeds)]
        for scenario in nominal_scenarios():
            jobs += [(v, scenario, 500 + s) for s in range(nominal_drives)]
    jobs.sort(key=lambda j: -j[1].duration_s)
    return jobs


def run_all(seeds: int, nominal_drives: int, workers: int) -> list[Run]:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one_run, all_jobs(seeds, nominal_drives), chunksize=1))


def _fmt_times(values: Sequence[float]) -> str:
    if not values:
        return "-"
    return f"{statistics.median(values):.0f} / {max(values):.0f}"


def loss_table(runs: list[Run]) -> list[str]:
    lines = [
        "| scenario | loss | wheels | speed range | detection time, s: median / max "
        "(resonance only) | correct wheels | false alarms / h | loss when warned |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for scenario in loss_scenarios():
        rs = [r for r in runs if r.scenario == scenario.name]
        times, plain, correct, false, lost = [], [], 0, 0, []
        for r in rs:
            if set(r.warned) == set(r.expected):
                correct += 1
            false += len(set(r.warned) - set(r.expected))
            for w in r.expected:
                if w in r.warned:
                    times.append(r.warned[w] - r.loss_start_s)
                    lost.append(r.loss_at_warning[w])
                if w in r.warned_radius_off:
                    plain.append(r.warned_radius_off[w] - r.loss_start_s)
        missed = sum(1 for r in rs for w in r.expected if w not in r.warned)
        hours = sum(r.hours for r in rs)
        loss = max(scenario.losses.values())
        lost_txt = f"{100 * min(lost):.0f}-{100 * max(lost):.0f} %" if lost else "-"
        lines.append(
            f"| {scenario.name} | {100 * loss:.0f} % | {', '.join(sorted(scenario.losses))} | "
            f"{scenario.speed_range_kmh[0]:.0f}-{scenario.speed_range_kmh[1]:.0f} km/h | "
            f"{_fmt_times(times)} ({_fmt_times(plain)})"
            f"{f', {missed} missed' if missed else ''} | {correct} / {len(rs)} | "
            f"{false / hours:.2f} | {lost_txt} |"
        )
    return lines


def nominal_table(runs: list[Run]) -> list[str]:
    lines = [
        "| scenario | drives | hours | false warnings | per hour | largest statistic / threshold |",
        "|---|---|---|---|---|---|",
    ]
    total_hours, total_false = 0.0, 0
    for scenario in nominal_scenarios():
        rs = [r for r in runs if r.scenario == scenario.name]
        hours = sum(r.hours for r in rs)
        false = sum(len(r.warned) for r in rs)
        total_hours += hours
        total_false += false
        lines.append(
            f"| {scenario.name}, {scenario.speed_range_kmh[0]:.0f}-"
            f"{scenario.speed_range_kmh[1]:.0f} km/h | {len(rs)} | {hours:.1f} | {false} | "
            f"{false / hours:.2f} | {max(r.peak_ratio for r in rs):.2f} |"
        )
    lines.append(
        f"| **all nominal** | {sum(1 for r in runs if not r.expected)} | {total_hours:.1f} | "
        f"{total_false} | {total_false / total_hours:.3f} | "
        f"{max(r.peak_ratio for r in runs if not r.expected):.2f} |"
    )
    return lines


def time_assessment(repeats: int = 30) -> dict[str, float]:
    """Median latency of the assessment of a stored 1-hour drive, and of a plain drive read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bench.localserver import local_server

    vehicle = VEHICLES[0]

    def upload(client, vehicle_id, scenario, seed):
        sim = simulate_drive(drive_scenario(vehicle, scenario, seed), seed=seed)
        names, counters = sim.logging_order("counter")
        buffer = io.BytesIO()
        pq.write_table(pa.table({"wheel": names, "counter": counters}), buffer)
        r = client.post(
            f"/api/vehicles/{vehicle_id}/drives",
            files={"file": (f"{scenario.name}.parquet", buffer.getvalue())},
        )
        r.raise_for_status()
        drive_id = r.json()["id"]
        while client.get(f"/api/drives/{drive_id}").json()["status"] not in ("done", "failed"):
            time.sleep(0.5)
        return drive_id

    with (
        tempfile.TemporaryDirectory() as tmp,
        local_server(Path(tmp)) as served,
        served.client(timeout=300) as client,
    ):
        spec = vehicle.spec
        v = client.post(
            "/api/vehicles",
            json={
                "name": vehicle.name,
                "teeth": spec.teeth,
                "clock_period_s": spec.clock_period_s,
                "counter_bits": spec.counter_bits,
                "rolling_radius_m": vehicle.wheel_radius_m,
            },
        ).json()
        cal = upload(client, v["id"], CALIBRATION, 1)
        client.post(f"/api/vehicles/{v['id']}/calibrations", json={"drive_ids": [cal]})
        hour = upload(client, v["id"], Scenario("1-hour drive", duration_s=3600.0), 9)
        timings: dict[str, list[float]] = {"assessment": [], "drive": []}
        for _ in range(repeats):
            for name, path in (
                ("assessment", f"/api/drives/{hour}/assessment"),
                ("drive", f"/api/drives/{hour}"),
            ):
                started = time.perf_counter()
                client.get(path).raise_for_status()
                timings[name].append(time.perf_counter() - started)
    return {k: statistics.median(v) * 1000 for k, v in timings.items()}


def campaign_section(runs: list[Run], args: argparse.Namespace) -> list[str]:
    """The same drives through the product's campaign API, compared wheel by wheel."""
    from bench import detection_campaign as through

    cases = [
        through.Case(f"{VEHICLES[v].name} | {scenario.name} | {seed}", v, scenario, seed)
        for v, scenario, seed in all_jobs(args.seeds, args.nominal_drives)
    ]
    via_api = through.run_through_campaign(cases, workers=args.workers)
    table, disagreements = through.comparison(runs, via_api)
    wheels = 4 * len(runs)
    return [
        "## The same drives through the campaign API",
        "",
        f"`--campaign`: all {len(runs)} drives uploaded as Parquet to a fresh server with "
        f"{args.workers} worker processes, each vehicle calibrated there from the same "
        "calibration drive, every drive's truth noted as an engineer would (the gauge's "
        "readings before and after; a pressure event at a loss's start and end), put in one "
        f"campaign (loss threshold {through.LOSS_THRESHOLD_PCT:g} %) and read from "
        f"`GET /api/campaigns/{{id}}/outcomes`; {via_api['elapsed_s']:.0f} s in all. Each "
        "wheel's class and detection time (s of the log from the loss's start) against the "
        "direct computation above, which reads the simulator's truth (bench/detection_campaign.py "
        f"says how). A wheel agrees when its class is the same and its time within "
        f"{through.SAME_TIME_S:g} s.",
        "",
        *table,
        "",
        f"**{wheels - disagreements} of {wheels} wheels agree.**",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="runs per loss scenario and vehicle")
    parser.add_argument("--nominal-drives", type=int, default=6, help="per scenario and vehicle")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-service", action="store_true", help="skip the HTTP timing")
    parser.add_argument(
        "--campaign",
        action="store_true",
        help="also upload every drive to a server and compare its campaign's outcomes",
    )
    parser.add_argument("--output", help="also write the report here (docs/detection.md)")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    runs = run_all(args.seeds, args.nominal_drives, args.workers)
    elapsed = time.perf_counter() - started
    config = DetectionConfig()
    lines = [
        "# Detection benchmark",
        "",
        "`python -m bench.detection"
        + (f" --seeds {args.seeds}" if args.seeds != 5 else "")
        + (f" --nominal-drives {args.nominal_drives}" if args.nominal_drives != 6 else "")
        + "`: simulated drives through the whole chain and the detector the service uses. "
        f"{len(runs)} drives, {sum(r.hours for r in runs):.1f} h of driving, simulated and "
        f"judged in {elapsed:.0f} s on {args.workers} processes.",
        "",
        "Vehicles: " + "; ".join(v.name for v in VEHICLES) + ", each calibrated from one "
        "5-minute nominal drive (50-110 km/h). Every drive has the realistic nuisances "
        "(`Nuisances.realistic()`: road surfaces changing every 1-2 min, the engine's 2nd "
        "order on the front wheels, wheel imbalance, curves, traction slip, rolling-radius "
        "jitter), a resonance speed slope of -0.005 Hz per km/h, -0.1 Hz per % of pressure, and "
        "a day drift drawn from ±0.3 Hz unless the scenario fixes it. Detector: "
        f"common drift allowance {config.common_drift_hz} Hz, wheel allowance "
        f"{config.wheel_drift_hz} Hz, threshold {config.threshold}.",
        "",
        f"## Pressure losses ({args.seeds} seeds x {len(VEHICLES)} vehicles each)",
        "",
        *loss_table(runs),
        "",
        "Detection time: from the start of the loss (the drive's start for a tire that starts "
        "low) to the warning, in seconds of driving; in brackets without the wheel-radius "
        "fusion. Loss when warned: the pressure already lost when the warning started.",
        "",
        f"## Nominal driving ({args.nominal_drives} drives x {len(VEHICLES)} vehicles each)",
        "",
        *nominal_table(runs),
        "",
        "Largest statistic / threshold: the highest CUSUM statistic any wheel reached, as a "
        "share of the alarm threshold (1.0 would be a false warning).",
        "",
    ]
    if args.campaign:
        lines += campaign_section(runs, args)
    if not args.no_service:
        ms = time_assessment()
        lines += [
            "## Assessing a stored 1-hour drive (real server, SQLite, HTTP on 127.0.0.1)",
            "",
            "| request | median of 30 |",
            "|---|---|",
            f"| `GET /api/drives/{{id}}/assessment` | {ms['assessment']:.1f} ms |",
            f"| `GET /api/drives/{{id}}` (baseline, same run) | {ms['drive']:.1f} ms |",
            f"| ratio | {ms['assessment'] / ms['drive']:.1f}x |",
            "",
        ]
    lines += LEARNING_SECTION
    emit("\n".join(lines), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
