"""Benchmark of the service: a simulated 1-hour 4-wheel drive from upload to `done`.

    python -m bench.service [--minutes 60] [--output docs/service-benchmark.md]

Two measurements on the same CSV file (wheel,counter; what a logger writes):

* its parts in one process - upload (stream, hash, parse with pyarrow, pack raw events, one
  transaction; and, timed alone, its parse) and pipeline (the worker's job: every wheel through
  `process_wheel`, results stored);
* end to end through real processes - `python -m app serve` with its embedded worker on
  127.0.0.1, HTTP upload, poll until `done`: the first upload after the server's start, and a
  second drive of the same size (another seed) on the same server.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.drives import ingest
from app.drives import service as drives
from app.pipeline._report import emit
from app.pipeline.simulate import TESTVEHICLE_1, DriveScenario, WheelSetup, simulate_drive
from app.pipeline.vehicle import WHEELS
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker import isolation
from app.worker.tasks import process_drive
from bench.localserver import local_server

BENCH = Actor.local("bench", Via.system)  # the actor its changes are recorded as


def write_drive_csv(path: Path, minutes: float, seed: int = 2027) -> int:
    scenario = DriveScenario(
        duration_s=minutes * 60,
        speed_range_kmh=(40.0, 130.0),
        wheels={w: WheelSetup() for w in WHEELS},
        abs_spec=TESTVEHICLE_1,
    )
    sim = simulate_drive(scenario, seed=seed)
    names, counters = sim.logging_order("counter")
    table = pa.table({"wheel": names, "counter": counters})
    pa_csv.write_csv(table, path, write_options=pa_csv.WriteOptions(quoting_style="none"))
    return int(counters.size)


def in_process_parts(csv_path: Path, data_dir: Path) -> dict[str, float]:
    settings = Settings(data_dir=data_dir)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    vehicle_id = vehicles.create(
        db=db, actor=BENCH, data=VehicleCreate(name="bench", teeth=48, clock_period_s=0.4e-6)
    ).id
    # As a worker does at its start: the job server is running before the first drive.
    isolation.prepare(settings.job_memory_mb)
    started = time.perf_counter()
    ingest.parse_drive_file(csv_path, counter_bits=16, min_events=192)
    parse_s = time.perf_counter() - started
    queued: list[int] = []
    started = time.perf_counter()
    with csv_path.open("rb") as fh:
        drive, _ = drives.upload(
            db=db,
            settings=settings,
            actor=BENCH,
            enqueue=queued.append,
            vehicle_id=vehicle_id,
            source=fh,
            filename=csv_path.name,
            label=None,
            started_at=None,
            pressures_kpa=None,
        )
    upload_s = time.perf_counter() - started
    started = time.perf_counter()
    outcome = process_drive(db, settings, drive.id)
    pipeline_s = time.perf_counter() - started
    db.dispose()
    assert outcome == "done", outcome
    return {"parse": parse_s, "upload": upload_s, "pipeline": pipeline_s}


def end_to_end(csv_paths: Sequence[Path], data_dir: Path) -> list[tuple[float, float]]:
    """(upload -> done, upload -> 202) in s for each file, one after the other, on one freshly
    started server: the first is the first upload after a start, the others are what a running
    server does."""
    timings = []
    with local_server(data_dir) as served, served.client(timeout=120) as client:
        vehicle = client.post(
            "/api/vehicles", json={"name": "bench", "teeth": 48, "clock_period_s": 4e-7}
        ).json()
        time.sleep(2.0)  # let the worker finish starting (migrations, imports)
        for csv_path in csv_paths:
            started = time.perf_counter()
            with csv_path.open("rb") as fh:
                response = client.post(
                    f"/api/vehicles/{vehicle['id']}/drives", files={"file": (csv_path.name, fh)}
                )
            response.raise_for_status()
            accepted_s = time.perf_counter() - started
            drive_id = response.json()["id"]
            while True:
                status = client.get(f"/api/drives/{drive_id}").json()["status"]
                if status in ("done", "failed"):
                    break
                time.sleep(0.02)
            if status != "done":
                raise RuntimeError(f"drive ended {status}")
            timings.append((time.perf_counter() - started, accepted_s))
    return timings


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.service", description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="tpms-bench-") as tmp:
        root = Path(tmp)
        csv_path = root / "drive.csv"
        n_rows = write_drive_csv(csv_path, args.minutes)
        size_mb = csv_path.stat().st_size / 2**20
        parts = [in_process_parts(csv_path, root / f"parts{i}") for i in range(args.repeats)]
        # Two drives of the same size per server (another seed: not a duplicate upload).
        second = root / "drive-2.csv"
        write_drive_csv(second, args.minutes, seed=2028)
        runs = [end_to_end([csv_path, second], root / f"e2e{i}") for i in range(args.repeats)]
    first = [run[0] for run in runs]
    warm = [run[1] for run in runs]
    median = {k: float(np.median([p[k] for p in parts])) for k in parts[0]}
    report = "\n".join(
        [
            "# Benchmark: upload to done",
            "",
            f"Generated by `python -m bench.service --minutes {args.minutes:g}`. A simulated "
            f"{args.minutes:g}-minute 4-wheel drive as CSV (wheel,counter): {n_rows:,} rows, "
            f"{size_mb:.0f} MiB. Medians of {args.repeats} runs on this 2-core machine.",
            "",
            "| part (in one process) | median s |",
            "|---|---:|",
            f"| upload (stream to disk, hash, parse, pack raw events, one transaction) | "
            f"{median['upload']:.2f} |",
            f"| of which parse (pyarrow CSV, validation, split by wheel; timed alone) | "
            f"{median['parse']:.2f} |",
            f"| pipeline (worker job: 4 wheels, results stored) | {median['pipeline']:.2f} |",
            f"| **upload + pipeline** | **{median['upload'] + median['pipeline']:.2f}** |",
            "",
            "End to end over HTTP (`python -m app serve`: web process and embedded worker; "
            "upload -> `done`), each run on a freshly started server:",
            "",
            "| upload | median upload -> `done`, s | runs | median upload -> 202, s |",
            "|---|---:|---|---:|",
            _row("second drive (a server that is running)", warm),
            _row("first drive after the start", first),
            "",
            "The upload request streams the body to disk while hashing it and, a CSV, parsing "
            "it as it arrives; the 202 comes after the commit. The job runs one wheel per "
            "thread in a child process (`TPMS_JOB_MEMORY_MB`), woken from the SQLite queue "
            "(`TPMS_QUEUE_POLL_S`).",
            "",
        ]
    )
    emit(report, args.output)
    return 0


def _row(what: str, timings: Sequence[tuple[float, float]]) -> str:
    totals = [total for total, _ in timings]
    accepted = [upload for _, upload in timings]
    return (
        f"| {what} | **{float(np.median(totals)):.2f}** | "
        + ", ".join(f"{t:.2f}" for t in totals)
        + f" | {float(np.median(accepted)):.2f} |"
    )


if __name__ == "__main__":
    raise SystemExit(main())
