"""What the blob store holds (issue 21, part 3): the original uploads, compressed, byte for
byte back, kept once per content, deleted with their last drive; each wheel's raw events and
speed, packed, named by the rows, never orphaned; and a data directory of the layout before
(originals at ``uploads/<2 hex>/<sha256>``, blobs in the database) moved forward by `migrate`
while it keeps being served. On a directory and on a real S3 endpoint (the scaled-out
backend)."""

from __future__ import annotations

import contextlib
import secrets
import time
from concurrent.futures import ThreadPoolExecutor
from io import BytesIO

import numpy as np
import pytest

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.blobs import LocalBlobs
from app.core.config import Settings
from app.core.db import Database
from app.drives import csvpack, ingest, layout, results, storage
from app.drives import repository as drive_rows
from app.drives import service as drives
from app.drives.storage import original_key, zstd_key
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker import tasks
from app.worker.queue import JobQueue
from tests import prefork
from tests.conftest import SQLITE
from tests.service.conftest import make_service, stored_files, wait_for
from tests.service.drive_files import csv_bytes, parquet_bytes, simulated, v70

TESTER = Actor.local("test", Via.cli)


@pytest.fixture
def world(tmp_path, backend_env, monkeypatch):
    for name, value in backend_env.items():  # boto3 reads its endpoint from the environment
        if name.startswith("AWS_"):
            monkeypatch.setenv(name, value)
    settings = Settings(
        data_dir=tmp_path,
        database_url=backend_env.get("TPMS_DATABASE_URL"),
        blob_url=backend_env.get("TPMS_BLOB_URL"),
    )
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    yield db, settings
    db.dispose()


def store(db, settings, data: bytes, name: str = "d.csv"):
    """The bytes uploaded for a new vehicle of their own."""
    made = VehicleCreate(**(v70() | {"name": f"car {secrets.token_hex(3)}"}))
    vehicle_id = vehicles.create(db=db, actor=TESTER, data=made).id
    drive, _ = drives.upload(
        db=db,
        settings=settings,
        actor=TESTER,
        enqueue=lambda _id: None,
        vehicle_id=vehicle_id,
        source=BytesIO(data),
        filename=name,
        label=None,
        started_at=None,
        pressures_kpa=None,
    )
    return drive


def read_back(db, settings, drive_id: int) -> bytes:
    return b"".join(drives.original_file(db=db, settings=settings, drive_id=drive_id).chunks())


def test_an_original_is_kept_as_zstd_then_a_done_drives_csv_as_its_columns(world):
    db, settings = world
    data = csv_bytes(simulated(seconds=30.0, seed=401))
    drive = store(db, settings, data)
    sha = drive.content_sha256
    blobs = storage.originals(settings).blobs
    assert list(blobs.keys("originals/")) == [zstd_key(sha)], "as it arrived: zstd"
    assert blobs.get(zstd_key(sha))[:4] == b"\x28\xb5\x2f\xfd", "a zstd frame"
    assert read_back(db, settings, drive.id) == data
    claimed = tasks.claim(db, settings, drive.id)
    assert tasks.store(db, claimed, tasks.compute(db, claimed, settings)) == "done"
    # What the worker does next (tests/service/test_drives_api.py sees a server's do it).
    tasks.compact_original(db, settings, claimed.content_sha256)
    assert list(blobs.keys("originals/")) == [original_key(sha)], "moved, not copied"
    stored = blobs.get(original_key(sha))
    assert csvpack.is_packed_csv(stored), "packed columns once the drive is done"
    # zstd keeps about a third of counters as decimal text; the columns a twentieth (measured
    # on a drive-hour: docs/storage.md).
    assert len(stored) < 0.1 * len(data), (len(stored), len(data))
    assert read_back(db, settings, drive.id) == data, "byte for byte from its columns"
    assert not storage.compact(db, settings, sha), "nothing left to compact"
    assert list((settings.data_dir / "uploads").rglob("*")) == [], "no temp file left"
    assert list((settings.data_dir / "compacting").iterdir()) == [], "nor of the compaction"


def test_a_drive_deleted_while_its_original_is_packed_leaves_no_blob(world):
    """A CI run: a vehicle deleted just after its drive was done kept its original. The delete
    took the zstd blob while the worker was packing it, and the worker then put the columns
    under the final key, which no drive named. Here the delete falls inside the packing."""
    db, settings = world
    data = csv_bytes(simulated(seconds=600.0, seed=412))  # packs in about half a second
    drive = store(db, settings, data)
    sha = drive.content_sha256
    work = settings.data_dir / "compacting"
    with ThreadPoolExecutor(1) as pool:
        compacting = pool.submit(storage.compact, db, settings, sha)
        deadline = time.monotonic() + 60
        while not any(  # unpacked in full: the packing has begun
            name.startswith("plain-") and size == len(data) for name, size in _sizes(work)
        ):
            assert not compacting.done(), "the compaction ended before it was seen packing"
            assert time.monotonic() < deadline, "the compaction never unpacked the original"
            time.sleep(0.001)
        drives.delete(db=db, settings=settings, actor=TESTER, drive_id=drive.id)
        compacting.result()
    left = list(storage.originals(settings).blobs.keys("originals/"))
    assert left == [], f"a deleted drive's original was kept: {left}"
    assert list(work.iterdir()) == [], "no temp file of the compaction left"


def _sizes(folder):
    """(name, bytes) of each file in it now (a file may go between listing and stat)."""
    found = []
    for path in folder.glob("*") if folder.is_dir() else []:
        with contextlib.suppress(FileNotFoundError):
            found.append((path.name, path.stat().st_size))
    return found


def test_a_file_the_csv_codec_cannot_render_exactly_keeps_its_zstd_bytes(world):
    db, settings = world
    data = csv_bytes(simulated(seconds=10.0, seed=409), column="time_s")  # floats
    drive = store(db, settings, data)
    blobs = storage.originals(settings).blobs
    as_arrived = blobs.get(zstd_key(drive.content_sha256))
    assert storage.compact(db, settings, drive.content_sha256)
    assert blobs.get(original_key(drive.content_sha256)) == as_arrived, "the same zstd bytes"
    assert read_back(db, settings, drive.id) == data


def test_a_zstd_original_of_the_layout_before_the_codec_is_served_then_moved(world):
    db, settings = world
    data = csv_bytes(simulated(seconds=15.0, seed=410))
    drive = store(db, settings, data)
    blobs = storage.originals(settings).blobs
    sha = drive.content_sha256
    assert read_back(db, settings, drive.id) == data, "served where it is"
    assert layout.upgrade(db, settings).originals == 1
    assert list(blobs.keys("originals/")) == [original_key(sha)], "moved, not copied"
    assert csvpack.is_packed_csv(blobs.get(original_key(sha)))
    assert read_back(db, settings, drive.id) == data, "byte for byte from its columns"
    assert layout.upgrade(db, settings).originals == 0, "idempotent"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=drive.id)
    assert list(blobs.keys("originals/")) == [], "deleted with its drive"


def test_the_same_bytes_are_kept_once_and_go_with_their_last_drive(world):
    db, settings = world
    data = parquet_bytes(simulated(seconds=12.0, seed=402))
    first = store(db, settings, data)
    second = store(db, settings, data)  # another vehicle, the same bytes
    blobs = storage.originals(settings).blobs
    assert list(blobs.keys("originals/")) == [zstd_key(first.content_sha256)], "one blob"
    stored = blobs.get(zstd_key(first.content_sha256))
    assert stored[:4] == b"\x28\xb5\x2f\xfd", "a Parquet file zstd-compressed"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first.id)
    assert read_back(db, settings, second.id) == data, "still the other drive's"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=second.id)
    assert list(blobs.keys("originals/")) == [], "nothing orphaned"


def test_originals_of_the_old_layout_are_served_where_they_are_then_moved_forward(world):
    """The layout of every data directory before the blob store: each original uncompressed at
    ``uploads/<2 hex>/<sha256>``. Made here from a drive uploaded now, its blob taken back to
    that place, as it was stored then."""
    db, settings = world
    data = csv_bytes(simulated(seconds=15.0, seed=403))
    drive = store(db, settings, data, "old.csv")
    originals = storage.originals(settings)
    legacy = settings.uploads_dir / drive.content_sha256[:2] / drive.content_sha256
    legacy.parent.mkdir(parents=True, exist_ok=True)
    legacy.write_bytes(data)
    originals.blobs.delete(zstd_key(drive.content_sha256))
    assert read_back(db, settings, drive.id) == data, "served where it is"
    assert layout.upgrade(db, settings).originals == 1
    assert not legacy.exists(), "moved, not copied"
    assert list(originals.blobs.keys("originals/")) == [original_key(drive.content_sha256)]
    assert read_back(db, settings, drive.id) == data, "byte for byte from the blob store"
    assert layout.upgrade(db, settings).originals == 0, "idempotent"


# On SQLite only: the command and the server on a data directory; the moves themselves have
# the in-process tests on both backends.
@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_migrate_moves_a_data_dir_of_the_old_layout_forward_and_the_server_serves_it(
    fresh_service, tmp_path
):
    svc = fresh_service
    settings = Settings(data_dir=svc.data_dir)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        data = csv_bytes(simulated(seconds=15.0, seed=408))
        drive = store(db, settings, data, "old.csv")
        # Back to the layout before: the original in uploads/, the events in the row.
        sha = drive.content_sha256
        legacy = settings.uploads_dir / sha[:2] / sha
        legacy.parent.mkdir(parents=True, exist_ok=True)
        legacy.write_bytes(data)
        storage.originals(settings).blobs.delete(zstd_key(sha))
        with db.write_session() as session:
            for row in drive_rows.wheels(session, drive.id):
                blob = storage.wheel_blobs(settings).get(row.raw_key)
                events = ingest.decode_events(blob)
                row.raw, row.raw_key = ingest.to_npz(events, counter_bits=16), None
        for key in blob_keys(settings, "events/"):
            storage.wheel_blobs(settings).discard(key)
    finally:
        db.dispose()
    assert stored_files(svc) == [str(legacy)], "today's layout: the file, no blob"
    moved = prefork.run(["migrate"], env=svc.env, check=False, timeout=120)
    assert moved.returncode == 0, moved.stderr
    assert (
        "moved to the blob store: 1 original upload(s), 2 wheel row(s)' events and speed"
        in moved.stdout
    ), moved.stdout
    assert stored_files(svc) == [f"blob:{original_key(sha)}"], "moved, and the old file gone"
    JobQueue(settings).enqueue(drive.id)  # its upload's wake-up (the test stored it itself)
    svc.start_server()
    with svc.client() as api:
        assert wait_for(api, drive.id)["status"] == "done", "processed from the moved events"
        after = api.get(f"/api/drives/{drive.id}/file")
        assert after.content == data, "byte for byte from the blob store"
        assert after.headers["content-disposition"] == 'attachment; filename="old.csv"'
        assert api.delete(f"/api/drives/{drive.id}").status_code == 204
    assert stored_files(svc) == [], "deleted with its drive"
    assert blob_keys(settings, "events/") == blob_keys(settings, "uniform/") == []


def blob_keys(settings, prefix: str) -> list[str]:
    return list(storage.wheel_blobs(settings).blobs.keys(prefix))


def wheel_rows(db, drive_id: int):
    with db.read_session() as session:
        return [
            (w.wheel, w.raw, w.raw_key, w.uniform, w.uniform_key)
            for w in drive_rows.wheels(session, drive_id, with_uniform=True)
        ]


def test_a_wheels_events_and_speed_live_packed_in_the_store_and_go_with_the_drive(world):
    db, settings = world
    drive = store(db, settings, parquet_bytes(simulated(seconds=20.0, seed=404)))
    rows = wheel_rows(db, drive.id)
    assert all(raw is None and key.startswith("events/") for _, raw, key, _, _ in rows), rows
    claimed = tasks.claim(db, settings, drive.id)
    assert tasks.store(db, claimed, tasks.compute(db, claimed, settings), settings=settings) == (
        "done"
    )
    rows = wheel_rows(db, drive.id)
    assert all(u is None and k.startswith("uniform/") for _, _, _, u, k in rows), rows
    speed = drives.drive_results(db=db, drive_id=drive.id, uniform_from=settings)
    assert all(w.uniform.uniform_speed_rad_s.size > 1000 for w in speed.wheels.values())
    assert len(blob_keys(settings, "events/")) == len(blob_keys(settings, "uniform/")) == 2
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=drive.id)
    assert blob_keys(settings, "events/") == blob_keys(settings, "uniform/") == [], "orphans"


def test_a_superseded_job_takes_its_speed_blobs_with_it(world):
    db, settings = world
    drive = store(db, settings, parquet_bytes(simulated(seconds=20.0, seed=405)))
    claimed = tasks.claim(db, settings, drive.id)
    computed = tasks.compute(db, claimed, settings)
    assert len(blob_keys(settings, "uniform/")) == 2, "the job put them before storing"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=drive.id)
    assert tasks.store(db, claimed, computed, settings=settings) == "superseded"
    assert blob_keys(settings, "uniform/") == blob_keys(settings, "events/") == []


def test_a_delete_of_a_twin_while_a_drive_is_processed_never_leaves_it_done_without_speed(
    world,
):
    """The worker's side of defect 8: two vehicles' drives of the same bytes have the same
    speed blobs. A job put them (a no-op: the twin's were there), the twin was deleted (the
    blobs unused: the job had not committed), and the job committed `done` naming blobs that
    were gone. Now the job's commit checks them under the delete's lock."""
    db, settings = world
    data = parquet_bytes(simulated(seconds=20.0, seed=408))
    first = store(db, settings, data)
    claimed = tasks.claim(db, settings, first.id)
    assert tasks.store(db, claimed, tasks.compute(db, claimed, settings), settings=settings) == (
        "done"
    )
    second = store(db, settings, data)  # another vehicle, the same bytes
    claimed = tasks.claim(db, settings, second.id)
    computed = tasks.compute(db, claimed, settings)
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first.id)
    result = tasks.store(db, claimed, computed, settings=settings)
    named = [key for _, _, _, _, key in wheel_rows(db, second.id) if key]
    missing = [key for key in named if not storage.wheel_blobs(settings).blobs.exists(key)]
    assert missing == [], f"the drive ({result}) names speed blobs that are gone: {missing}"
    if result != "done":
        status = drives.get(db=db, drive_id=second.id)
        assert result == "failed" and "reprocess" in status.error, (result, status.error)


def test_rows_of_the_layout_before_the_blob_store_are_moved_out_and_still_process(world):
    """Before this change a wheel row held its events as .npz and its speed as .npz itself."""
    db, settings = world
    data = parquet_bytes(simulated(seconds=20.0, seed=406))
    drive = store(db, settings, data)
    claimed = tasks.claim(db, settings, drive.id)
    tasks.store(db, claimed, tasks.compute(db, claimed, settings))
    stored = drives.drive_results(db=db, drive_id=drive.id, uniform_from=settings)
    events = {}
    with db.write_session() as session:  # back to the old layout
        for row in drive_rows.wheels(session, drive.id, with_uniform=True):
            events[row.wheel] = ingest.decode_events(storage.wheel_blobs(settings).get(row.raw_key))
            speed = stored.wheels[row.wheel].uniform
            row.raw, row.raw_key = ingest.to_npz(events[row.wheel], counter_bits=16), None
            row.uniform, row.uniform_key = results.to_blob(speed), None
    for key in blob_keys(settings, "events/") + blob_keys(settings, "uniform/"):
        storage.wheel_blobs(settings).discard(key)
    old = drives.drive_results(db=db, drive_id=drive.id, uniform_from=settings)
    moved = layout.upgrade(db, settings)
    assert moved.wheels == 2, moved
    rows = wheel_rows(db, drive.id)
    assert all(raw is None and u is None and rk and uk for _, raw, rk, u, uk in rows), rows
    new = drives.drive_results(db=db, drive_id=drive.id, uniform_from=settings)
    for wheel, before in old.wheels.items():
        np.testing.assert_array_equal(
            new.wheels[wheel].uniform.uniform_speed_rad_s,
            before.uniform.uniform_speed_rad_s,
            err_msg=f"{wheel}: the speed, exactly",
        )
        key = next(rk for w, _, rk, _, _ in rows if w == wheel)
        back = ingest.decode_events(storage.wheel_blobs(settings).get(key))
        np.testing.assert_array_equal(back, events[wheel], err_msg=f"{wheel}: the events")
    assert layout.upgrade(db, settings).wheels == 0, "idempotent"
    drives.reprocess(db=db, enqueue=lambda _id: None, actor=TESTER, drive_id=drive.id)
    claimed = tasks.claim(db, settings, drive.id)
    assert tasks.store(db, claimed, tasks.compute(db, claimed, settings)) == "done"


def test_only_old_blobs_no_row_names_are_swept(world):
    db, settings = world
    drive = store(db, settings, parquet_bytes(simulated(seconds=12.0, seed=407)))
    blobs = storage.wheel_blobs(settings)
    orphan = blobs.put(storage.EVENTS_PREFIX, b"left by a killed job")
    # An original compacted while its drive was deleted (the compaction put it after the
    # delete): no drive has its hash.
    lost_original = original_key("ab" * 32)
    blobs.blobs.put(lost_original, b"compacted too late")
    assert layout.sweep_orphans(db, settings) == 0, "a fresh blob may be a commit in flight"
    assert layout.sweep_orphans(db, settings, older_than_s=-60) == 2
    assert not blobs.blobs.exists(orphan) and not blobs.blobs.exists(lost_original)
    named = [key for _, _, key, _, _ in wheel_rows(db, drive.id)]
    named.append(zstd_key(drive.content_sha256))
    assert all(blobs.blobs.exists(key) for key in named), "named blobs stay, however old"


def test_a_delete_between_an_uploads_puts_and_its_commit_loses_nothing(world):
    """Issue 22, defect 8: drive A deleted while the same bytes upload to another vehicle; the
    delete saw the bytes unused between the upload's put and its commit, and the new drive
    ended `done` with its original gone. Here the delete is made to fall exactly there."""
    db, settings = world
    data = csv_bytes(simulated(seconds=12.0, seed=411))
    first = store(db, settings, data)
    other = VehicleCreate(**(v70() | {"name": f"car {secrets.token_hex(3)}"}))
    other_id = vehicles.create(db=db, actor=TESTER, data=other).id
    staged = drives.stage_upload(
        db=db,
        settings=settings,
        vehicle_id=other_id,
        received=storage.receive(BytesIO(data), settings),
        filename="again.csv",
        label=None,
        started_at=None,
        pressures_kpa=None,
    )
    assert isinstance(staged, drives.StagedUpload)
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first.id)
    second, created = drives.commit_upload(db=db, settings=settings, actor=TESTER, staged=staged)
    assert created
    assert read_back(db, settings, second.id) == data, "the original is there"
    claimed = tasks.claim(db, settings, second.id)
    assert tasks.store(db, claimed, tasks.compute(db, claimed, settings)) == "done", (
        "and every wheel's events"
    )
    assert list((settings.data_dir / "uploads").rglob("incoming-*")) == [], "no temp file left"


def test_an_original_caught_between_its_two_keys_is_counted_once(tmp_path):
    """`Originals.compact` puts the final blob whole before the zstd one goes, so a count taken
    in between saw both keys. The tests' `stored_files` named that original twice, and a refused
    upload on the shared server seemed to leave one behind (a fresh-clone run saw it)."""
    svc = make_service(tmp_path / "data")
    blobs = LocalBlobs(svc.data_dir / "blobs")
    sha256 = "ab" * 32
    for key in (zstd_key(sha256), original_key(sha256)):
        blobs.put(key, b"the same original")
    assert stored_files(svc) == [f"blob:{original_key(sha256)}"], "counted once"
