"""Benchmark of `process_wheel` on a simulated one-hour drive, against a per-event Python loop.

    python -m bench.pipeline [--minutes 60] [--repeats 5] [--output docs/benchmark.md]

Both run pinned to one core, in the same process, on the same drive: the vectorised chain on the
whole drive, the loop on its first `--loop-minutes` (it is linear in the events, so events per
second compare directly). The loop does every event-domain stage per event in plain Python
(unwrapping, validity checks, revolution speed, tooth-error sums, corrected speed, kernel
interpolation) and then calls the same resonance track, which works per 2-s block, not per event.
Peak memory is what numpy and Python allocate during the call (tracemalloc), the input excluded.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import tracemalloc
from collections.abc import Sequence
from functools import partial

import numpy as np

from app.pipeline import WheelConfig, process_wheel
from app.pipeline._report import emit
from app.pipeline.events import timeline_from_counter
from app.pipeline.interpolation import UniformSignal, speed_on_grid
from app.pipeline.interpolation import power_gain as interpolation_power_gain
from app.pipeline.simulate import TESTVEHICLE_1, DriveScenario, WheelSetup, simulate_drive
from app.pipeline.tooth_errors import estimate_tooth_errors
from app.pipeline.tracking import resonance_track


def per_event_chain(
    counter: Sequence[int], *, teeth: int, clock_period_s: float, counter_bits: int
) -> tuple[list[float], UniformSignal, int]:
    """The event-domain chain written as loops over events (the baseline), one clean segment."""
    period = 1 << counter_bits
    n = len(counter)
    t = [0.0] * n
    ticks = [0] * n
    for k in range(1, n):
        d = (counter[k] - counter[k - 1]) % period
        ticks[k] = d
        t[k] = t[k - 1] + d * clock_period_s
    bad = 0
    for k in range(2, n - 1):
        a, p, q = ticks[k], ticks[k - 1], ticks[k + 1]
        if a == 0 or a > period // 2 or (abs(a - p) > 0.3 * p and abs(a - q) > 0.3 * q):
            bad += 1
    alpha = 2 * np.pi / teeth
    h = teeth // 2
    sums = [0.0] * teeth
    counts = [0] * teeth
    for k in range(h + 1, n - h):
        w1 = 2 * np.pi / (t[k + h - 1] - t[k - h - 1])
        w2 = 2 * np.pi / (t[k + h] - t[k - h])
        y = alpha - 0.5 * (w1 + w2) * (t[k] - t[k - 1])
        sums[k % teeth] += y
        counts[k % teeth] += 1
    mean = [s / c for s, c in zip(sums, counts, strict=True)]
    inv = [1.0 / c for c in counts]
    mu = sum(mean) / sum(inv)
    delta = [-m + mu * i for m, i in zip(mean, inv, strict=True)]
    fs = 240.0
    n0 = int(np.ceil(t[0] * fs))
    size = int(np.floor(t[-1] * fs)) - n0 + 1
    num = [0.0] * size
    den = [0.0] * size
    for k in range(1, n):
        speed = (alpha + delta[k % teeth]) / (t[k] - t[k - 1])
        mid = 0.5 * (t[k] + t[k - 1])
        u = mid * fs - n0
        base = int(np.floor(u))
        for m in (base, base + 1):
            if 0 <= m < size:
                x = u - m
                w = 0.75 * (1.0 - x * x)
                if w > 0:
                    num[m] += w * speed
                    den[m] += w
    values = np.array([a / b if b > 0 else np.nan for a, b in zip(num, den, strict=True)])
    return delta, UniformSignal(n0 / fs, fs, values), bad


def loop_process(counter: Sequence[int]) -> int:
    spec = TESTVEHICLE_1
    _, uniform, _ = per_event_chain(
        counter,
        teeth=spec.teeth,
        clock_period_s=spec.clock_period_s,
        counter_bits=spec.counter_bits,
    )
    track = resonance_track(
        [uniform],
        min_speed_rad_s=200.0 * 2 * np.pi / spec.teeth,
        input_gain=lambda f: interpolation_power_gain("kernel", f, fs_hz=240.0),
    )
    return int(track.t_s.size)


def stage_times(counter: np.ndarray, repeats: int) -> list[tuple[str, float]]:
    """Median seconds of each stage of `process_wheel`, run as `wheel._process_timeline` runs
    them (the validation and result packing between them is the rest)."""
    spec, config = TESTVEHICLE_1, WheelConfig()
    state: dict = {}

    def events() -> None:
        state["timeline"] = timeline_from_counter(
            counter,
            teeth=spec.teeth,
            clock_period_s=spec.clock_period_s,
            counter_bits=spec.counter_bits,
            config=config.segmentation,
        )

    def tooth_errors() -> None:
        tl = state["timeline"]
        state["estimate"] = estimate_tooth_errors(
            tl.t_s, teeth=spec.teeth, segments=tl.segments, method=config.tooth_error_method
        )

    def speed() -> None:
        tl, est = state["timeline"], state["estimate"]
        state["uniform"] = [
            speed_on_grid(
                tl.t_s[seg.start : seg.stop],
                est.tooth_errors_rad,
                first_tooth=seg.start + 1 + offset,
                fs_hz=config.fs_hz,
                method=config.interpolation,
            )
            for seg, offset in zip(tl.segments, est.tooth_offsets, strict=True)
        ]

    def track() -> None:
        resonance_track(
            state["uniform"],
            config=config.track,
            min_speed_rad_s=config.min_event_rate_hz * 2 * np.pi / spec.teeth,
            input_gain=partial(interpolation_power_gain, config.interpolation, fs_hz=config.fs_hz),
        )

    stages = [
        ("counter -> times, segments (events.py)", events),
        ("tooth errors (tooth_errors.py)", tooth_errors),
        ("corrected speed on the 240 Hz grid (interpolation.py)", speed),
        ("resonance track: high-pass, periodograms, Whittle fits (tracking.py)", track),
    ]
    out = []
    for name, fn in stages:
        fn()  # warm, and the next stage's input
        out.append((name, statistics.median(timed(fn, repeats))))
    return out


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        out.append(time.perf_counter() - started)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.pipeline", description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated drive length")
    parser.add_argument("--loop-minutes", type=float, default=2.0, help="slice for the loop")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", help="also write the report to this Markdown file")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as the goal states

    spec = TESTVEHICLE_1
    scenario = DriveScenario(
        duration_s=args.minutes * 60,
        speed_range_kmh=(40.0, 130.0),
        wheels={"FL": WheelSetup()},
        abs_spec=spec,
    )
    wheel = simulate_drive(scenario, seed=2026).wheels["FL"]
    counter = wheel.counter.astype(np.uint16)  # what a 16-bit ABS logger stores
    n_events = counter.size

    def run() -> None:
        process_wheel(
            counter,
            teeth=spec.teeth,
            clock_period_s=spec.clock_period_s,
            counter_bits=spec.counter_bits,
        )

    run()  # warm caches and scipy's lazy imports
    vec_times = timed(run, args.repeats)
    stages = stage_times(counter, args.repeats)
    vec_median_s = statistics.median(vec_times)
    tracemalloc.start()
    run()
    _, peak_bytes = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    loop_events = int(min(n_events, args.loop_minutes * 60 * n_events / (args.minutes * 60)))
    loop_counter = counter[:loop_events].tolist()
    loop_times = timed(lambda: loop_process(loop_counter), max(3, args.repeats // 2))

    vec_rate = n_events / statistics.median(vec_times)
    loop_rate = loop_events / statistics.median(loop_times)
    report = "\n".join(
        [
            "# Benchmark: `process_wheel`",
            "",
            f"Generated by `python -m bench.pipeline --minutes {args.minutes:g}` on "
            f"{platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}, "
            "pinned to one core. Medians of the repeats; the baseline ran in the same process.",
            "",
            f"Simulated drive: {args.minutes:g} min, 40-130 km/h, {spec.teeth} teeth, "
            f"{spec.clock_period_s * 1e6:g} us clock: {n_events:,} tooth events.",
            "",
            "| chain | events | median time | tooth events / s |",
            "|---|---:|---:|---:|",
            f"| `process_wheel` (vectorised) | {n_events:,} | {statistics.median(vec_times):.3f} s "
            f"| {vec_rate / 1e6:.2f} M |",
            f"| per-event Python loop | {loop_events:,} | {statistics.median(loop_times):.3f} s "
            f"| {loop_rate / 1e6:.3f} M |",
            "",
            f"Speed-up: **{vec_rate / loop_rate:.0f}x** (vectorised / loop, events per second).",
            "",
            f"Peak memory during `process_wheel`: {peak_bytes / 2**20:.0f} MiB, "
            f"**{peak_bytes / n_events:.0f} bytes per event** "
            f"(the input's {counter.nbytes / n_events:.0f} B/event not counted).",
            "",
            "All vectorised timings (s): " + ", ".join(f"{x:.3f}" for x in vec_times),
            "",
            "Where the time goes (each stage alone, medians; the rest is validation and packing):",
            "",
            "| stage | median time | share of `process_wheel` |",
            "|---|---:|---:|",
            *(
                f"| {name} | {seconds * 1e3:.1f} ms | {seconds / vec_median_s:.0%} |"
                for name, seconds in stages
            ),
            "",
        ]
    )
    emit(report, args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
