"""Where a command's CPU goes, by kind of process: runs it (`make test` by default), samples
every process started meanwhile from /proc twice a second, and sums each one's CPU by what it
is (`python -m app serve`, the job server, Chromium, PostgreSQL, pytest's workers, ...).

    python -m bench.suite_processes [--output docs/suite-cpu.md] [-- make test]

`bench.suite_cpu` ranks tests by their process's CPU and its reaped children's, which charges
the session's servers to whichever test ends last; this counts each process once, by itself.
A process shorter than the sampling interval is missed, so the sum is a floor.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from app.pipeline._report import emit
from app.worker.isolation import JOB_NAME, JOB_SERVER_NAME

TICKS_S = os.sysconf("SC_CLK_TCK")
INTERVAL_S = 0.5


def _boot_time_s() -> float:
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith("btime "):
            return float(line.split()[1])
    raise RuntimeError("no btime in /proc/stat")


def proc_stat(pid: str) -> tuple[int, float, float] | None:
    """(parent pid, CPU s, start time s since boot) of a process, None once it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm)"
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / TICKS_S, int(fields[19]) / TICKS_S


def _cmdline(pid: str) -> list[str] | None:
    # Read once per process: reading it takes the process's memory-map lock, which a busy
    # multi-threaded process (Chromium, numba) then waits for.
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


PREFORK_SERVERS = "prefork servers (the tests')"


def _comm(pid: str) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


JOB_SERVERS = "job server and its jobs (forkserver)"


def may_be_a_fork(cmdline: list[str]) -> bool:
    """A process whose name may tell more than its command line: a fork of the tests' prefork
    server or of a `python -m app` process."""
    return "tests.prefork" in " ".join(cmdline) or cmdline[1:3] == ["-m", "app"]


def kind(cmdline: list[str], comm: str = "") -> str:
    """What a process is, from its command line and its name (/proc/PID/comm). A fork keeps
    its parent's command line and names itself "app COMMAND" (app.core.forking): the commands
    the tests fork from their prefork server (tests/prefork.py), the worker `serve` forks,
    and the job server ("app jobs") a worker forks."""
    line = " ".join(cmdline)
    if not cmdline:
        return "(no command line)"
    if comm.startswith("app ") and may_be_a_fork(cmdline):
        return JOB_SERVERS if comm in (JOB_SERVER_NAME, JOB_NAME) else "python -m " + comm
    if "tests.prefork" in line:
        return PREFORK_SERVERS
    if "forkserver" in line:
        return JOB_SERVERS
    if "resource_tracker" in line:
        return "multiprocessing resource tracker"
    if "-m" in cmdline and cmdline[cmdline.index("-m") + 1 : cmdline.index("-m") + 2] == ["app"]:
        sub = cmdline[cmdline.index("-m") + 2 : cmdline.index("-m") + 3] or ["?"]
        return f"python -m app {sub[0]}"
    if "execnet" in line or "exec(eval(sys.stdin.readline()))" in line:
        return "pytest-xdist workers (the tests themselves)"
    if "pytest" in line:
        return "pytest"
    if "multiprocessing" in line:
        return "multiprocessing children"
    name = os.path.basename(cmdline[0])
    # `python -m MODULE`: by the module's package, not by a word in the line ("pip" is in
    # "app.pipeline.warmup").
    module = cmdline[cmdline.index("-m") + 1].split(".")[0] if "-m" in cmdline[:-1] else ""
    for known in ("postgres", "redis", "chrom", "node", "mypy", "ruff", "moto", "pip"):
        if known in name or (name.startswith("python") and module == known):
            return {"chrom": "chromium"}.get(known, known)
    if name.startswith("python"):
        return "python " + " ".join(" ".join(cmdline[1:3]).split())[:50]
    return name


def sample(stop: threading.Event, since_s: float) -> dict[tuple[str, float], tuple[str, float]]:
    """(pid, start) -> (kind, CPU s) of every process started after `since_s` (since boot)."""
    seen: dict[tuple[str, float], tuple[str, float]] = {}
    forks: dict[tuple[str, float], list[str]] = {}  # their command lines
    own = str(os.getpid())
    while not stop.is_set():
        for pid in os.listdir("/proc"):
            if not pid.isdigit() or pid == own:
                continue
            stat = proc_stat(pid)
            if stat is None or stat[2] < since_s:
                continue
            _, cpu_s, started_s = stat
            key = (pid, started_s)
            if key in forks:  # named again: a fork may be seen before it names itself
                seen[key] = (kind(forks[key], _comm(pid)), cpu_s)
            elif key in seen:
                seen[key] = (seen[key][0], cpu_s)
            elif (cmdline := _cmdline(pid)) is not None:
                if may_be_a_fork(cmdline):
                    forks[key] = cmdline
                seen[key] = (kind(cmdline, _comm(pid)), cpu_s)
        stop.wait(INTERVAL_S)
    return seen


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.suite_processes", description=__doc__)
    parser.add_argument("--output")
    parser.add_argument("command", nargs="*", default=["make", "test"])
    args = parser.parse_args(argv)
    since_s = time.time() - _boot_time_s() - 1.0
    stop = threading.Event()
    result: dict = {}
    sampler = threading.Thread(target=lambda: result.update(sample(stop, since_s)), daemon=True)
    sampler.start()
    started = time.monotonic()
    code = subprocess.call(args.command)
    wall_s = time.monotonic() - started
    stop.set()
    sampler.join()
    by_kind: dict[str, list[float]] = defaultdict(lambda: [0.0, 0])
    for what, cpu_s in result.values():
        by_kind[what][0] += cpu_s
        by_kind[what][1] += 1
    total_s = sum(cpu for cpu, _ in by_kind.values())
    lines = [
        "# Where the test suite's CPU goes",
        "",
        f"`python -m bench.suite_processes -- {' '.join(args.command)}` on this 2-core machine: "
        f"{wall_s / 60:.1f} min of wall time (exit {code}), **{total_s:.0f} CPU s** in the "
        f"processes it started (at least {total_s / 2 / 60:.1f} min on 2 cores even with both "
        "busy all the time).",
        "",
        "| CPU s | share | processes | kind |",
        "|---:|---:|---:|---|",
        *(
            f"| {cpu:.0f} | {cpu / total_s:.1%} | {n:.0f} | {what} |"
            for what, (cpu, n) in sorted(by_kind.items(), key=lambda kv: -kv[1][0])
            if cpu >= 1.0
        ),
        "",
    ]
    emit("\n".join(lines), args.output)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
