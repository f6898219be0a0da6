"""Where the test suite's CPU goes: reads the lines `TPMS_SUITE_CPU=<file> pytest ...` wrote
(tests/conftest.py) and ranks modules and tests by CPU seconds, their own and their processes'.

    TPMS_SUITE_CPU=/tmp/cpu.jsonl make test && python -m bench.suite_cpu /tmp/cpu.jsonl

On 2 cores a suite of N CPU seconds cannot take less than N / 2 s of wall time, so this, not the
wall-time `--durations` (which other tests' load stretches), says what to make cheaper.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path)
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    tests = [json.loads(line) for line in args.log.read_text().splitlines() if line.strip()]
    by_module: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0])
    for test in tests:
        row = by_module[test["test"].split("::")[0]]
        row[0] += test["cpu_s"]
        row[1] += test["wall_s"]
        row[2] += 1
    total_cpu = sum(t["cpu_s"] for t in tests)
    print(f"{len(tests)} tests, {total_cpu:.0f} CPU s (>= {total_cpu / 2 / 60:.1f} min on 2 cores)")
    print(f"\n{'CPU s':>8} {'share':>6} {'wall s':>8} {'tests':>6}  module")
    for module, (cpu, wall, n) in sorted(by_module.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"{cpu:8.1f} {cpu / total_cpu:6.1%} {wall:8.1f} {n:6d}  {module}")
    ends: dict[str, float] = defaultdict(float)
    for test in tests:
        if "ended_at" in test:
            ends[test["worker"]] = max(ends[test["worker"]], test["ended_at"])
    if ends:  # the tail: how long before the last one each worker ran out of modules
        last = max(ends.values())
        print(
            "\nworker idle at the end (s): "
            + ", ".join(f"{worker} {last - end:.0f}" for worker, end in sorted(ends.items()))
        )
    print(f"\n{'CPU s':>8} {'wall s':>8}  test")
    for test in sorted(tests, key=lambda t: -t["cpu_s"])[: args.top]:
        print(f"{test['cpu_s']:8.1f} {test['wall_s']:8.1f}  {test['test']}")


if __name__ == "__main__":
    main()
