"""Reprocessing a fleet with one worker process and with two, the web idle, on 127.0.0.1.

    python -m bench.reprocess [--hours 100] [--drive-minutes 60] [--vehicles 5] [--rounds 2]
                              [--output docs/reprocess.md]

One simulated drive is uploaded and processed for real, then copied in the database with its
raw events (new ids and hashes) until the fleet holds `--hours` drive-hours over `--vehicles`
vehicles. Each round times `POST /api/reprocess` (every drive) to the run's end with one
`python -m app worker` process and then with two, on the same data directory (the web server
runs without a worker of its own and only answers the progress polls); the rounds alternate so
that a drift of the machine touches both alike. The machine's busy cores over each run (from
/proc/stat) say what limits the second worker.
"""

from __future__ import annotations

import argparse
import os
import secrets
import statistics
import tempfile
import time
from collections.abc import Sequence
from datetime import datetime, timedelta
from pathlib import Path

import httpx
import sqlalchemy as sa

from app.core.config import Settings
from app.core.db import Database
from app.pipeline._report import emit
from bench.localserver import local_server
from bench.scale import _insert
from bench.service import write_drive_csv

T0 = datetime(2026, 3, 2, 8)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.reprocess", description=__doc__)
    parser.add_argument("--hours", type=float, default=100.0)
    parser.add_argument("--drive-minutes", type=float, default=60.0)
    parser.add_argument("--vehicles", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    drives = max(1, round(args.hours * 60 / args.drive_minutes))
    with tempfile.TemporaryDirectory(prefix="tpms-reprocess-") as tmp:
        data_dir = Path(tmp) / "data"
        with local_server(data_dir, workers=1) as served, served.client(timeout=600) as api:
            _fleet(api, data_dir, drives, args.vehicles, args.drive_minutes)
        runs: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
        for _ in range(args.rounds):
            for workers in (1, 2):
                with (
                    local_server(data_dir, workers=workers) as served,
                    served.client(timeout=600) as api,
                ):
                    runs[workers].append(_timed_run(api, workers, drives))
    one = statistics.median(s for s, _ in runs[1])
    two = statistics.median(s for s, _ in runs[2])
    busy = {w: statistics.median(c for _, c in r) for w, r in runs.items()}
    lines = [
        "# Reprocessing a fleet: one worker process against two",
        "",
        f"`python -m bench.reprocess --hours {args.hours:g} --drive-minutes "
        f"{args.drive_minutes:g} --vehicles {args.vehicles} --rounds {args.rounds}` on this "
        f"2-core machine, {datetime.now():%Y-%m-%d}: {drives} drives of "
        f"{args.drive_minutes:g} min ({drives * args.drive_minutes / 60:g} drive-hours, 4 "
        f"wheels each) over {args.vehicles} vehicles, every drive reprocessed by one "
        "`POST /api/reprocess`; the web idle but for one progress poll every 0.5 s. Medians of "
        f"{args.rounds} alternating rounds.",
        "",
        "| worker processes | run, s (each round) | median | per drive-hour | busy cores |",
        "|---|---|---|---|---|",
    ]
    for workers, median_s in ((1, one), (2, two)):
        each = ", ".join(f"{s:.1f}" for s, _ in runs[workers])
        lines.append(
            f"| {workers} | {each} | {median_s:.1f} s | "
            f"{median_s / (drives * args.drive_minutes / 60):.2f} s | "
            f"{busy[workers]:.2f} of {os.cpu_count()} |"
        )
    cores = os.cpu_count() or 1
    core_s = {w: busy[w] * (one if w == 1 else two) for w in (1, 2)}
    floor = core_s[2] / cores / one  # every core busy with the work two workers needed
    lines += [
        "",
        f"**Two workers take {two / one:.2f} of the time of one.** One worker process already "
        f"keeps {busy[1]:.2f} of the {cores} cores busy: its job runs a drive's four wheels on "
        "two threads (the pipeline's kernels release the GIL), and only the serial parts of "
        "each job (the claim, reading the raw events, the one transaction that stores the "
        "results, the next wake-up) leave a core idle. A second process fills those gaps "
        f"({busy[2]:.2f} of {cores} busy). The run needs {core_s[1]:.0f} core-seconds with "
        f"one worker and {core_s[2]:.0f} with two, so here the cores are the limit: with "
        f"every core busy no number of workers could go below {floor:.2f} of one worker's "
        "time. The goal of 0.6 needs a machine where one worker leaves more than 40 % of the "
        "cores idle (4 cores and more): there the window, two drives per live worker thread "
        "(`app.reprocessing.service.window_for`), keeps every worker process on every machine "
        "busy.",
        "",
    ]
    emit("\n".join(lines), args.output)
    return 0


def _fleet(api: httpx.Client, data_dir: Path, drives: int, vehicles: int, minutes: float) -> None:
    ids = [
        api.post(
            "/api/vehicles",
            json={"name": f"car {n + 1}", "teeth": 48, "clock_period_s": 4e-7},
        ).json()["id"]
        for n in range(vehicles)
    ]
    path = data_dir / "template.csv"
    write_drive_csv(path, minutes, seed=300)
    with path.open("rb") as fh:
        made = api.post(
            f"/api/vehicles/{ids[0]}/drives",
            files={"file": (path.name, fh)},
            data={"started_at": T0.isoformat()},
        )
    assert made.status_code == 202, made.text
    template = made.json()["id"]
    while (status := api.get(f"/api/drives/{template}").json()["status"]) not in ("done", "failed"):
        time.sleep(0.5)
    assert status == "done", template
    path.unlink()
    db = Database.from_settings(Settings(data_dir=data_dir))
    try:
        _copy(db, template, ids, drives - 1)
    finally:
        db.dispose()


def _copy(db: Database, template: int, vehicle_ids: list[int], n: int) -> None:
    """`n` copies of the template with its raw events, spread over the vehicles a day apart."""
    meta = sa.MetaData()
    drive = sa.Table("drive", meta, autoload_with=db.write_engine)
    wheel = sa.Table("drive_wheel", meta, autoload_with=db.write_engine)
    with db.write_session() as session:
        row = dict(session.execute(sa.select(drive).where(drive.c.id == template)).mappings().one())
        wheels = [
            {k: v for k, v in w.items() if k != "id"}
            for w in session.execute(
                sa.select(wheel).where(wheel.c.drive_id == template)
            ).mappings()
        ]
        for k in range(1, n + 1):
            copy = row | {
                "vehicle_id": vehicle_ids[k % len(vehicle_ids)],
                "content_sha256": secrets.token_hex(32),
                "started_at": T0 + timedelta(days=k),
            }
            del copy["id"]
            new_id = _insert(session, drive, copy)
            session.execute(wheel.insert(), [w | {"drive_id": new_id} for w in wheels])


def _busy_jiffies() -> tuple[int, int]:
    """(busy, total) CPU jiffies of the whole machine so far."""
    with open("/proc/stat") as fh:
        values = [int(v) for v in fh.readline().split()[1:]]
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, sum(values)


def _timed_run(api: httpx.Client, workers: int, drives: int) -> tuple[float, float]:
    """Seconds from the request to the run's end, and the busy cores meanwhile."""
    deadline = time.monotonic() + 600
    while api.get("/healthz").json()["workers"]["alive"] < workers:
        assert time.monotonic() < deadline, "the workers did not come up"
        time.sleep(0.2)
    busy0, total0 = _busy_jiffies()
    started = time.perf_counter()
    made = api.post("/api/reprocess", json={})
    assert made.status_code == 202, made.text
    run = made.json()
    assert run["total"] == drives, run
    while run["finished_at"] is None:
        time.sleep(0.5)
        run = api.get(f"/api/reprocess/{run['id']}").json()
    seconds = time.perf_counter() - started
    busy1, total1 = _busy_jiffies()
    assert (run["done"], run["failed"]) == (drives, 0), run
    return seconds, (os.cpu_count() or 1) * (busy1 - busy0) / max(1, total1 - total0)


if __name__ == "__main__":
    raise SystemExit(main())
