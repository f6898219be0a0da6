"""Claims on a real SQLite file and a real PostgreSQL database, with real migrations: one holder
per drive, and only the holder of the current claim writes results (issue 9, defects 1 and 2)."""

import logging
import threading
from io import BytesIO

import pytest

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.drives import repository
from app.drives import service as drives
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker import reaper, tasks
from app.worker.queue import JobQueue
from app.worker.upkeep import Upkeep
from tests.service.drive_files import parquet_bytes, simulated, v70

TESTER = Actor.local("test", Via.cli)  # the actor its changes are recorded as


@pytest.fixture
def world(tmp_path, backend_env):
    settings = Settings(
        data_dir=tmp_path,
        stale_after_s=30.0,
        database_url=backend_env.get("TPMS_DATABASE_URL"),
    )
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    vehicle_id = vehicles.create(db=db, actor=TESTER, data=VehicleCreate(**v70())).id

    def upload(seed: int) -> int:
        drive, _ = drives.upload(
            db=db,
            settings=settings,
            actor=TESTER,
            enqueue=lambda _id: None,  # the tests claim by hand
            vehicle_id=vehicle_id,
            source=BytesIO(parquet_bytes(simulated(seconds=12.0, seed=seed))),
            filename=f"{seed}.parquet",
            label=None,
            started_at=None,
            pressures_kpa=None,
        )
        return drive.id

    yield db, settings, upload
    db.dispose()


def attempts(db, drive_id):
    with db.read_session() as session:
        return repository.get(session, drive_id).attempts


def status(db, drive_id):
    """(status, whether any wheel holds results, whether every wheel does)."""
    with db.read_session() as session:
        drive = repository.get(session, drive_id, with_wheels=True)
        stored = [w.results is not None for w in drive.wheels]
        return drive.status, any(stored), all(stored)


def test_a_reprocess_during_a_run_leaves_only_the_new_claim_able_to_write(world):
    db, settings, upload = world
    drive_id = upload(81)
    old = tasks.claim(db, settings, drive_id)
    assert old is not None and tasks.claim(db, settings, drive_id) is None, "one holder"
    old_results = tasks.compute(db, old, settings)
    drives.reprocess(db=db, enqueue=lambda _id: None, actor=TESTER, drive_id=drive_id)
    new = tasks.claim(db, settings, drive_id)
    assert new is not None and attempts(db, drive_id) == 1, "reprocess reset attempts: no token"
    assert new.generation > old.generation
    assert tasks.store(db, old, old_results) == "superseded"
    assert status(db, drive_id) == ("processing", False, False), "nothing written"
    assert tasks.store(db, new, tasks.compute(db, new, settings)) == "done"
    assert status(db, drive_id) == ("done", True, True)


def test_a_deleted_drive_is_never_written_and_its_id_is_not_given_out_again(world):
    db, settings, upload = world
    first = upload(82)
    held = tasks.claim(db, settings, first)
    computed = tasks.compute(db, held, settings)
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first)
    second = upload(83)
    assert second > first, "ids are never reused"
    assert tasks.store(db, held, computed) == "superseded"
    assert status(db, second)[0] == "queued", "the new drive keeps its own state"


def test_a_reaped_claim_cannot_write_after_its_worker_wakes_up(world):
    db, settings, upload = world
    drive_id = upload(84)
    stalled = tasks.claim(db, settings, drive_id)
    computed = tasks.compute(db, stalled, settings)
    requeued: list[int] = []
    # A reaper for which every heartbeat is stale (bypassing the settings' own check).
    impatient = settings.model_copy(update={"stale_after_s": 0.0})
    assert reaper.reap(db, impatient, requeued.append).stopped == [drive_id] == requeued
    assert tasks.store(db, stalled, computed) == "superseded"
    assert status(db, drive_id)[0] == "queued"


def test_concurrent_claims_of_one_drive_give_exactly_one_holder(world):
    db, settings, upload = world
    for trial in range(20):
        drive_id = upload(100 + trial)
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
        holders = [c for c in got if c is not None]
        assert len(holders) == 1, f"trial {trial}: {len(holders)} holders"


def test_a_lost_wake_up_is_logged_as_one_not_as_a_stopped_worker(world, caplog):
    """Issue 22, defect 14: after a Redis loss the log said the drives were queued again
    "whose worker had stopped"; no worker had taken them."""
    db, settings, upload = world
    waiting = upload(85)  # queued, its wake-up never sent (the tests claim by hand)
    patient_queue = JobQueue(settings)
    # Every queued drive counts as waiting too long (bypassing the settings' own check).
    impatient = settings.model_copy(update={"stale_after_s": 0.0})
    with caplog.at_level(logging.WARNING, logger="app.worker.upkeep"):
        Upkeep(db, impatient, patient_queue).run_once()
    messages = [r.getMessage() for r in caplog.records]
    assert any("their wake-up was lost" in m for m in messages), messages
    assert not any("whose worker had stopped" in m for m in messages), messages
    assert status(db, waiting)[0] == "queued"
