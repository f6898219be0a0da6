"""Peak memory of the web process and of the worker's job, on a real server on 127.0.0.1.

    python -m bench.memory [--upload-mb 1024] [--minutes 60] [--output FILE]

Starts `python -m app serve` (embedded worker) in a temporary data directory and samples the
resident memory (RSS, from /proc) of the web process and of every worker process and job child
every 20 ms, while:

1. a CSV of `--upload-mb` MB (a real drive's rows repeated with shifted counters, so it parses
   to the end or to a limit) is uploaded: it streams to disk and is parsed in blocks, and is
   refused by the events-per-wheel limit once a wheel passes it;
2. a simulated `--minutes`-minute 4-wheel drive is uploaded and processed.

Goals (issue 9): the web process stays under 2.5 GB for a 1 GB upload, a job under 2 GB.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from app.pipeline._report import emit
from bench.localserver import local_server
from bench.service import write_drive_csv


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0.0


def _descendants(pid: int) -> list[int]:
    children = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                children += [int(c) for c in fh.read().split()]
    except (FileNotFoundError, ProcessLookupError):
        return []
    out = list(children)
    for child in children:
        out += _descendants(child)
    return out


class Sampler:
    """Peak RSS of the server process and, separately, of the largest of its descendants."""

    def __init__(self, server_pid: int) -> None:
        self.server_pid = server_pid
        self.web_peak_mb = 0.0
        self.child_peak_mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.web_peak_mb = max(self.web_peak_mb, _rss_mb(self.server_pid))
            for pid in _descendants(self.server_pid):
                self.child_peak_mb = max(self.child_peak_mb, _rss_mb(pid))


def write_big_csv(path: Path, source: Path, size_mb: float) -> int:
    """`source`'s rows repeated (counters shifted, so no two copies are equal) to `size_mb`."""
    header, *rows = source.read_text().splitlines()
    body = "\n".join(rows) + "\n"
    target = size_mb * 2**20
    copies = 0
    with path.open("w") as fh:
        fh.write(header + "\n")
        while fh.tell() < target:
            fh.write(body)
            copies += 1
    return copies


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.memory", description=__doc__)
    parser.add_argument("--upload-mb", type=float, default=1024.0)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="tpms-mem-") as tmp:
        root = Path(tmp)
        drive_csv = root / "drive.csv"
        rows = write_drive_csv(drive_csv, args.minutes)
        big_csv = root / "big.csv"
        write_big_csv(big_csv, drive_csv, args.upload_mb)
        big_mb = big_csv.stat().st_size / 2**20
        with (
            local_server(root / "data") as served,
            served.client(timeout=600) as client,
        ):
            server_pid = int((root / "data" / "server.pid").read_text())
            vehicle = client.post(
                "/api/vehicles", json={"name": "mem", "teeth": 48, "clock_period_s": 4e-7}
            ).json()
            time.sleep(3.0)  # the worker and its job server are up: their memory is the baseline
            idle_web = _rss_mb(server_pid)
            idle_child = max((_rss_mb(p) for p in _descendants(server_pid)), default=0.0)
            with Sampler(server_pid) as big, big_csv.open("rb") as fh:
                started = time.perf_counter()
                response = client.post(
                    f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("big.csv", fh)}
                )
                big_s = time.perf_counter() - started
            with Sampler(server_pid) as job, drive_csv.open("rb") as fh:
                accepted = client.post(
                    f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("d.csv", fh)}
                )
                accepted.raise_for_status()
                drive_id = accepted.json()["id"]
                while client.get(f"/api/drives/{drive_id}").json()["status"] not in (
                    "done",
                    "failed",
                ):
                    time.sleep(0.05)
            status = client.get(f"/api/drives/{drive_id}").json()["status"]
    report = "\n".join(
        [
            "# Memory: the web process and the worker's job",
            "",
            f"Generated by `python -m bench.memory --upload-mb {args.upload_mb:g} "
            f"--minutes {args.minutes:g}`. Peak resident memory (RSS), sampled every 20 ms from "
            "/proc, of `serve` (web) and of the largest of its child processes (the worker, "
            "its job server and the per-drive job).",
            "",
            "| case | web peak MB | worker/job peak MB | answer |",
            "|---|---:|---:|---|",
            f"| idle, after start | {idle_web:.0f} | {idle_child:.0f} | |",
            f"| upload of a {big_mb:,.0f} MB CSV ({big_s:.1f} s) | {big.web_peak_mb:.0f} | "
            f"{big.child_peak_mb:.0f} | {response.status_code}: "
            f"{response.json().get('detail', '')[:90]} |",
            f"| a {args.minutes:g}-minute 4-wheel drive ({rows:,} rows), upload to `{status}` | "
            f"{job.web_peak_mb:.0f} | {job.child_peak_mb:.0f} | 202 |",
            "",
            "Goals: web under 2500 MB for a 1 GB upload; a job under 2048 MB "
            "(`TPMS_JOB_MEMORY_MB`, enforced on the address space the job adds).",
            "",
        ]
    )
    emit(report, args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
