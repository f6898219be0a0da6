"""A full disk, made for real (issue 22, defect 9): the data directory on a small tmpfs of its
own, filled up under a running server. Reads go on (a token's first use no longer needs a
write), writes say what is wrong (507), /healthz says it too, nothing is lost, and everything
works again once there is room, without a restart. On SQLite: the data directory is the
database's disk."""

from __future__ import annotations

import contextlib
import os
import pwd
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from bench.localbackends import S3Server, TcpGate
from tests.conftest import SQLITE
from tests.service.conftest import REPO, make_service, wait_for
from tests.service.drive_files import csv_bytes, simulated, v70

pytestmark = pytest.mark.service


@pytest.fixture
def small_disk(tmp_path):
    """A 48 MB filesystem of the test's own (tmpfs: root may mount one here)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48m", "tmpfs", str(mount)], check=True)
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(disk: Path) -> Path:
    """Fill the filesystem to its last byte."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_CREAT | os.O_WRONLY)
    try:
        for size in (1 << 20, 4096, 1):
            with contextlib.suppress(OSError):
                while True:
                    os.write(fd, b"\0" * size)
    finally:
        os.close(fd)
    return filler


def checks(client) -> dict:
    return client.get("/healthz").json()


@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_a_full_disk_keeps_reads_going_says_so_and_recovers(small_disk, backend):
    svc = make_service(small_disk / "data")
    svc.start_server()
    try:
        viewer = svc.token("viewer")  # not used yet: its first use notes the time (a write)
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            first = csv_bytes(simulated(seconds=10.0, seed=601))
            made = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("a.csv", first)}
            )
            drive_id = made.json()["id"]
            assert wait_for(api, drive_id)["status"] == "done"
            name, password = svc.user("engineer")
        filler = fill(small_disk)
        with svc.client(viewer) as reader:
            listed = reader.get("/api/vehicles")
            assert listed.status_code == 200, f"a read needs no write: {listed.text}"
            assert reader.get(f"/api/drives/{drive_id}/file").content == first, "nothing lost"
        with svc.client() as api:
            more = csv_bytes(simulated(seconds=10.0, seed=602))
            refused = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("b.csv", more)}
            )
            assert refused.status_code == 507, refused.text
            assert "storage is full" in refused.json()["detail"]
            health = checks(api)
            assert health["status"] != "ok" and health["storage"]["ok"] is False, health
        with svc.anonymous() as browser:
            login = browser.post("/api/auth/login", json={"name": name, "password": password})
            assert login.status_code in (503, 507), login.text
        filler.unlink()
        with svc.client() as api:
            deadline = time.monotonic() + 30
            while checks(api)["status"] != "ok":
                assert time.monotonic() < deadline, checks(api)
                time.sleep(0.2)
            again = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("b.csv", more)}
            )
            assert again.status_code == 202, again.text
            assert wait_for(api, again.json()["id"])["status"] == "done"
    finally:
        svc.stop()


@pytest.fixture
def s3_behind_gate(tmp_path):
    """moto's S3 server of the test's own, reached through a gate the test can close."""
    s3 = S3Server(tmp_path)
    s3.start()
    gate = TcpGate(s3.port)
    gate.open()
    yield s3, gate
    gate.close()
    s3.stop()


@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_an_object_store_outage_is_503_loses_nothing_and_ends_by_itself(s3_behind_gate, backend):
    """Issue 22: with the object store unreachable, every request that needs it answered 500
    (botocore's errors were nobody's). Now 503 with Retry-After, as a database outage; a
    refused upload leaves nothing behind; a worker that meets the outage waits it out."""
    s3, gate = s3_behind_gate
    svc = make_service(s3.root / "data", **(s3.env() | {"AWS_ENDPOINT_URL": gate_url(gate)}))
    svc.start_server(worker=False)  # the worker starts once the store is down
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            first = csv_bytes(simulated(seconds=10.0, seed=611))
            uploads = f"/api/vehicles/{vehicle['id']}/drives"
            drive_id = api.post(uploads, files={"file": ("a.csv", first)}).json()["id"]
            assert api.get(f"/api/drives/{drive_id}/file").content == first
            gate.close()
            got = api.get(f"/api/drives/{drive_id}/file")
            assert got.status_code == 503, got.text
            assert "object store" in got.json()["detail"] and int(got.headers["Retry-After"]) >= 1
            more = csv_bytes(simulated(seconds=10.0, seed=612))
            refused = api.post(uploads, files={"file": ("b.csv", more)})
            assert refused.status_code == 503, refused.text
            listed = api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
            assert [d["id"] for d in listed] == [drive_id], "the refused upload left no drive"
            left = [p for p in (svc.data_dir / "uploads").rglob("*") if p.is_file()]
            assert left == [], "nor a temp file"
            health = checks(api)
            assert health["status"] != "ok" and health["blobs"]["ok"] is False, health
            svc.start_worker()
            log = svc.data_dir / "worker.log"
            deadline = time.monotonic() + 60
            while "storage error, retrying" not in log.read_text():
                assert time.monotonic() < deadline, "the worker never met the outage"
                assert api.get(f"/api/drives/{drive_id}").json()["status"] != "failed"
                time.sleep(0.2)
            gate.open()
            assert wait_for(api, drive_id)["status"] == "done", "done once the store was back"
            assert api.get(f"/api/drives/{drive_id}/file").content == first, "nothing lost"
            again = api.post(uploads, files={"file": ("b.csv", more)})
            assert again.status_code == 202, again.text
            assert wait_for(api, again.json()["id"])["status"] == "done"
            assert checks(api)["status"] == "ok"
    finally:
        svc.stop()


def gate_url(gate: TcpGate) -> str:
    return f"http://127.0.0.1:{gate.port}"


# The server as root without the capabilities that let root write or re-mode another user's
# file: the permissions of the database file then hold for it as for any service user.
NOBODY = pwd.getpwnam("nobody").pw_uid
AS_SERVICE_USER = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]


@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_a_database_read_only_at_start_is_reported_and_writes_are_503_not_500(tmp_path, backend):
    """Issue 22, defect 10: a server started on a SQLite file it could not write said `ok` on
    /healthz and answered 500 "attempt to write a readonly database" to uploads and logins.
    Now /healthz says the database is not writable and writes are 503 with Retry-After; once
    the files are writable, a restart serves. (Recovery without a restart is not done: a
    connection opened read-only stays so, and SQLite shares the read-only -shm mapping with
    every connection the process opens while one is open. Dropping the pools on the error
    recovered 1 run in 4; unpooled connections recovered always but cost 0.5-0.7 ms a session
    and made a full disk fail reads.)"""
    svc = make_service(tmp_path / "data")
    made = subprocess.run(
        [sys.executable, "-m", "app", "migrate"], cwd=REPO, env=svc.env, capture_output=True
    )
    assert made.returncode == 0, made.stderr
    database = svc.data_dir / "tpms.sqlite3"
    os.chown(database, NOBODY, NOBODY)  # another user's file, readable by all
    database.chmod(0o644)
    svc.launcher = AS_SERVICE_USER
    svc.start_server(healthy=False)
    try:
        with svc.client() as api:
            health = checks(api)
            assert health["status"] != "ok", health
            assert health["database_writable"]["ok"] is False and health["database"]["ok"], health
            assert api.get("/api/vehicles").status_code == 200, "reads go on"
            refused = api.post("/api/vehicles", json=v70())
            assert refused.status_code == 503, refused.text
            assert "read-only" in refused.json()["detail"] and "Retry-After" in refused.headers
            # At once, from several threads of the web process: each a read (200) or a refused
            # write (503), none a 500.
            with ThreadPoolExecutor(8) as pool:
                codes = list(
                    pool.map(
                        lambda i: (
                            (api.get if i % 2 else api.post)(
                                "/api/vehicles", **({} if i % 2 else {"json": v70()})
                            ).status_code
                        ),
                        range(32),
                    )
                )
            assert set(codes) == {200, 503}, codes
            # The operator's fix, `chown -R` (SQLite gave the journal files the database's
            # owner and mode), then a restart.
            for path in svc.data_dir.glob("tpms.sqlite3*"):
                os.chown(path, 0, 0)
                path.chmod(0o600)
        svc.stop()
        svc.start_server()
        with svc.client() as api:
            assert checks(api)["status"] == "ok", checks(api)
            made = api.post("/api/vehicles", json=v70())
            assert made.status_code == 201, made.text
            data = csv_bytes(simulated(seconds=10.0, seed=621))
            upload = api.post(
                f"/api/vehicles/{made.json()['id']}/drives", files={"file": ("a.csv", data)}
            )
            assert upload.status_code == 202, upload.text
            assert wait_for(api, upload.json()["id"])["status"] == "done", "the worker too"
    finally:
        svc.stop()
