"""Real processes for the service tests: `python -m app serve` (and workers) on a free port,
with a real SQLite file in a temporary data directory, or a PostgreSQL database and a Redis queue
of their own (`tests/conftest.py`), talked to over real HTTP."""

from __future__ import annotations

import fcntl
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest

from app.core.blobs import BlobStore, LocalBlobs, S3Blobs
from app.core.config import Settings
from app.core.db import Database
from app.core.keepalive import CLIENT_LIMITS
from bench.localbackends import free_port
from tests import prefork
from tests.conftest import DRIVE_CACHE_ENV, SQLITE

REPO = Path(__file__).resolve().parents[2]


# Running services by base URL, for the browser tests' sign-in (tests/e2e/conftest.open_page).
RUNNING: dict[str, Service] = {}


@dataclass
class Service:
    data_dir: Path
    env: dict[str, str]
    port: int = 0
    procs: list[subprocess.Popen | prefork.ForkedProcess] = field(default_factory=list)
    users: dict[str, tuple[str, str]] = field(default_factory=dict)
    # Put before each process's command line (e.g. setpriv, to run it with fewer privileges).
    launcher: list[str] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def admin_token(self) -> str:
        """The service's TPMS_BOOTSTRAP_TOKEN: an admin for the tests' set-up."""
        return self.env["TPMS_BOOTSTRAP_TOKEN"]

    def client(self, token: str | None = None) -> httpx.Client:
        """A client with an API token (default: the bootstrap admin's)."""
        headers = {"Authorization": f"Bearer {token or self.admin_token}"}
        return httpx.Client(base_url=self.url, timeout=60, headers=headers, limits=CLIENT_LIMITS)

    def anonymous(self) -> httpx.Client:
        """A client with no credential (a browser before its login, or a stranger)."""
        return httpx.Client(base_url=self.url, timeout=60, limits=CLIENT_LIMITS)

    def user(self, role: str = "admin") -> tuple[str, str]:
        """(name, password) of a user with `role`, created through the API on first use."""
        if role not in self.users:
            name, password = f"{role}-{secrets.token_hex(3)}", secrets.token_urlsafe(12)
            with self.client() as api:
                made = api.post(
                    "/api/users", json={"name": name, "role": role, "password": password}
                )
                assert made.status_code == 201, made.text
            self.users[role] = (name, password)
        return self.users[role]

    def token(self, role: str = "admin") -> str:
        """A new API token of the `role` user (`user`)."""
        name, _ = self.user(role)
        with self.client() as api:
            users = api.get("/api/users", params={"limit": 1000}).json()
            user_id = next(u["id"] for u in users if u["name"] == name)
            made = api.post("/api/tokens", json={"name": "test", "user_id": user_id})
            assert made.status_code == 201, made.text
            return made.json()["token"]

    def command(self, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        """`python -m app ARGS...` in this service's environment, to its end (checked)."""
        return prefork.run(list(args), env=self.env, timeout=timeout)

    def start_server(self, *, worker: bool = True, healthy: bool = True) -> None:
        """Start `serve` and wait until /healthz says ok (`healthy=False`: until it answers at
        all, for a server started on a fault)."""
        self.port = free_port()
        args = ["serve", "--port", str(self.port)]
        if not worker:
            args.append("--no-worker")
        self.procs.append(self._spawn(args, "server"))
        # Generous: under the parallel suite a start (imports, migrations) competes with three
        # other workers' for two cores, and 60 s was once not enough.
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code in (
                    (200,) if healthy else (200, 503)
                ):
                    RUNNING[self.url] = self
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("server did not come up; see " + str(self.data_dir / "server.log"))

    def start_worker(self) -> subprocess.Popen | prefork.ForkedProcess:
        proc = self._spawn(["worker"], "worker")
        self.procs.append(proc)
        return proc

    def _spawn(self, args: list[str], name: str) -> subprocess.Popen | prefork.ForkedProcess:
        """`python -m app ARGS` in a session of its own, its output in NAME.log: forked from
        the prefork server (tests/prefork.py), or exec'd under `launcher`."""
        with (self.data_dir / f"{name}.log").open("ab") as log:  # the child keeps its own copy
            if prefork.enabled() and not self.launcher:
                return prefork.popen(args, env=self.env, cwd=REPO, log=log)
            return subprocess.Popen(
                [*self.launcher, sys.executable, "-m", "app", *args],
                cwd=REPO,
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def stop(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self.procs.clear()


def make_service(data_dir: Path, **env: str) -> Service:
    data_dir.mkdir(parents=True, exist_ok=True)
    full_env = (
        os.environ
        | {
            "TPMS_DATA_DIR": str(data_dir),
            "TPMS_HEARTBEAT_S": "0.5",
            "TPMS_STALE_AFTER_S": "3",
            "PYTHONUNBUFFERED": "1",
            "TPMS_BOOTSTRAP_TOKEN": "test-bootstrap-" + secrets.token_hex(24),
            # The suite hammers one token; the rate limit and the uploads a user may stream
            # at once have tests of their own.
            "TPMS_RATE_LIMIT_PER_S": "100000",
            "TPMS_RATE_LIMIT_BURST": "100000",
            "TPMS_MAX_UPLOADS_PER_USER": "100000",
        }
        | env
    )
    return Service(data_dir=data_dir, env=full_env)


# One server with an embedded worker per backend for the whole session; tests make their own
# vehicles. Not one parametrized fixture: pytest tears such a fixture down whenever the next test
# has the other parameter, which under `--dist loadfile` is at every module - a server per module
# and backend, nine CPU seconds each, a quarter of the suite's starts.
@pytest.fixture(scope="session")
def sqlite_service(tmp_path_factory) -> Iterator[Service]:
    svc = make_service(tmp_path_factory.mktemp("service"))
    yield from _running(svc)


@pytest.fixture(scope="session")
def postgres_service(tmp_path_factory, backends) -> Iterator[Service]:
    svc = make_service(tmp_path_factory.mktemp("service"), **backends.env())
    yield from _running(svc)  # stopped before its PostgreSQL and Redis: it was started after


def _running(svc: Service) -> Iterator[Service]:
    try:
        svc.start_server()
        yield svc
    finally:
        svc.stop()


@pytest.fixture(scope="session")
def service(backend, request) -> Service:
    """The session's server on `backend`."""
    return request.getfixturevalue("sqlite_service" if backend == SQLITE else "postgres_service")


@pytest.fixture
def service_db(service: Service) -> Iterator[Database]:
    """The session server's database, opened from the test (to read what it stored, or to
    put it in a state a race leaves it in)."""
    database = Database.from_settings(
        Settings(data_dir=service.data_dir, database_url=service.env.get("TPMS_DATABASE_URL"))
    )
    yield database
    database.dispose()


@pytest.fixture
def api(service: Service) -> Iterator[httpx.Client]:
    with service.client() as client:
        yield client


@pytest.fixture
def fresh_service(tmp_path, backend_env) -> Iterator[Service]:
    """A service of the test's own, started by the test (e.g. without a worker)."""
    svc = make_service(tmp_path / "data", **backend_env)
    yield svc
    svc.stop()


def seeded_demo(svc: Service) -> None:
    """Fill the service's data directory (not started yet, on SQLite) with the demo fleet of
    `python -m app demo`. The command runs once per test run, into the directory the run's
    pytest-xdist workers share (tests/conftest.py), under a lock; every caller gets a copy. It
    costs about 100 CPU s, and the demo is seeded: every run of it stores the same fleet."""
    cache = os.environ.get(DRIVE_CACHE_ENV)
    if not cache:
        svc.command("demo")
        return
    made = Path(cache) / "demo-data"
    with (Path(cache) / "demo.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # the other workers wait for the one making it
        if not made.exists():
            building = Path(cache) / f"demo-data.{os.getpid()}.partial"
            shutil.rmtree(building, ignore_errors=True)
            subprocess.run(
                [sys.executable, "-m", "app", "demo"],
                cwd=REPO,
                env=svc.env | {"TPMS_DATA_DIR": str(building)},
                check=True,
                capture_output=True,
                timeout=900,
            )
            os.replace(building, made)
    shutil.copytree(made, svc.data_dir, dirs_exist_ok=True)


def blobs_of(service: Service) -> BlobStore:
    """The service's blob store, opened from the test (its directory, or its bucket on the S3
    endpoint the service's environment names)."""
    url = service.env.get("TPMS_BLOB_URL")
    if not url:
        return LocalBlobs(service.data_dir / "blobs")
    import boto3

    client = boto3.client(
        "s3",
        endpoint_url=service.env["AWS_ENDPOINT_URL"],
        aws_access_key_id=service.env["AWS_ACCESS_KEY_ID"],
        aws_secret_access_key=service.env["AWS_SECRET_ACCESS_KEY"],
        region_name=service.env["AWS_DEFAULT_REGION"],
    )
    parts = urlsplit(url)
    return S3Blobs(parts.netloc, parts.path, client=client)


def stored_files(service: Service) -> list[str]:
    """Every original the service keeps (by its final key, as packed or zstd, while an
    upload's zstd blob waits to move there) and every file in its uploads directory (uploads
    still arriving, and originals of the layout before the blob store)."""
    # By the final key: a zstd original of an upload moves there once its drive is done, put
    # whole before the zstd blob goes (Originals.compact), so for a moment it is under both.
    originals = sorted(
        {f"blob:{k.removesuffix('.zst')}" for k in blobs_of(service).keys("originals/")}
    )
    uploads = service.data_dir / "uploads"
    return originals + sorted(str(p) for p in uploads.rglob("*") if p.is_file())


def left_behind(service: Service, before: list[str]) -> list[str]:
    """What `stored_files` holds now that it did not hold `before`: what a refused upload
    left. Not `== before`: on the session's server an earlier test's drive may be deleted or
    its original moved meanwhile (a fresh-clone run saw one go), and that is not this test's."""
    return sorted(set(stored_files(service)) - set(before))


def settled_status(client: httpx.Client, vehicle_id: int, timeout=120.0) -> dict:
    """The vehicle's status once its stored judgement has caught up (`rejudging_drives` 0): a
    drive dated before others, or a recalibration, is judged by the worker after it is done."""
    deadline = time.monotonic() + timeout
    while True:
        body = client.get(f"/api/vehicles/{vehicle_id}/status").json()
        if not body["rejudging_drives"]:
            return body
        assert time.monotonic() < deadline, f"still re-judging after {timeout} s: {body}"
        time.sleep(0.1)


def wait_for(client: httpx.Client, drive_id: int, statuses=("done", "failed"), timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        body = client.get(f"/api/drives/{drive_id}").json()
        if body["status"] in statuses:
            return body
        time.sleep(0.1)
    raise AssertionError(f"drive {drive_id} still {body['status']} after {timeout} s")
