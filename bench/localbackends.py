"""Throwaway PostgreSQL, Redis and S3 servers for the tests and benchmarks, on loopback.

Each is a real server (Debian's `postgresql` and `redis-server` packages, moto's S3 server
mode) in a temporary
directory on a free port, started once per test session and removed after it. Tests take a
database, a queue name and a bucket of their own from them (`Backends.env`), so no two
services share state. `make test` only installs the
packages (`make backends`); starting them is the tests' job.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path

POSTGRES_USER = "postgres"  # Debian's package creates it; initdb refuses to run as root


# Under pytest-xdist each worker takes ports from a block of its own, below Linux's ephemeral
# range (32768+), so a port one worker found free cannot be taken by another worker's server (or
# an outgoing connection) before its own server binds it.
PORTS_PER_WORKER = 1000
FIRST_WORKER_PORT = 20000
_next_port: dict[str, int] = {}


def free_port() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # "gw0", "gw1", ...
    if not worker.startswith("gw"):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])
    first = FIRST_WORKER_PORT + int(worker[2:]) * PORTS_PER_WORKER
    for _ in range(PORTS_PER_WORKER):
        # Round the block, never straight back to a port a stopped server just let go of.
        port = _next_port.get(worker, first)
        _next_port[worker] = first + (port + 1 - first) % PORTS_PER_WORKER
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free port in {worker}'s block {first}-{first + PORTS_PER_WORKER - 1}")


def _postgres_bindir() -> Path:
    found = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4])
    )
    if not found:
        raise RuntimeError(
            "PostgreSQL is not installed (Debian package `postgresql`; `make backends`)"
        )
    return Path(found[-1]).parent


def _as_postgres(args: list[str]) -> list[str]:
    return ["runuser", "-u", POSTGRES_USER, "--", *args] if os.geteuid() == 0 else args


@dataclass
class PostgresServer:
    root: Path
    port: int = 0

    @property
    def admin_url(self) -> str:
        return f"postgresql+psycopg://{POSTGRES_USER}@127.0.0.1:{self.port}/postgres"

    def _pg_ctl(self, *args: str, check: bool = True) -> None:
        data = str(self.root / "data")
        command = [str(_postgres_bindir() / "pg_ctl"), "-D", data, *args]
        subprocess.run(_as_postgres(command), check=check, capture_output=True)

    def start(self) -> None:
        """Create the cluster on first use, then start it (again on the same port after
        `stop`)."""
        if not (self.root / "data").exists():
            if os.geteuid() == 0:
                shutil.chown(self.root, user=POSTGRES_USER)
            initdb = [str(_postgres_bindir() / "initdb"), "-D", str(self.root / "data")]
            initdb += ["-A", "trust", "-U", POSTGRES_USER, "--no-sync", "-E", "UTF8"]
            subprocess.run(_as_postgres(initdb), check=True, capture_output=True)
            self.port = free_port()
        # fsync off: a test server's data need not survive a power cut (fsync is most of the
        # time of a small transaction on a shared disk), but it must survive the crash of the
        # server process that the fault tests cause, so commits stay synchronous.
        options = (
            f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off "
            "-c full_page_writes=off -c max_connections=400"
        )
        log = str(self.root / "postgres.log")
        self._pg_ctl("-o", options, "-l", log, "-w", "-t", "60", "start")

    def stop(self, mode: str = "immediate") -> None:
        """Stop the server, dropping every connection (``immediate``: as if it crashed)."""
        self._pg_ctl("-m", mode, "-w", "stop", check=False)

    def new_database(self) -> str:
        """A fresh empty database; returns its SQLAlchemy URL."""
        import psycopg

        name = "tpms_" + uuid.uuid4().hex[:12]
        with psycopg.connect(
            f"host=127.0.0.1 port={self.port} user={POSTGRES_USER} dbname=postgres",
            autocommit=True,
        ) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql+psycopg://{POSTGRES_USER}@127.0.0.1:{self.port}/{name}"


@dataclass
class RedisServer:
    root: Path
    port: int = 0
    proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        binary = shutil.which("redis-server")
        if binary is None:
            raise RuntimeError("Redis is not installed (Debian package `redis-server`)")
        self.port = self.port or free_port()  # the same port again after `stop`
        args = [binary, "--port", str(self.port), "--bind", "127.0.0.1", "--save", ""]
        args += ["--appendonly", "no", "--dir", str(self.root)]
        with (self.root / "redis.log").open("ab") as log:  # the child keeps its own copy
            self.proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"redis-server did not come up; see {self.root / 'redis.log'}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@dataclass
class S3Server:
    """An S3-compatible endpoint over HTTP: moto's server mode (no MinIO server installs
    here; docker-compose.yml runs MinIO). Its objects live in its memory."""

    root: Path
    port: int = 0
    proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        self.port = self.port or free_port()
        args = [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(self.port)]
        with (self.root / "s3.log").open("ab") as log:
            self.proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(self.url + "/moto-api/", timeout=1):
                    return
            except OSError:
                if self.proc.poll() is not None:
                    break
                time.sleep(0.1)
        raise RuntimeError(f"moto's S3 server did not come up; see {self.root / 's3.log'}")

    def env(self) -> dict[str, str]:
        """A bucket of its own (the app creates it) and boto3's settings for this endpoint."""
        return {
            "TPMS_BLOB_URL": f"s3://tpms-{uuid.uuid4().hex[:12]}/blobs",
            "AWS_ENDPOINT_URL": self.url,
            "AWS_ACCESS_KEY_ID": "test",
            "AWS_SECRET_ACCESS_KEY": "test",
            "AWS_DEFAULT_REGION": "us-east-1",
        }

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class TcpGate:
    """A port that forwards to another until it is closed: an outage of the server behind it
    (refused connections, the open ones cut) that ends, with the server's state intact, when
    it is opened again on the same port."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = free_port()
        self._listener: socket.socket | None = None
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()

    def open(self) -> None:
        listener = socket.create_server(("127.0.0.1", self.port))
        self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def close(self) -> None:
        """Refuse new connections and cut the open ones."""
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()
        with self._lock:
            for sock in self._open:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()
            self._open.clear()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:  # closed
                return
            try:
                server = socket.create_connection(("127.0.0.1", self.target_port), timeout=5)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._open |= {client, server}
            for source, sink in ((client, server), (server, client)):
                threading.Thread(target=self._pipe, args=(source, sink), daemon=True).start()

    def _pipe(self, source: socket.socket, sink: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := source.recv(65536):
                sink.sendall(data)
        with contextlib.suppress(OSError):
            sink.shutdown(socket.SHUT_WR)


@dataclass
class Backends:
    """PostgreSQL, Redis and an S3 endpoint: the scaled-out deployment's backends."""

    postgres: PostgresServer
    redis: RedisServer
    s3: S3Server
    root: Path | None = None

    @classmethod
    def start(cls) -> Backends:
        root = Path(tempfile.mkdtemp(prefix="tpms-backends-"))
        root.chmod(0o755)  # mkdtemp's 0700 keeps the postgres user out
        (root / "pg").mkdir()
        (root / "redis").mkdir()
        (root / "s3").mkdir()
        backends = cls(
            PostgresServer(root / "pg"), RedisServer(root / "redis"), S3Server(root / "s3"), root
        )
        try:
            backends.postgres.start()
            backends.redis.start()
            backends.s3.start()
        except BaseException:
            backends.stop()
            raise
        return backends

    def new_database(self) -> str:
        return self.postgres.new_database()

    @staticmethod
    def new_queue_name() -> str:
        return "tpms-" + uuid.uuid4().hex[:12]

    def env(self) -> dict[str, str]:
        """Environment for a service of its own on these servers."""
        return {
            "TPMS_DATABASE_URL": self.new_database(),
            "TPMS_QUEUE_URL": self.redis.url,
            "TPMS_QUEUE_NAME": self.new_queue_name(),
            **self.s3.env(),
        }

    def stop(self) -> None:
        self.s3.stop()
        self.redis.stop()
        self.postgres.stop()
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
