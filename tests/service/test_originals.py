"""The original uploads in the blob store (issue 21, part 3): compressed, byte for byte back,
kept once per content, deleted with their last drive; and a data directory of the layout before
the blob store (``uploads/<2 hex>/<sha256>``, uncompressed) moved forward by `migrate` while it
keeps being served. On a directory and on a real S3 endpoint (the scaled-out backend)."""

from __future__ import annotations

import hashlib
import secrets
import subprocess
import sys
from io import BytesIO

import pytest

from app.auth.roles import Actor, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.drives import service as drives
from app.drives import storage
from app.drives.storage import original_key
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from tests.service.conftest import REPO, blobs_of, stored_files, wait_for
from tests.service.drive_files import csv_bytes, parquet_bytes, simulated, v70
from tests.service.test_worker import upload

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


def test_an_original_comes_back_byte_for_byte_and_a_csv_is_stored_compressed(world):
    db, settings = world
    data = csv_bytes(simulated(seconds=30.0, seed=401))
    drive = store(db, settings, data)
    assert read_back(db, settings, drive.id) == data
    blobs = storage.originals(settings).blobs
    stored = blobs.get(original_key(drive.content_sha256))
    assert stored[:4] == b"\x28\xb5\x2f\xfd", "a zstd frame"
    # Counters as decimal text: zstd keeps well under half (the measured ratio is in the note).
    assert len(stored) < 0.5 * len(data), (len(stored), len(data))
    assert list((settings.data_dir / "uploads").rglob("*")) == [], "no temp file left"


def test_the_same_bytes_are_kept_once_and_go_with_their_last_drive(world):
    db, settings = world
    data = parquet_bytes(simulated(seconds=12.0, seed=402))
    first = store(db, settings, data)
    second = store(db, settings, data)  # another vehicle, the same bytes
    blobs = storage.originals(settings).blobs
    assert list(blobs.keys("originals/")) == [original_key(first.content_sha256)], "one blob"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=first.id)
    assert read_back(db, settings, second.id) == data, "still the other drive's"
    drives.delete(db=db, settings=settings, actor=TESTER, drive_id=second.id)
    assert list(blobs.keys("originals/")) == [], "nothing orphaned"


def test_a_data_dir_of_the_layout_before_the_blob_store_is_served_and_moved_forward(
    fresh_service,
):
    """The layout of every data directory before this change: each original uncompressed at
    ``uploads/<2 hex>/<sha256>``. Made here from a drive uploaded now, its blob taken back to
    that place, as it was stored then."""
    svc = fresh_service
    svc.start_server()
    data = csv_bytes(simulated(seconds=15.0, seed=403))
    sha = hashlib.sha256(data).hexdigest()
    with svc.client() as api:
        car = api.post("/api/vehicles", json=v70()).json()["id"]
        drive_id = upload(api, car, data, "old.csv")
        assert wait_for(api, drive_id)["status"] == "done"
    svc.stop()
    blobs = blobs_of(svc)
    legacy = svc.data_dir / "uploads" / sha[:2] / sha
    legacy.parent.mkdir(parents=True, exist_ok=True)
    legacy.write_bytes(data)
    blobs.delete(original_key(sha))
    assert stored_files(svc) == [str(legacy)], "today's layout: the file, no blob"

    svc.start_server(worker=False)  # no worker: nothing moves it meanwhile
    with svc.client() as api:
        before = api.get(f"/api/drives/{drive_id}/file")
        assert before.status_code == 200 and before.content == data, "served where it is"
    svc.stop()

    moved = subprocess.run(
        [sys.executable, "-m", "app", "migrate"],
        cwd=REPO,
        env=svc.env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert moved.returncode == 0, moved.stderr
    assert "1 original upload(s) moved to the blob store" in moved.stdout, moved.stdout
    assert stored_files(svc) == [f"blob:{original_key(sha)}"], "moved, and the old file gone"
    svc.start_server()
    with svc.client() as api:
        after = api.get(f"/api/drives/{drive_id}/file")
        assert after.content == data, "byte for byte from the blob store"
        assert after.headers["content-disposition"] == 'attachment; filename="old.csv"'
        assert api.delete(f"/api/drives/{drive_id}").status_code == 204
    assert stored_files(svc) == [], "deleted with its drive"
