"""What a worker's start costs with its processes forked (app.core.forking) and with each one a
new interpreter, measured in the same run.

    python -m bench.fork_starts [--repeats 5] [--output docs/fork-starts.md]

Each case runs in a fresh interpreter of its own, so the caches of one do not help the next:

- **the job server**: `app.worker.isolation.prepare`, the worker's first step (after its
  imports, `app.worker.runner`), until the job server has imported and warmed the pipeline and
  run its first job. Forked, the server is a copy of the worker; "exec'd" is multiprocessing's
  own start, a new interpreter, which the worker falls back to when another thread runs (one is
  started here to make it so). CPU is the job server's own, from /proc, when it is ready; wall
  is `prepare`'s.
- **the embedded worker's imports**: what `python -m app worker` imports (`app.worker.runner`),
  in a new interpreter (an exec'd worker) and in one that has imported what `serve` has
  (`app.main`, uvicorn) first, which is where a worker forked from serve starts.

Medians of `--repeats`; the ratio is forked over exec'd.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from app.pipeline._report import emit

REPO = Path(__file__).resolve().parents[1]

JOB_SERVER = """
import json, os, sys, threading, time
from multiprocessing import forkserver
if sys.argv[1] == "exec":  # another thread: the worker cannot fork, multiprocessing execs
    stop = threading.Event()
    threading.Thread(target=stop.wait, daemon=True).start()
import app.worker.runner  # what the worker has imported when it calls prepare
from app.worker import isolation
start = time.monotonic()
isolation.prepare(512)
wall_s = time.monotonic() - start
pid = forkserver._forkserver._forkserver_pid
with open(f"/proc/{pid}/stat") as fh:
    fields = fh.read().rsplit(")", 1)[1].split()
with open(f"/proc/{pid}/comm") as fh:
    name = fh.read().strip()
print(json.dumps({"cpu_s": (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"),
                  "wall_s": wall_s, "name": name}))
"""

WORKER_IMPORTS = """
import json, sys, time
if sys.argv[1] == "fork":  # what serve has imported when it forks its worker
    import uvicorn, app.main, app.cli
start = time.process_time()
import app.worker.runner
print(json.dumps({"cpu_s": time.process_time() - start}))
"""


def _run(script: str, mode: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", script, mode],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(done.stdout.splitlines()[-1])


def measure(repeats: int) -> dict[str, dict[str, list[dict]]]:
    results: dict[str, dict[str, list[dict]]] = {"job server": {}, "worker imports": {}}
    for _ in range(repeats):  # interleaved: a slow spell of the machine hits both modes
        for mode in ("exec", "fork"):
            results["job server"].setdefault(mode, []).append(_run(JOB_SERVER, mode))
            results["worker imports"].setdefault(mode, []).append(_run(WORKER_IMPORTS, mode))
    return results


def report(results: dict[str, dict[str, list[dict]]], repeats: int) -> str:
    def median(case: str, mode: str, key: str) -> float:
        return statistics.median(r[key] for r in results[case][mode])

    def names(mode: str) -> str:
        return ", ".join(sorted({f"`{r['name']}`" for r in results["job server"][mode]}))

    lines = [
        "# What a worker's start costs, forked and exec'd",
        "",
        f"`python -m bench.fork_starts --repeats {repeats}` on this machine: medians of "
        f"{repeats} fresh interpreters per case, the two modes interleaved. In `ps`, the "
        f"forked job server is {names('fork')}, the exec'd one {names('exec')}.",
        "",
        "| case | exec'd | forked | forked / exec'd |",
        "|---|---:|---:|---:|",
    ]
    for case, key, unit in (
        ("job server", "cpu_s", "CPU s of the job server, ready"),
        ("job server", "wall_s", "s until the worker's first job has run"),
        ("worker imports", "cpu_s", "CPU s of the worker's imports"),
    ):
        exec_value, fork_value = median(case, "exec", key), median(case, "fork", key)
        lines.append(
            f"| {case}: {unit} | {exec_value:.2f} | {fork_value:.2f} | "
            f"{fork_value / exec_value:.2f} |"
        )
    lines += [
        "",
        "A worker `serve` forks pays the last row's forked figure instead of the exec'd one,",
        "and its job server the first row's; a worker restarted after a death is exec'd.",
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.fork_starts", description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", help="also write the report here (docs/fork-starts.md)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    emit(report(measure(args.repeats), args.repeats), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
