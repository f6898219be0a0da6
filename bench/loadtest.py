"""Concurrent uploads and readers against a real server on 127.0.0.1 (SQLite by default).

    python -m bench.loadtest [--uploaders 20] [--readers 50] [--seconds 120]
                           [--backend sqlite|postgres] [--workers N] [--output FILE]

Starts `python -m app serve` (with its embedded worker, or `--workers` worker processes beside
a web server without one) on a free loopback port in a temporary data directory, on SQLite or
on throwaway PostgreSQL + Redis servers, then for `--seconds` runs `--uploaders` threads
uploading distinct simulated
drives (every fifth upload repeats the previous bytes, which must come back deduplicated) and
`--readers` threads reading drive lists (the newest page of 100), drive details and resonance
tracks. Afterwards it
waits for the queue to drain and checks that every accepted upload is exactly one drive, and
that all are `done`.
Traffic goes only to 127.0.0.1; every loop is bounded by the duration.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import httpx
import numpy as np

from app.pipeline._report import emit
from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
from bench.localbackends import Backends
from bench.localserver import Served, local_server


def drive_events(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A short simulated 2-wheel drive: wheel names and counters in logging order."""
    sim = simulate_drive(
        DriveScenario(
            legs=[Leg(12.0, 70.0 + seed % 40)], wheels={"FL": WheelSetup(), "RR": WheelSetup()}
        ),
        seed=seed,
    )
    return sim.logging_order("counter")


def drive_csv(events: tuple[np.ndarray, np.ndarray], offset: int) -> bytes:
    """The drive with its counter started `offset` ticks later: new bytes, the same physics."""
    names, counters = events
    shifted = (counters + offset) % 65536
    rows = "\n".join(f"{n},{c}" for n, c in zip(names, shifted, strict=True))
    return ("wheel,counter\n" + rows + "\n").encode()


class Stats:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latency: dict[str, list[float]] = defaultdict(list)
        self.errors: list[str] = []
        self.accepted: dict[int, int] = defaultdict(int)  # drive id -> times returned as new
        self.deduped = 0

    def record(self, op: str, seconds: float) -> None:
        with self.lock:
            self.latency[op].append(seconds)

    def error(self, text: str) -> None:
        with self.lock:
            self.errors.append(text)


def uploader(
    served: Served, vehicle_id: int, events, index: int, stop: float, stats: Stats
) -> None:
    with served.client(timeout=120) as client:
        i = 0
        data = b""
        while time.monotonic() < stop:
            # Every fifth upload repeats the previous bytes, which must come back deduplicated.
            if i % 5 != 4 or not data:
                data = drive_csv(events, offset=(1 + index * 100_003 + i * 7919) % 65536)
            started = time.perf_counter()
            try:
                r = client.post(
                    f"/api/vehicles/{vehicle_id}/drives", files={"file": (f"d{i}.csv", data)}
                )
            except httpx.HTTPError as exc:
                stats.error(f"upload: {exc!r}")
                continue
            stats.record("upload", time.perf_counter() - started)
            if r.status_code == 202:
                with stats.lock:
                    stats.accepted[r.json()["id"]] += 1
            elif r.status_code == 200:
                with stats.lock:
                    stats.deduped += 1
            else:
                stats.error(f"upload -> {r.status_code}: {r.text[:200]}")
            i += 1


def reader(served: Served, stop: float, stats: Stats, seed: int) -> None:
    rng = random.Random(seed)
    total = 0
    with served.client(timeout=120) as client:
        while time.monotonic() < stop:
            started = time.perf_counter()
            try:
                # The newest page, as the dashboard's lists would read a long history.
                params = {"limit": 100, "offset": max(0, total - 100)}
                r = client.get("/api/drives", params=params)
                stats.record("list", time.perf_counter() - started)
                if r.status_code != 200:
                    stats.error(f"list -> {r.status_code}")
                    continue
                total = int(r.headers["X-Total-Count"])
                drives = r.json()
                if not drives:
                    time.sleep(0.05)
                    continue
                pick = rng.choice(drives)
                started = time.perf_counter()
                r = client.get(f"/api/drives/{pick['id']}")
                stats.record("detail", time.perf_counter() - started)
                if r.status_code != 200:
                    stats.error(f"detail -> {r.status_code}")
                if pick["status"] == "done":
                    started = time.perf_counter()
                    r = client.get(f"/api/drives/{pick['id']}/resonance")
                    stats.record("resonance", time.perf_counter() - started)
                    if r.status_code != 200:
                        stats.error(f"resonance -> {r.status_code}: {r.text[:200]}")
            except httpx.HTTPError as exc:
                stats.error(f"read: {exc!r}")


def run(
    uploaders: int, readers: int, seconds: float, backend: str, workers: int, web: int = 1
) -> str:
    events = [drive_events(1000 + u) for u in range(uploaders)]
    servers = Backends.start() if backend == "postgres" else None
    env = (servers.env() if servers else {}) | {"TPMS_WEB_PROCESSES": str(web)}
    with (
        tempfile.TemporaryDirectory(prefix="tpms-load-") as tmp,
        local_server(Path(tmp), env=env, workers=workers) as served,
    ):
        with served.client(timeout=60) as client:
            vehicle_id = client.post(
                "/api/vehicles", json={"name": "load", "teeth": 48, "clock_period_s": 4e-7}
            ).json()["id"]
        stats = Stats()
        stop = time.monotonic() + seconds
        threads = [
            threading.Thread(target=uploader, args=(served, vehicle_id, events[u], u, stop, stats))
            for u in range(uploaders)
        ]
        threads += [
            threading.Thread(target=reader, args=(served, stop, stats, r)) for r in range(readers)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        drain_started = time.monotonic()
        with served.client(timeout=60) as client:
            while time.monotonic() - drain_started < 600:
                drives = _every_drive(client)
                if all(d["status"] in ("done", "failed") for d in drives):
                    break
                time.sleep(0.5)
        drain_s = time.monotonic() - drain_started
    if servers is not None:
        servers.stop()
    ids = [d["id"] for d in drives]
    duplicates = len(ids) - len(set(ids))
    multi = [i for i, n in stats.accepted.items() if n > 1]
    lost = sorted(set(stats.accepted) - set(ids))
    not_done = [d["id"] for d in drives if d["status"] != "done"]
    reads = sum(len(stats.latency.get(op, [])) for op in ("list", "detail", "resonance"))
    shape = (
        f"`python -m app serve --no-worker` and {workers} `worker` processes"
        if workers
        else "`python -m app serve` (embedded worker)"
    ) + (f", {web} web processes (`TPMS_WEB_PROCESSES`)" if web > 1 else ", one web process")
    store = "PostgreSQL + Redis" if backend == "postgres" else "SQLite"
    lines = [
        f"# Load test: concurrent uploads and readers on {store}",
        "",
        f"Generated by `python -m bench.loadtest --uploaders {uploaders} --readers {readers} "
        f"--seconds {seconds:g} --backend {backend} --workers {workers} --web {web}` against "
        f"{shape} "
        "on 127.0.0.1.",
        "",
        "| operation | requests | p50 ms | p99 ms |",
        "|---|---:|---:|---:|",
    ]
    for op in ("upload", "list", "detail", "resonance"):
        values = np.array(stats.latency.get(op, [np.nan])) * 1000
        lines.append(
            f"| {op} | {len(stats.latency.get(op, []))} | {np.percentile(values, 50):.0f} "
            f"| {np.percentile(values, 99):.0f} |"
        )
    lines += [
        "",
        f"Errors: **{len(stats.errors)}**"
        + (" (first: " + stats.errors[0] + ")" if stats.errors else "")
        + ".",
        f"Uploads accepted: {len(stats.accepted)} ({len(stats.accepted) / seconds:.1f} per s), "
        f"deduplicated re-uploads: {stats.deduped}; reads: "
        f"{reads / seconds:.0f} per s. "
        f"Drives stored: {len(ids)}; duplicated: **{duplicates + len(multi)}**, lost: "
        f"**{len(lost)}**, not done after draining: **{len(not_done)}** "
        f"(queue drained in {drain_s:.0f} s after the load stopped).",
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.loadtest", description=__doc__)
    parser.add_argument("--uploaders", type=int, default=20)
    parser.add_argument("--readers", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--backend", choices=["sqlite", "postgres"], default="sqlite")
    parser.add_argument("--workers", type=int, default=0, help="worker processes (0: embedded)")
    parser.add_argument("--web", type=int, default=1, help="web processes (TPMS_WEB_PROCESSES)")
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    report = run(args.uploaders, args.readers, args.seconds, args.backend, args.workers, args.web)
    emit(report, args.output)
    ok = "Errors: **0**" in report and "duplicated: **0**" in report and "lost: **0**" in report
    return 0 if ok else 1


def _every_drive(client) -> list[dict]:
    """Every drive, a page of 1000 at a time (the list is paged by default)."""
    drives: list[dict] = []
    while True:
        page = client.get("/api/drives", params={"limit": 1000, "offset": len(drives)})
        drives += page.json()
        if len(drives) >= int(page.headers["X-Total-Count"]) or not page.json():
            return drives


if __name__ == "__main__":
    raise SystemExit(main())
