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
from tests import prefork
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
# A process killed after a write (a crash, a power cut, an OOM kill) leaves the WAL and its
# -shm index beside the database. Opened by a process that cannot write them, the -shm is
# mapped read-only, and SQLite shares that one mapping among all of the process's connections.
KILLED_AFTER_A_WRITE = """
import os, sqlite3, sys
connection = sqlite3.connect(sys.argv[1])
connection.execute("PRAGMA journal_mode=WAL")
connection.execute("UPDATE alembic_version SET version_num = version_num")
connection.commit()
os._exit(0)
"""


def hand_to_another_user(data_dir: Path) -> None:
    """The database as a process killed after a write left it, then given to `nobody`,
    readable by all (as a restore from a backup by the wrong user would)."""
    database = data_dir / "tpms.sqlite3"
    subprocess.run([sys.executable, "-c", KILLED_AFTER_A_WRITE, str(database)], check=True)
    files = sorted(data_dir.glob("tpms.sqlite3*"))
    assert [f.name for f in files] == ["tpms.sqlite3", "tpms.sqlite3-shm", "tpms.sqlite3-wal"]
    for path in files:
        os.chown(path, NOBODY, NOBODY)
        path.chmod(0o644)


@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_a_database_read_only_at_start_is_reported_refused_as_503_and_recovers_by_itself(
    tmp_path, backend
):
    """Issue 22, defect 10: a server started on a SQLite file it could not write said `ok` on
    /healthz, answered 500 "attempt to write a readonly database" to uploads and logins, and
    went on doing so after the files were made writable, until a restart. Now /healthz says
    the database is not writable, writes are 503 with Retry-After, and once the files are
    writable the same processes (web and worker) serve writes again, without a restart. (The
    hard part: SQLite shares a read-only -shm mapping with every connection its process opens
    while one is open; dropping the pools while a session was out recovered 1 run in 4.)"""
    svc = make_service(tmp_path / "data")
    made = prefork.run(["migrate"], env=svc.env, check=False, timeout=120)
    assert made.returncode == 0, made.stderr
    hand_to_another_user(svc.data_dir)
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

            def mixed(count: int) -> list[int]:
                # At once, from several threads of the web process: reads and writes.
                def one(i: int) -> int:
                    if i % 2:
                        return api.get("/api/vehicles").status_code
                    return api.post("/api/vehicles", json=v70()).status_code

                with ThreadPoolExecutor(8) as pool:
                    return list(pool.map(one, range(count)))

            codes = mixed(32)
            assert set(codes) == {200, 503}, f"each a read or a refused write, none a 500: {codes}"
            # The operator's fix, `chown -R`, while requests keep coming: no restart.
            with ThreadPoolExecutor(1) as background:
                during = background.submit(mixed, 48)
                for path in svc.data_dir.glob("tpms.sqlite3*"):
                    os.chown(path, 0, 0)
                    path.chmod(0o600)
                assert 500 not in during.result(), "no 500 while the files change hands"
            deadline = time.monotonic() + 15.0
            while checks(api)["status"] != "ok" and time.monotonic() < deadline:
                time.sleep(0.2)
            assert checks(api)["status"] == "ok", checks(api)
            assert set(mixed(32)) == {200, 201}, "every write of the same process goes through"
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


# Run as AS_SERVICE_USER on a database migrated by root and handed to nobody. Two threads keep
# read sessions out without a gap (each opens its next before the other's ends), as a loaded
# web process does, while a write is refused and the files are given back (CAP_CHOWN is kept:
# the operator's fix, from inside). Then writes are tried for 10 s. argv: data dir, and
# "dispose" to also drop the pools at each refusal, as the web's error handler did before.
READ_ONLY_SESSIONS = """
import os, sys, threading, time
from pathlib import Path
from sqlalchemy import text
from app.core.config import Settings
from app.core.db import Database

db = Database.from_settings(Settings())
probe = text("DELETE FROM worker_beat WHERE 1 = 0")
stop = threading.Event()

def reads(offset_s):
    time.sleep(offset_s)
    while not stop.is_set():
        with db.read_session() as session:
            session.execute(text("SELECT count(*) FROM vehicle")).all()
            time.sleep(0.04)

def write():
    with db.write_session() as writer:
        writer.execute(probe)

readers = [threading.Thread(target=reads, args=(i * 0.02,)) for i in range(2)]
for reader in readers:
    reader.start()
time.sleep(0.1)
try:
    write()
    print("write while read-only: accepted")
except Exception as exc:
    print("write while read-only: refused", type(exc).__name__)
for path in Path(sys.argv[1]).glob("tpms.sqlite3*"):
    os.chown(path, 0, 0)
deadline = time.monotonic() + 10.0
while True:
    try:
        write()
        print("write once writable: accepted")
        break
    except Exception as exc:
        if "dispose" in sys.argv:
            db.dispose()
        if time.monotonic() > deadline:
            print("write once writable: refused", type(exc).__name__)
            break
        time.sleep(0.1)
stop.set()
for reader in readers:
    reader.join()
"""


def test_a_session_out_while_the_file_is_fixed_does_not_keep_the_process_read_only(tmp_path):
    """Defect 10's hard case, step by step in one process: a read session opened while the
    file was read-only is still out when a write is refused and when the files are given
    back. Dropping the pools at the refusal left that session's connection in the old pool,
    open, and with it SQLite's read-only -shm mapping for every later connection: writes
    stayed refused. The pools must be dropped once no session is out."""
    svc = make_service(tmp_path / "data")
    made = prefork.run(["migrate"], env=svc.env, check=False, timeout=120)
    assert made.returncode == 0, made.stderr
    hand_to_another_user(svc.data_dir)
    ran = subprocess.run(
        [*AS_SERVICE_USER, sys.executable, "-c", READ_ONLY_SESSIONS, str(svc.data_dir)],
        cwd=REPO,
        env=svc.env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ran.returncode == 0, ran.stderr
    lines = ran.stdout.splitlines()
    assert lines[0].startswith("write while read-only: refused"), lines
    assert lines[1] == "write once writable: accepted", lines
