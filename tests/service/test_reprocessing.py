"""Bulk reprocessing (issue 21, part 4) on a real database file and real PostgreSQL, with real
migrations and the real pipeline: what a run selects, how it fills its window, how its items
follow their drives, cancelling, and the judgement it defers."""

from __future__ import annotations

import re
import signal
import time
from io import BytesIO

import pytest
from sqlalchemy import update

from app.auth.roles import Actor, Role, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import BadInputError, ConflictError, ForbiddenError
from app.drives import repository as drive_rows
from app.drives import service as drives
from app.drives.models import Drive
from app.reprocessing import service as reprocessing
from app.reprocessing.models import RunScope
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker import tasks
from tests import prefork
from tests.conftest import SQLITE
from tests.service.conftest import settled_status, wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70
from tests.service.test_worker import upload

ADMIN = Actor.local("test", Via.cli)
ENGINEER = Actor(name="eng", role=Role.engineer, via=Via.token)


class World:
    def __init__(self, db: Database, settings: Settings) -> None:
        self.db, self.settings = db, settings
        self.sent: list[int] = []

    def vehicle(self, name: str) -> int:
        data = VehicleCreate(**(v70() | {"name": name}))
        return vehicles.create(db=self.db, actor=ADMIN, data=data).id

    def drive(self, vehicle_id: int, seed: int, *, process: bool = True) -> int:
        drive, _ = drives.upload(
            db=self.db,
            settings=self.settings,
            actor=ADMIN,
            enqueue=lambda _id: None,
            vehicle_id=vehicle_id,
            source=BytesIO(parquet_bytes(simulated(seconds=12.0, seed=seed))),
            filename=f"{seed}.parquet",
            label=None,
            started_at=None,
            pressures_kpa=None,
        )
        if process:
            assert self.process(drive.id) == "done"
        return drive.id

    def process(self, drive_id: int) -> str:
        """What a worker does with a wake-up, in this process (claim, pipeline, store)."""
        claimed = tasks.claim(self.db, self.settings, drive_id)
        assert claimed is not None, f"drive {drive_id} could not be claimed"
        return tasks.store(self.db, claimed, tasks.compute(self.db, claimed, self.settings))

    def status(self, drive_id: int) -> tuple[str, int]:
        with self.db.read_session() as session:
            drive = drive_rows.get(session, drive_id)
            assert drive is not None
            return drive.status, drive.claim_generation

    def start(
        self, scope=RunScope.vehicle, window=2, actor=ADMIN, **kw
    ) -> reprocessing.RunProgress:
        return reprocessing.start(
            db=self.db, actor=actor, enqueue=self.sent.append, scope=scope, window=window, **kw
        )

    def dispatch(self, window=2) -> int:
        return reprocessing.dispatch(self.db, self.sent.append, window=window)

    def progress(self, run_id: int) -> reprocessing.RunProgress:
        return reprocessing.progress(db=self.db, run_id=run_id)


@pytest.fixture
def world(tmp_path, backend_env):
    settings = Settings(data_dir=tmp_path, database_url=backend_env.get("TPMS_DATABASE_URL"))
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    yield World(db, settings)
    db.dispose()


def test_a_vehicle_run_queues_a_window_at_a_time_and_ends_when_its_drives_are_done(world):
    car, other = world.vehicle("car"), world.vehicle("other")
    ids = [world.drive(car, seed) for seed in (301, 302, 303)]
    untouched = world.drive(other, 304)
    waiting = world.drive(car, 305, process=False)  # queued: on its way already, not selected
    before = {i: world.status(i)[1] for i in ids}

    run = world.start(vehicle_id=car, window=2)
    assert (run.total, run.pending, run.in_flight, run.state) == (3, 1, 2, "running"), run
    assert world.sent == ids[:2], "the first window, in drive order"
    assert [world.status(i)[0] for i in ids] == ["queued", "queued", "done"]
    assert world.status(untouched)[0] == "done" and world.status(waiting)[0] == "queued"

    assert world.dispatch(window=2) == 0, "the window is full while its drives are in flight"
    assert world.process(ids[0]) == "done"
    assert world.dispatch(window=2) == 1 and world.sent[-1] == ids[2], "one finished, one more"
    for drive_id in ids[1:]:
        assert world.process(drive_id) == "done"
    assert world.progress(run.id).finished_at is None, "ended by the next dispatch, not before"
    world.dispatch(window=2)
    ended = world.progress(run.id)
    assert (ended.state, ended.done, ended.pending, ended.in_flight) == ("done", 3, 0, 0), ended
    for drive_id in ids:
        assert world.status(drive_id)[1] > before[drive_id], f"drive {drive_id} processed again"


def test_a_failed_drive_counts_as_failed_and_a_deleted_one_leaves_the_run(world):
    car = world.vehicle("car")
    ids = [world.drive(car, seed) for seed in (311, 312, 313)]
    run = world.start(vehicle_id=car, window=3)
    claimed = tasks.claim(world.db, world.settings, ids[0])
    assert claimed is not None
    tasks.store(world.db, claimed, tasks.Outcome.failed("a broken drive"))
    drives.delete(db=world.db, settings=world.settings, actor=ADMIN, drive_id=ids[1])
    assert world.process(ids[2]) == "done"
    world.dispatch()
    ended = world.progress(run.id)
    assert (ended.state, ended.done, ended.failed) == ("done", 1, 1), ended
    assert ended.total == 3, "the total is what was selected"


def test_drives_another_run_has_still_to_do_are_left_to_it(world):
    car, other = world.vehicle("car"), world.vehicle("other")
    mine = [world.drive(car, seed) for seed in (321, 322)]
    theirs = world.drive(other, 323)
    first = world.start(vehicle_id=car, window=1)
    with pytest.raises(ConflictError, match=re.escape("the 1 matching drive(s) are in an active")):
        world.start(vehicle_id=car)
    fleet = world.start(scope=RunScope.all, window=1)
    assert fleet.total == 1, "only the other vehicle's drive is left for the fleet run"
    assert world.progress(first.id).total == 2
    assert theirs not in world.sent[:1] and mine[0] == world.sent[0]


def test_older_than_selects_drives_of_an_older_pipeline_and_never_processed_ones(world):
    car = world.vehicle("car")
    old, new, failed = (world.drive(car, seed) for seed in (331, 332, 333))
    with world.db.write_session() as session:
        session.execute(update(Drive).where(Drive.id == old).values(pipeline_version="1.0.9"))
        session.execute(
            update(Drive).where(Drive.id == failed).values(status="failed", pipeline_version=None)
        )
    run = world.start(scope=RunScope.older_than, older_than="1.1.0", window=5)
    assert run.total == 2 and sorted(world.sent) == sorted([old, failed]), (run, world.sent)
    assert world.status(new)[0] == "done", "a drive of the current pipeline is left alone"
    with pytest.raises(BadInputError, match="older_than must be a pipeline version"):
        world.start(scope=RunScope.older_than, older_than="1.x")


def test_cancelling_sends_no_more_and_the_run_ends_when_its_drives_in_flight_do(world):
    car = world.vehicle("car")
    ids = [world.drive(car, seed) for seed in (341, 342, 343, 344)]
    run = world.start(vehicle_id=car, window=1)
    rejudged: list[int] = []
    cancelled = reprocessing.cancel(
        db=world.db, actor=ENGINEER, run_id=run.id, rejudge=rejudged.append
    )
    assert (cancelled.state, cancelled.cancelled, cancelled.in_flight) == ("cancelling", 3, 1)
    assert rejudged == [car], "its vehicle is judged now: its last drive will not judge it"
    assert [world.status(i)[0] for i in ids] == ["queued", "done", "done", "done"]
    assert world.process(ids[0]) == "done", "the queued drive must still be processed"
    world.dispatch(window=5)
    assert world.sent == [ids[0]], "nothing more is sent"
    assert world.progress(run.id).state == "cancelled"
    with pytest.raises(ConflictError, match="has ended already"):
        reprocessing.cancel(db=world.db, actor=ENGINEER, run_id=run.id)


def test_a_fleet_run_is_cancelled_by_an_admin_only(world):
    car = world.vehicle("car")
    world.drive(car, 351)
    run = world.start(scope=RunScope.all)
    with pytest.raises(ForbiddenError, match="admin"):
        reprocessing.cancel(db=world.db, actor=ENGINEER, run_id=run.id)
    assert reprocessing.cancel(db=world.db, actor=ADMIN, run_id=run.id).cancelled_at is not None


def test_the_vehicle_is_judged_after_its_last_drive_of_a_run_only(world):
    car, other = world.vehicle("car"), world.vehicle("other")
    ids = [world.drive(car, seed) for seed in (361, 362)]
    alone = world.drive(other, 363)
    world.start(vehicle_id=car, window=2)
    assert reprocessing.judging_deferred(world.db, ids[0]), "the other drive is still queued"
    assert world.process(ids[1]) == "done"
    assert not reprocessing.judging_deferred(world.db, ids[0]), "the last one judges"
    assert not reprocessing.judging_deferred(world.db, alone), "no run: judged at once"


def test_a_run_needs_something_to_do_and_its_arguments_in_its_scope(world):
    car = world.vehicle("car")
    with pytest.raises(ConflictError, match="nothing to reprocess: no finished drive matches"):
        world.start(vehicle_id=car)
    with pytest.raises(BadInputError, match="vehicle_id is given exactly"):
        world.start(scope=RunScope.all, vehicle_id=car)
    with pytest.raises(BadInputError, match="older_than is given exactly"):
        world.start(scope=RunScope.older_than)


# On SQLite only: what survives the kill is rows and the drives' own claims, the same on either
# backend; the dispatch's locking on PostgreSQL has the in-process tests above (a server
# restart there cost two minutes of the suite).
@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_a_run_over_the_api_survives_its_worker_killed_mid_run_and_the_cli_reads_it(
    fresh_service,
):
    """The worker is killed (as the OOM killer would) with drives in flight and more pending; a
    new worker finds the run in the database and finishes it: nothing is lost or done twice."""
    fresh_service.env |= {"TPMS_STALE_AFTER_S": "4", "TPMS_HEARTBEAT_S": "1"}
    fresh_service.start_server(worker=False)
    worker = fresh_service.start_worker()
    engineer = fresh_service.token("engineer")
    with fresh_service.client() as admin, fresh_service.client(engineer) as api:
        car = admin.post("/api/vehicles", json=v70()).json()["id"]
        ids = [
            upload(api, car, parquet_bytes(simulated(seconds=12.0, seed=370 + n)), f"{n}.parquet")
            for n in range(6)
        ]
        before = {i: wait_for(api, i) for i in ids}
        assert {d["status"] for d in before.values()} == {"done"}
        assert api.post("/api/reprocess", json={}).status_code == 403, "the fleet: admins only"
        bad = admin.post("/api/reprocess", json={"older_than": "newest"})
        assert bad.status_code == 422 and "older_than" in bad.text, bad.text
        started = api.post(f"/api/vehicles/{car}/reprocess")
        assert started.status_code == 202, started.text
        run = started.json()
        assert (run["total"], run["state"]) == (6, "running"), run
        progress = run
        while progress["done"] < 1:
            progress = api.get(f"/api/reprocess/{run['id']}").json()
            assert progress["state"] == "running", progress
            time.sleep(0.02)
        worker.send_signal(signal.SIGKILL)
        worker.wait(timeout=30)
        stopped = api.get(f"/api/reprocess/{run['id']}").json()
        assert stopped["pending"] > 0 and stopped["finished_at"] is None, stopped
        listed = api.get("/api/reprocess", params={"active": "true", "vehicle_id": car})
        assert [r["id"] for r in listed.json()] == [run["id"]], listed.text
        assert listed.headers["X-Total-Count"] == "1"

        fresh_service.start_worker()
        deadline = time.monotonic() + 180
        while (ended := api.get(f"/api/reprocess/{run['id']}").json())["finished_at"] is None:
            assert time.monotonic() < deadline, f"the run did not finish: {ended}"
            time.sleep(0.2)
        assert (ended["state"], ended["done"], ended["failed"]) == ("done", 6, 0), ended
        after = {i: api.get(f"/api/drives/{i}").json() for i in ids}
        assert all(d["status"] == "done" for d in after.values()), after
        assert settled_status(api, car)["rejudging_drives"] == 0
    cli = prefork.run(
        ["reprocess", "--status", str(run["id"])], env=fresh_service.env, check=False, timeout=120
    )
    assert cli.returncode == 0, cli.stderr
    assert f"run {run['id']} (vehicle {car}) done: 6/6 done, 0 failed" in cli.stdout, cli.stdout
