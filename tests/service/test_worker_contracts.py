"""Contracts of the worker and of stored files that a plausible mistake would break (issue 11's
review: each of these mistakes once passed every test). Real SQLite or PostgreSQL, real
migrations, the real job server; faults are injected with signals, nothing is mocked."""

from __future__ import annotations

import os
import signal
import threading
import time
from datetime import timedelta
from io import BytesIO

import pytest
from sqlalchemy import update

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.drives import repository, storage
from app.drives import service as drives
from app.drives.models import Drive
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate, VehicleUpdate
from app.worker import isolation, reaper, tasks
from tests.service.drive_files import parquet_bytes, simulated, v70
from tests.service.test_limits import job_server

# A real worker process's job, heartbeat and reaper.
pytestmark = pytest.mark.service

TESTER = Actor.local("test", Via.cli)  # the actor its changes are recorded as

HEARTBEAT_S, STALE_S = 0.2, 1.0


@pytest.fixture
def world(tmp_path, backend_env):
    # Blobs in the data directory: the jobs run in a forkserver started once per process, with
    # the environment of then (a deployment sets boto3's endpoint before any process starts;
    # tests/service/test_originals.py has the S3 store).
    settings = Settings(
        data_dir=tmp_path,
        heartbeat_s=HEARTBEAT_S,
        stale_after_s=STALE_S,
        database_url=backend_env.get("TPMS_DATABASE_URL"),
    )
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    yield db, settings
    db.dispose()


def new_vehicle(db, **fields) -> int:
    return vehicles.create(db=db, actor=TESTER, data=VehicleCreate(**v70(**fields))).id


def upload(db, settings, vehicle_id: int, data: bytes):
    return drives.upload(
        db=db,
        settings=settings,
        actor=TESTER,
        enqueue=lambda _id: None,  # the tests run the jobs by hand
        vehicle_id=vehicle_id,
        source=BytesIO(data),
        filename="d.parquet",
        label=None,
        started_at=None,
        pressures_kpa=None,
    )


def drive_row(db, drive_id: int) -> Drive:
    with db.read_session() as session:
        return repository.get(session, drive_id)


def test_a_job_longer_than_stale_after_s_keeps_its_heartbeat_and_is_never_reaped(world):
    """The job is held up for 3 x stale_after_s (its job server frozen with SIGSTOP, so the
    pipeline cannot start), while reapers run: the heartbeat must keep the drive its own."""
    db, settings = world
    isolation.prepare(settings.job_memory_mb)
    drive, _ = upload(db, settings, new_vehicle(db), parquet_bytes(simulated(seconds=12.0)))
    forkserver = job_server(os.getpid())
    os.kill(forkserver, signal.SIGSTOP)
    outcome: dict = {}
    job = threading.Thread(
        target=lambda: outcome.setdefault("status", tasks.process_drive(db, settings, drive.id))
    )
    try:
        job.start()
        beats, requeued = [], []
        deadline = time.monotonic() + 3 * STALE_S
        while time.monotonic() < deadline:
            time.sleep(HEARTBEAT_S)
            reaper.reap(db, settings, requeued.append)
            row = drive_row(db, drive.id)
            assert row.status == "processing", f"the running job lost its drive: {row.status}"
            beats.append(row.heartbeat_at)
    finally:
        os.kill(forkserver, signal.SIGCONT)
        job.join(60)
    assert requeued == [], f"reaped while its job ran: {requeued}"
    assert outcome == {"status": "done"}, outcome
    # The heartbeat moved while the job was held. How often is the machine's to say: in a CI
    # run on two busy cores this process got no time for 2.7 s, its reaper neither (3 beats).
    distinct = sorted(set(beats))
    assert len(distinct) >= 2, f"heartbeat refreshed {len(distinct)} times in {3 * STALE_S} s"
    assert drive_row(db, drive.id).attempts == 1


@pytest.mark.parametrize(
    ("attempts", "expected"), [(reaper.MAX_ATTEMPTS - 1, "queued"), (reaper.MAX_ATTEMPTS, "failed")]
)
def test_the_reaper_gives_up_exactly_after_max_attempts_deaths(world, attempts, expected):
    db, settings = world
    drive, _ = upload(db, settings, new_vehicle(db), parquet_bytes(simulated(seconds=12.0)))
    dead_since = utcnow() - timedelta(seconds=10 * STALE_S)
    with db.write_session() as session:  # as a worker that died holding its claim leaves it
        session.execute(
            update(Drive)
            .where(Drive.id == drive.id)
            .values(status="processing", attempts=attempts, heartbeat_at=dead_since)
        )
    requeued: list[int] = []
    reaper.reap(db, settings, requeued.append)
    row = drive_row(db, drive.id)
    assert row.status == expected, f"after {attempts} deaths: {row.status}"
    assert requeued == ([drive.id] if expected == "queued" else []), requeued
    if expected == "failed":
        assert f"gave up after {attempts} attempts" in row.error, row.error


def test_deleting_a_drive_keeps_an_original_another_drive_still_uses(world):
    """Two vehicles got the same bytes: one stored file, two drives."""
    db, settings = world
    data = parquet_bytes(simulated(seconds=12.0, seed=31))
    first, _ = upload(db, settings, new_vehicle(db), data)
    second, _ = upload(db, settings, new_vehicle(db), data)
    assert first.id != second.id and first.content_sha256 == second.content_sha256
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first.id)
    original = drives.original_file(db=db, settings=settings, drive_id=second.id)
    assert b"".join(original.chunks()) == data, "the other drive's original went with the first"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=second.id)
    assert storage.originals(settings).open(second.content_sha256) is None, (
        "the last drive's original is deleted with it"
    )


def test_the_same_bytes_again_return_the_stored_drive_without_parsing_them_again(world):
    """Uploads are idempotent by content: identical bytes for the same vehicle are answered with
    the stored drive from their hash, before any parse. Shown by a re-upload that would no
    longer parse (the vehicle's counter is now 8 bits, the file's counters are 16-bit): it
    still returns the stored drive, not a 422. (The unique constraint on (vehicle, hash) only
    backs this up for two identical uploads at the same moment.)"""
    db, settings = world
    vehicle_id = new_vehicle(db)
    data = parquet_bytes(simulated(seconds=12.0, seed=32))
    first, created = upload(db, settings, vehicle_id, data)
    assert created
    vehicles.update(db=db, actor=TESTER, vehicle_id=vehicle_id, data=VehicleUpdate(counter_bits=8))
    again, created_again = upload(db, settings, vehicle_id, data)
    assert (again.id, created_again) == (first.id, False)
