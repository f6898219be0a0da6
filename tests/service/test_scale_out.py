"""Many processes on one database, and the outages of a scaled-out deployment (issue 9, defects
2, 3, 5, 8 and 10): concurrent migrations and reapers, a stopped worker handing its drive back,
`/healthz`, and PostgreSQL or Redis going away mid-work. The outage tests stop servers of their
own, so the session's other services never see them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from datetime import timedelta
from io import BytesIO

import httpx
import pytest
from sqlalchemy import update

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.drives import repository
from app.drives import service as drives
from app.drives.models import Drive
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker import reaper, tasks
from bench.localbackends import Backends
from tests.conftest import POSTGRES_REDIS, SQLITE
from tests.service.conftest import REPO, make_service, wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70
from tests.service.test_limits import job_children, job_server
from tests.service.test_worker import upload

# Real servers, workers, PostgreSQL and Redis, restarted under them.
pytestmark = pytest.mark.service

TESTER = Actor.local("test", Via.cli)  # the actor its changes are recorded as

FOUR_WHEELS = ("FL", "FR", "RL", "RR")


@pytest.fixture
def own_backends():
    """PostgreSQL and Redis servers of the test's own, free to stop and start."""
    servers = Backends.start()
    yield servers
    servers.stop()


def upload_direct(db, settings, vehicle_id, seed, seconds=12.0):
    drive, _ = drives.upload(
        db=db,
        settings=settings,
        actor=TESTER,
        enqueue=lambda _id: None,
        vehicle_id=vehicle_id,
        source=BytesIO(parquet_bytes(simulated(seconds=seconds, seed=seed))),
        filename=f"{seed}.parquet",
        label=None,
        started_at=None,
        pressures_kpa=None,
    )
    return drive.id


def test_processes_starting_at_once_on_an_empty_database_all_migrate(tmp_path, backend_env):
    env = os.environ | {"TPMS_DATA_DIR": str(tmp_path)} | backend_env
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "app", "migrate"],
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(4)
    ]
    results = [(p.communicate(timeout=120)[1], p.returncode) for p in procs]
    failed = [err.strip().splitlines()[-1] for err, code in results if code != 0]
    assert not failed, f"{len(failed)} of 4 concurrent migrations failed: {failed}"


@pytest.mark.parametrize("backend", [POSTGRES_REDIS], indirect=True)  # SQLite serialises them
def test_concurrent_reapers_queue_each_stale_drive_again_exactly_once(tmp_path, backend_env):
    settings = Settings(
        data_dir=tmp_path, stale_after_s=30.0, database_url=backend_env["TPMS_DATABASE_URL"]
    )
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        vehicle_id = vehicles.create(db=db, actor=TESTER, data=VehicleCreate(**v70())).id
        ids = [upload_direct(db, settings, vehicle_id, seed) for seed in range(300, 306)]
        for trial in range(10):
            for drive_id in ids:
                assert tasks.claim(db, settings, drive_id) is not None
            with db.write_session() as session:  # every holder died a minute ago
                session.execute(
                    update(Drive)
                    .where(Drive.id.in_(ids))
                    .values(heartbeat_at=utcnow() - timedelta(seconds=60), attempts=0)
                )
            with db.read_session() as session:
                before = {i: repository.get(session, i).claim_generation for i in ids}
            woken: list[int] = []
            barrier = threading.Barrier(4)

            def reap_once(woken=woken, barrier=barrier):
                barrier.wait()
                reaper.reap(db, settings, woken.append)

            threads = [threading.Thread(target=reap_once) for _ in range(4)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert sorted(woken) == sorted(ids), f"trial {trial}: wake-ups {sorted(woken)}"
            with db.read_session() as session:
                after = {i: repository.get(session, i).claim_generation for i in ids}
            assert all(after[i] == before[i] + 1 for i in ids), f"trial {trial}: {after}"
    finally:
        db.dispose()


def test_a_worker_told_to_stop_hands_its_drive_back_at_once(fresh_service):
    """SIGTERM (a service manager's stop, `docker compose down`) mid-drive: the drive is queued
    again right away for another worker, instead of waiting for its heartbeat to go stale."""
    fresh_service.env["TPMS_STALE_AFTER_S"] = "600"  # the reaper cannot be what saves it
    fresh_service.start_server(worker=False)
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        worker = fresh_service.start_worker()
        # It beats once its job server's start-up job (the warm-up) has ended: a job process
        # seen after that is the drive's.
        deadline = time.monotonic() + 60
        while api.get("/healthz").json()["workers"]["alive"] < 1:
            assert time.monotonic() < deadline, "the worker never came up"
            time.sleep(0.05)
        drive = simulated(seconds=60.0, seed=24, wheels=FOUR_WHEELS)
        drive_id = upload(api, vehicle["id"], parquet_bytes(drive), "long.parquet")
        # Caught mid-drive for sure: its job is frozen (a drive processed in half a second
        # was once done before a poll saw it `processing`).
        while not (jobs := job_children(worker.pid)):
            assert time.monotonic() < deadline, "the worker never picked the drive up"
            time.sleep(0.005)
        for pid in jobs:
            os.kill(pid, signal.SIGSTOP)
        assert api.get(f"/api/drives/{drive_id}").json()["status"] == "processing"
        os.killpg(worker.pid, signal.SIGTERM)  # the whole group, as a service manager does
        for pid in jobs:  # the job ignores SIGTERM; once it ends, the worker can exit
            os.kill(pid, signal.SIGCONT)
        assert worker.wait(timeout=30) == 0
        deadline = time.monotonic() + 10
        while True:  # its job server and the job's child end with it
            try:
                os.killpg(worker.pid, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, "a process of the stopped worker lives on"
            time.sleep(0.1)
        back = api.get(f"/api/drives/{drive_id}").json()
        assert back["status"] == "queued", f"still {back['status']} after its worker stopped"
        assert back["attempts"] == 0, "a clean stop is not a death (MAX_ATTEMPTS)"
        log = (fresh_service.data_dir / "worker.log").read_text()
        assert "handed 1 drive(s) back to the queue" in log
        fresh_service.start_worker()
        done = wait_for(api, drive_id, timeout=180)
        assert done["status"] == "done" and done["attempts"] == 1, done
        assert all(w["resonance_hz_mean"] for w in done["wheels"].values())


def test_healthz_reports_the_database_the_queue_the_blobs_and_the_workers(api, backend):
    deadline = time.monotonic() + 30
    while (body := api.get("/healthz").json())["workers"].get("alive", 0) < 1:
        assert time.monotonic() < deadline, f"no worker heartbeat: {body}"
        time.sleep(0.2)
    assert body["status"] == "ok", body
    expected = {
        SQLITE: ("sqlite", "sqlite", "local"),
        POSTGRES_REDIS: ("postgresql", "redis", "s3"),
    }[backend]
    reported = (body["database"]["backend"], body["queue"]["backend"], body["blobs"]["backend"])
    assert reported == expected, body
    assert body["workers"]["last_heartbeat_age_s"] < 5, body


@pytest.mark.parametrize("backend", [POSTGRES_REDIS], indirect=True)
def test_an_upload_while_redis_is_down_is_accepted_and_processed_when_it_is_back(
    tmp_path, own_backends, backend
):
    svc = make_service(tmp_path / "data", **own_backends.env())
    svc.start_server()
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            own_backends.redis.stop()
            response = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": ("d.parquet", parquet_bytes(simulated(seconds=12.0, seed=31)))},
            )
            assert response.status_code == 202, f"{response.status_code}: {response.text}"
            drive_id = response.json()["id"]
            health = api.get("/healthz")
            assert health.status_code == 503 and health.json()["queue"]["ok"] is False
            assert health.json()["database"]["ok"] is True
            time.sleep(1.0)
            assert api.get(f"/api/drives/{drive_id}").json()["status"] == "queued"
            own_backends.redis.start()  # same port, empty: the wake-up was never stored
            done = wait_for(api, drive_id, timeout=60)
            assert done["status"] == "done" and done["attempts"] == 1, done
            assert api.get("/healthz").status_code == 200
    finally:
        svc.stop()
    log = (svc.data_dir / "server.log").read_text()
    assert "sent 1 delayed wake-up(s)" in log


@pytest.mark.parametrize("backend", [POSTGRES_REDIS], indirect=True)
def test_a_drive_being_processed_survives_a_postgres_restart(tmp_path, own_backends, backend):
    """The job is held up for the whole outage (the worker's job server frozen with SIGSTOP, so
    its pipeline cannot start), however fast the pipeline has become: it was a 20-minute drive
    that outlasted the outage until the pipeline got faster, and then finished before it."""
    svc = make_service(tmp_path / "data", TPMS_STALE_AFTER_S="15", **own_backends.env())
    svc.start_server()
    forkserver = job_server(svc.procs[0].pid)
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            # Frozen only once the worker is up (it beats after its job server has warmed up).
            deadline = time.monotonic() + 60
            while api.get("/healthz").json()["workers"]["alive"] < 1:
                assert time.monotonic() < deadline, "the worker never came up"
                time.sleep(0.1)
            os.kill(forkserver, signal.SIGSTOP)
            drive = simulated(seconds=12.0, seed=25, wheels=FOUR_WHEELS)
            drive_id = upload(api, vehicle["id"], parquet_bytes(drive), "d.parquet")
            deadline = time.monotonic() + 60
            while api.get(f"/api/drives/{drive_id}").json()["status"] != "processing":
                assert time.monotonic() < deadline, "never picked up"
                time.sleep(0.01)
            time.sleep(1.0)  # a heartbeat or two went through
            own_backends.postgres.stop("immediate")  # a crash: every connection dropped
            started = time.monotonic()
            # Meanwhile a client is told to come back (issue 22, defect 11: 500 before).
            listed = api.get("/api/vehicles")
            assert listed.status_code == 503 and int(listed.headers["retry-after"]) >= 1, (
                listed.status_code,
                listed.text,
            )
            more = parquet_bytes(simulated(seconds=5.0, seed=26))
            refused = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("e.parquet", more)}
            )
            assert refused.status_code == 503 and "database" in refused.json()["detail"], (
                refused.text
            )
            time.sleep(max(0.0, 3.0 - (time.monotonic() - started)))  # heartbeats fail
            own_backends.postgres.start()
            os.kill(forkserver, signal.SIGCONT)
            deadline = time.monotonic() + 180
            while True:
                try:
                    body = api.get(f"/api/drives/{drive_id}").json()
                except httpx.HTTPError:
                    body = {"status": "?"}
                if body["status"] in ("done", "failed"):
                    break
                assert time.monotonic() < deadline, body
                time.sleep(0.2)
            assert body["status"] == "done" and body["attempts"] == 1, body
            assert all(w["resonance_hz_mean"] for w in body["wheels"].values()), body
    finally:
        os.kill(forkserver, signal.SIGCONT)  # a no-op if it runs; it ends with its worker
        svc.stop()
    log = (svc.data_dir / "server.log").read_text()
    assert "drive=1: heartbeat failed, still trying" in log, "the outage hit the running job"


@pytest.mark.parametrize("backend", [POSTGRES_REDIS], indirect=True)
def test_a_claim_and_a_result_write_wait_for_the_database_to_come_back(
    tmp_path, own_backends, backend
):
    """The claim (a wake-up that arrives while the database is down), the job's read of the
    drive's events and the final write retry instead of dropping the wake-up, failing the
    drive or throwing the computed results away."""
    settings = Settings(
        data_dir=tmp_path, stale_after_s=30.0, database_url=own_backends.new_database()
    )
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        vehicle_id = vehicles.create(db=db, actor=TESTER, data=VehicleCreate(**v70())).id
        first, second = (upload_direct(db, settings, vehicle_id, seed) for seed in (41, 42))

        def outage(seconds: float) -> threading.Thread:
            own_backends.postgres.stop("immediate")
            thread = threading.Timer(seconds, own_backends.postgres.start)
            thread.start()
            return thread

        back = outage(2.0)
        assert tasks.process_drive(db, settings, first) == "done", "the claim waited"
        back.join()

        held = tasks.claim(db, settings, second)
        back = outage(2.0)  # the job's read of the raw events waits too (bench.faults found it)
        computed = tasks.compute_alone(settings, held)
        back.join()
        assert computed.status == "done", computed.error
        back = outage(2.0)
        stored = tasks.with_retries(settings, "store", lambda: tasks.store(db, held, computed))
        back.join()
        assert stored == "done"
        with db.read_session() as session:
            for drive_id in (first, second):
                drive = repository.get(session, drive_id, with_wheels=True)
                assert drive.status == "done", (drive_id, drive.status, drive.error)
                assert all(w.results is not None for w in drive.wheels), drive_id
    finally:
        db.dispose()
