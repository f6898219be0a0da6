"""Faults on a real deployment: after each, every accepted drive ends with its own results.

    python -m bench.faults [--drives 6] [--output FILE]

On throwaway PostgreSQL and Redis servers (`bench.localbackends`), one `serve --no-worker` and two
`worker` processes on 127.0.0.1, each scenario uploads `--drives` simulated drives of distinct
lengths, injects its fault, and then checks: every accepted upload is exactly one drive, each
ends `done` (or `failed` with a reason) with its own duration, none was written twice, and no
upload temp file is left. Scenarios:

* kill -9 of a worker mid-job;
* kill -9 of the web server mid-upload (then started again);
* a restart of PostgreSQL during processing (an immediate stop: every connection dropped);
* a kill of Redis with jobs queued (started again, empty).

Before them, the races of many processes on one database, on SQLite and on PostgreSQL: four
threads claiming one drive at once (`--trials` times: exactly one may win), and four
`python -m app migrate` processes started together on an empty database.
"""

from __future__ import annotations

import argparse
import io
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import httpx

from app.auth.roles import Actor, Via
from app.pipeline._report import emit
from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
from bench.localbackends import Backends
from bench.localserver import free_port

FAULTS = Actor.local("faults", Via.system)  # the actor its changes are recorded as

REPO = Path(__file__).resolve().parents[1]


def drive_parquet(seconds: float, seed: int) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sim = simulate_drive(
        DriveScenario(legs=[Leg(seconds, 80.0)], wheels={w: WheelSetup() for w in ("FL", "RR")}),
        seed=seed,
    )
    names, counters = sim.logging_order("counter")
    buffer = io.BytesIO()
    pq.write_table(pa.table({"wheel": names, "counter": counters}), buffer)
    return buffer.getvalue()


class Deployment:
    """One web server and two workers on their own database and queue."""

    def __init__(self, root: Path, backends: Backends) -> None:
        self.root = root
        self.data_dir = root / "data"
        self.token = "faults-" + secrets.token_hex(24)  # the admin the script acts as
        self.env = (
            os.environ
            | backends.env()
            | {
                "TPMS_DATA_DIR": str(self.data_dir),
                "TPMS_HEARTBEAT_S": "0.5",
                "TPMS_STALE_AFTER_S": "4",
                "TPMS_ABANDONED_UPLOAD_AFTER_S": "1",
                "PYTHONUNBUFFERED": "1",
                "TPMS_BOOTSTRAP_TOKEN": self.token,
                "TPMS_RATE_LIMIT_PER_S": "1000000",
                "TPMS_RATE_LIMIT_BURST": "1000000",
                "TPMS_MAX_UPLOADS_PER_USER": "100000",
            }
        )
        self.port = free_port()
        self.web: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen:
        with (self.root / log).open("ab") as out:
            return subprocess.Popen(
                [sys.executable, "-m", "app", *args],
                cwd=REPO,
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def start_web(self) -> None:
        self.web = self._spawn(["serve", "--no-worker", "--port", str(self.port)], "web.log")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("web did not start")

    def start_worker(self) -> subprocess.Popen:
        worker = self._spawn(["worker"], f"worker-{len(self.workers)}.log")
        self.workers.append(worker)
        return worker

    def stop(self) -> None:
        for proc in [*self.workers, self.web]:
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in [*self.workers, self.web]:
            if proc is not None:
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)


def upload(client: httpx.Client, vehicle_id: int, data: bytes, name: str) -> int:
    response = client.post(f"/api/vehicles/{vehicle_id}/drives", files={"file": (name, data)})
    response.raise_for_status()
    return response.json()["id"]


def settle(client: httpx.Client, ids: list[int], timeout_s: float = 240) -> list[dict]:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            bodies = [client.get(f"/api/drives/{i}").json() for i in ids]
            if all(b["status"] in ("done", "failed") for b in bodies):
                return bodies
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("drives did not settle")
        time.sleep(0.2)


def run_scenario(
    name: str, backends: Backends, n_drives: int, fault: Callable[[Deployment, dict], None]
) -> dict:
    with tempfile.TemporaryDirectory(prefix="tpms-fault-") as tmp:
        dep = Deployment(Path(tmp), backends)
        dep.start_web()
        for _ in range(2):
            dep.start_worker()
        lengths = {f"d{i}.parquet": 20.0 + 10.0 * i for i in range(n_drives)}
        files = {n: drive_parquet(s, seed=hash((name, n)) % 10_000) for n, s in lengths.items()}
        started = time.perf_counter()
        try:
            with httpx.Client(
                base_url=dep.url, timeout=120, headers={"Authorization": f"Bearer {dep.token}"}
            ) as client:
                vehicle = client.post(
                    "/api/vehicles", json={"name": name, "teeth": 48, "clock_period_s": 4e-7}
                ).json()
                state = {"client": client, "vehicle": vehicle["id"], "files": files, "ids": {}}
                fault(dep, state)
                ids = state["ids"]
                bodies = settle(client, list(ids.values()))
                listed = client.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
        finally:
            dep.stop()
        own = [
            abs(b["duration_s"] - lengths[b["original_filename"]]) < 2.0
            for b in bodies
            if b["status"] == "done"
        ]
        leftovers = list((dep.data_dir / "uploads").glob("incoming-*"))
        return {
            "scenario": name,
            "accepted": len(ids),
            "done": sum(b["status"] == "done" for b in bodies),
            "failed": sum(b["status"] == "failed" for b in bodies),
            "own results": sum(own),
            "stored drives": len(listed),
            "max attempts": max(b["attempts"] for b in bodies),
            "temp files left": len(leftovers),
            "errors": "; ".join(sorted({str(b["error"])[:80] for b in bodies if b["error"]}))
            or "-",
            "seconds": time.perf_counter() - started,
        }


def _upload_all(state: dict, names: Sequence[str] | None = None) -> None:
    for name in names or state["files"]:
        state["ids"][name] = upload(state["client"], state["vehicle"], state["files"][name], name)


def _wait_processing(state: dict) -> None:
    deadline = time.monotonic() + 60
    while not any(
        state["client"].get(f"/api/drives/{i}").json()["status"] == "processing"
        for i in state["ids"].values()
    ):
        if time.monotonic() > deadline:
            raise RuntimeError("nothing started processing")
        time.sleep(0.01)


def kill_worker(dep: Deployment, state: dict) -> None:
    _upload_all(state)
    _wait_processing(state)
    for worker in list(dep.workers):  # whichever holds the drive: both, with their jobs
        os.killpg(worker.pid, signal.SIGKILL)
        worker.wait()
    dep.workers.clear()
    for _ in range(2):
        dep.start_worker()


def kill_web_mid_upload(dep: Deployment, state: dict) -> None:
    names = list(state["files"])
    _upload_all(state, names[1:])
    # Half of the first file's body, then kill -9 of the web server.
    body = state["files"][names[0]]
    with socket.create_connection(("127.0.0.1", dep.port)) as sock:
        boundary = "faultboundary"
        head = (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; '
            f'filename="{names[0]}"\r\n\r\n'
        ).encode()
        sock.sendall(
            (
                f"POST /api/vehicles/{state['vehicle']}/drives HTTP/1.1\r\nHost: x\r\n"
                f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
                f"Content-Length: {len(head) + len(body) + 100}\r\n\r\n"
            ).encode()
            + head
            + body[: len(body) // 2]
        )
        time.sleep(0.5)
        assert dep.web is not None, "the deployment runs a web process"
        os.killpg(dep.web.pid, signal.SIGKILL)
        dep.web.wait()
    time.sleep(1.5)  # older than TPMS_ABANDONED_UPLOAD_AFTER_S: removed at the next start
    dep.start_web()
    _upload_all(state, names[:1])  # the user uploads it again


def restart_postgres(dep: Deployment, state: dict) -> None:
    _upload_all(state)
    _wait_processing(state)
    dep_backends = state["backends"]
    dep_backends.postgres.stop("immediate")
    time.sleep(3.0)
    dep_backends.postgres.start()


def kill_redis(dep: Deployment, state: dict) -> None:
    for worker in dep.workers:  # the jobs wait in the queue
        os.killpg(worker.pid, signal.SIGSTOP)
    _upload_all(state)
    backends = state["backends"]
    backends.redis.stop()
    time.sleep(1.0)
    backends.redis.start()  # empty: every queued wake-up is gone
    for worker in dep.workers:
        os.killpg(worker.pid, signal.SIGCONT)


def claim_race(database_url: str | None, trials: int) -> tuple[int, int]:
    """(trials with exactly one holder, trials) of four threads claiming one drive at once."""
    import threading

    from app.core import migrate
    from app.core.config import Settings
    from app.core.db import Database
    from app.drives import service as drives
    from app.vehicles import service as vehicles
    from app.vehicles.schemas import VehicleCreate
    from app.worker import tasks

    with tempfile.TemporaryDirectory(prefix="tpms-race-") as tmp:
        settings = Settings(data_dir=Path(tmp), database_url=database_url)
        migrate.upgrade(settings)
        db = Database.from_settings(settings)
        vehicle = VehicleCreate(name="race", teeth=48, clock_period_s=4e-7)
        vehicle_id = vehicles.create(db=db, actor=FAULTS, data=vehicle).id
        single = 0
        for trial in range(trials):
            drive, _ = drives.upload(
                db=db,
                settings=settings,
                actor=FAULTS,
                enqueue=lambda _id: None,  # claimed by hand below
                vehicle_id=vehicle_id,
                source=io.BytesIO(drive_parquet(8.0, seed=trial)),
                filename="race.parquet",
                label=None,
                started_at=None,
                pressures_kpa=None,
            )
            drive_id = drive.id
            barrier = threading.Barrier(4)
            got: list[object] = []

            def take(drive_id=drive_id, barrier=barrier, got=got):
                barrier.wait()
                got.append(tasks.claim(db, settings, drive_id))

            threads = [threading.Thread(target=take) for _ in range(4)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            single += sum(c is not None for c in got) == 1
        db.dispose()
    return single, trials


def migrate_race(env: dict[str, str], rounds: int, make_url) -> tuple[int, int]:
    """(processes that succeeded, processes started): four at once per round, each round on a
    new empty database."""
    ok = total = 0
    for _ in range(rounds):
        with tempfile.TemporaryDirectory(prefix="tpms-migrate-") as tmp:
            round_env = env | {"TPMS_DATA_DIR": tmp}
            if make_url is not None:
                round_env["TPMS_DATABASE_URL"] = make_url()
            procs = [
                subprocess.Popen(
                    [sys.executable, "-m", "app", "migrate"],
                    cwd=REPO,
                    env=round_env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                for _ in range(4)
            ]
            ok += sum(p.wait(timeout=120) == 0 for p in procs)
            total += len(procs)
    return ok, total


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__)
    parser.add_argument("--drives", type=int, default=6)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=5, help="rounds of concurrent migrations")
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    races = []
    backends = Backends.start()
    try:
        for label, url in (("SQLite", None), ("PostgreSQL", backends.new_database())):
            claims = claim_race(url, args.trials)
            migrations = migrate_race(
                dict(os.environ), args.rounds, backends.new_database if url else None
            )
            races.append((label, claims, migrations))
    finally:
        backends.stop()
    scenarios = {
        "kill -9 of a worker mid-job": kill_worker,
        "kill -9 of the web server mid-upload": kill_web_mid_upload,
        "PostgreSQL restart during processing": restart_postgres,
        "Redis killed with jobs queued": kill_redis,
    }
    rows = []
    for name, fault in scenarios.items():
        backends = Backends.start()  # its own servers: a fault never reaches another scenario
        try:

            def with_backends(dep, state, fault=fault, backends=backends):
                state["backends"] = backends
                fault(dep, state)

            rows.append(run_scenario(name, backends, args.drives, with_backends))
        finally:
            backends.stop()
    columns = list(rows[0])
    ok = all(
        r["accepted"] == r["stored drives"] == r["done"] == r["own results"]
        and r["temp files left"] == 0
        for r in rows
    ) and all(c[0] == c[1] and m[0] == m[1] for _, c, m in races)
    report = "\n".join(
        [
            "# Faults on PostgreSQL + Redis, one web server and two workers",
            "",
            f"Generated by `python -m bench.faults --drives {args.drives} --trials {args.trials} "
            f"--rounds {args.rounds}`.",
            "",
            "## Races",
            "",
            "| database | four concurrent claims of one drive: exactly one holder | "
            "four processes migrating an empty database together: succeeded |",
            "|---|---:|---:|",
            *(
                f"| {label} | {c[0]} of {c[1]} trials | {m[0]} of {m[1]} processes |"
                for label, c, m in races
            ),
            "",
            "## Faults",
            "",
            "| " + " | ".join(columns) + " |",
            "|" + "---|" * len(columns),
            *(
                "| "
                + " | ".join(
                    f"{r[c]:.1f}" if isinstance(r[c], float) else str(r[c]) for c in columns
                )
                + " |"
                for r in rows
            ),
            "",
            "Every race had one winner, every migration succeeded, every accepted drive is "
            "done with its own results, none lost or doubled, no temp file left: "
            + ("**yes**" if ok else "**NO**"),
            "",
        ]
    )
    emit(report, args.output)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
