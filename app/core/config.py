"""One Settings object, read from the environment (``TPMS_*``); tests build their own."""

from __future__ import annotations

import contextlib
import os
from functools import cached_property
from pathlib import Path

from pydantic import field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service configuration.

    Attributes
    ----------
    data_dir : Path
        Where the SQLite database, the queue and the original uploads live (``TPMS_DATA_DIR``).
    database_url : str, optional
        Any SQLAlchemy URL (PostgreSQL when scaled out); default SQLite in `data_dir`.
    queue_url : str, optional
        ``redis://...`` for a Redis-backed queue shared by many machines; default an SQLite
        queue file in `data_dir` (one machine).
    blob_url : str, optional
        Where the original uploads live (`app.core.blobs`): unset, ``<data_dir>/blobs``;
        ``s3://bucket/prefix`` an S3-compatible object store shared by every machine (MinIO in
        docker-compose.yml), reached with boto3's own settings (``AWS_ENDPOINT_URL``,
        ``AWS_ACCESS_KEY_ID``, ...).
    queue_name : str
        The queue's name (its Redis keys): deployments sharing one Redis use different names.
    db_pool_size, db_max_overflow : int
        Connections each engine keeps open, and may open beyond that under load (PostgreSQL;
        a process has two engines, so up to ``2 * (size + overflow)`` connections).
    db_retry_s : float
        How long a worker keeps retrying a database that does not answer (a PostgreSQL restart)
        before it gives a claim, heartbeat or result write up.
    max_upload_mb : int
        Largest accepted upload, refused with 413 while it streams in.
    upload_stall_s, max_uploads_per_user : float, int
        An upload that sends no byte for `upload_stall_s` (60) is answered 408 and let go; a
        user may have `max_uploads_per_user` (8) uploads streaming into one web process at
        once, more are 429. Each holds a connection, a parse thread and three descriptors:
        1,000 stalled uploads made 1,019 threads.
    header_timeout_s : float
        A connection whose request line and headers are not all in within this many seconds
        (20) of its start, or of its previous response, is answered 408 and closed
        (`app.core.slowheaders`): a slow client holds no socket for long.
    chromium_path : str
        Headless Chromium, which prints a campaign's report as PDF (`/usr/bin/chromium`).
    max_events_per_wheel, max_drive_duration_s, max_decompressed_mb : int, float, int
        What one upload may hold: tooth events per wheel (6 M: about 3 h of mixed driving on a
        48-tooth ring), time spanned (12 h), and the size a Parquet or MDF file or a
        compressed CSV unpacks to (4096 MB). Checked while parsing, before anything large is
        allocated; refusals are 4xx naming the limit. A 1-hour 4-wheel drive's job adds
        ~340 MB to its address space (docs/reliability.md): raise `job_memory_mb` with the
        event limit.
    job_timeout_s, job_memory_mb : float, int
        Per job: the wall-clock time, and the address space the pipeline may add to the one its
        child process is forked with (an upper bound on the memory it uses), on one drive; a
        drive over either ends `failed`, once, saying which.
    abandoned_upload_after_s : float
        At start-up a web process deletes the temporary files of uploads (``uploads/incoming-*``)
        untouched for this long: a process killed mid-upload leaves them. Not zero: another
        web process may be receiving one right now.
    heartbeat_s, stale_after_s : float
        A worker refreshes its job's heartbeat every `heartbeat_s`; a job whose heartbeat is
        older than `stale_after_s` belongs to a dead worker and is queued again.
    workers : int
        Worker threads per worker process.
    web_processes : int
        Web server processes `serve` runs on its one port (uvicorn's workers, restarted when
        they die). One process's Python runs one thread at a time: under many concurrent
        readers, more processes use more cores. Each runs its own reaper; all end with serve.
    queue_poll_s : float
        How often an idle worker looks for a wake-up on the SQLite queue (huey polls it; a Redis
        queue is a blocking pop and delivers at once). Half of it, on average, is added to every
        upload's time to `done`; a poll is one indexed SQLite read.
    calibration_min_driving_s, calibration_min_speed_kmh : float
        A calibration drive needs this much driving with resonance estimates above this speed
        on every wheel (`app.pipeline.detection.CalibrationConfig`).
    bootstrap_token : str, optional
        Accepted as an admin's API token (``Authorization: Bearer ...``), for automation that
        must act before any user exists; at least 32 characters. Unset: no such token.
    session_ttl_s : float
        A browser login lasts this long (8 h: a working day), unless it logs out sooner.
    login_window_s, login_max_failures_per_account, login_max_failures_per_address
        After this many failed logins within the window for one account name, or from one
        address, further attempts (right passwords included) get 429 until the oldest
        failure leaves the window. Counted from the audit trail, so across web processes.
    rate_limit_per_s, rate_limit_burst : float, int
        Requests one credential (token or session) may make: this many per second on
        average, bursts of up to `rate_limit_burst`; beyond that 429 with `Retry-After`.
        Counted in each web process (a deployment of N processes allows up to N times it).
    cors_origins : str
        Comma-separated origins whose pages may call the API with a token (CORS); empty: none,
        the default. Cookies are never sent cross-origin.
    forwarded_allow_ips : str
        Proxies whose ``X-Forwarded-For``/``-Proto`` are believed (uvicorn's setting): the
        client address in the audit trail and login limits, and HTTPS for the cookie's
        ``Secure``. Set it to the proxy's address behind nginx.
    """

    model_config = SettingsConfigDict(env_prefix="TPMS_", extra="ignore")

    data_dir: Path = Path("./data")
    database_url: str | None = None
    queue_url: str | None = None
    blob_url: str | None = None
    queue_name: str = "tpms"
    db_pool_size: int = 5
    db_max_overflow: int = 10
    db_retry_s: float = 60.0
    max_upload_mb: int = 2048
    upload_stall_s: float = 60.0
    header_timeout_s: float = 20.0
    max_uploads_per_user: int = 8
    max_events_per_wheel: int = 6_000_000
    max_drive_duration_s: float = 12 * 3600.0
    max_decompressed_mb: int = 4096
    job_timeout_s: float = 900.0
    job_memory_mb: int = 2048
    abandoned_upload_after_s: float = 600.0
    heartbeat_s: float = 2.0
    stale_after_s: float = 30.0
    workers: int = 1
    web_processes: int = 1
    queue_poll_s: float = 0.1
    calibration_min_driving_s: float = 120.0
    calibration_min_speed_kmh: float = 30.0
    bootstrap_token: str | None = None
    session_ttl_s: float = 8 * 3600.0
    login_window_s: float = 900.0
    login_max_failures_per_account: int = 5
    login_max_failures_per_address: int = 20
    rate_limit_per_s: float = 20.0
    rate_limit_burst: int = 200
    cors_origins: str = ""
    forwarded_allow_ips: str = "127.0.0.1"
    chromium_path: str = "/usr/bin/chromium"

    @field_validator(
        "max_upload_mb",
        "upload_stall_s",
        "header_timeout_s",
        "max_uploads_per_user",
        "calibration_min_driving_s",
        "calibration_min_speed_kmh",
        "db_pool_size",
        "db_retry_s",
        "max_events_per_wheel",
        "max_drive_duration_s",
        "max_decompressed_mb",
        "job_timeout_s",
        "job_memory_mb",
        "queue_poll_s",
        "web_processes",
        "session_ttl_s",
        "login_window_s",
        "login_max_failures_per_account",
        "login_max_failures_per_address",
        "rate_limit_per_s",
        "rate_limit_burst",
    )
    @classmethod
    def _positive(cls, value: float) -> float:
        if value <= 0:
            raise ValueError("must be positive")
        return value

    @field_validator("db_max_overflow")
    @classmethod
    def _not_negative(cls, value: int) -> int:
        if value < 0:
            raise ValueError("must not be negative")
        return value

    @field_validator("queue_name")
    @classmethod
    def _queue_name(cls, value: str) -> str:
        if not value or len(value) > 100 or not all(c.isalnum() or c in "-_." for c in value):
            raise ValueError("must be 1-100 letters, digits, '-', '_' or '.'")
        return value

    @field_validator("blob_url")
    @classmethod
    def _blob_url(cls, value: str | None) -> str | None:
        if value is None or not value.strip():
            return None
        if not value.startswith("s3://") or len(value) <= len("s3://") or value[5] == "/":
            raise ValueError("must be s3://bucket[/prefix] (unset: the data directory)")
        return value

    @field_validator("bootstrap_token")
    @classmethod
    def _long_token(cls, value: str | None) -> str | None:
        if value is None or not value.strip():
            return None  # an empty variable (a compose file's default) is no token
        if len(value.strip()) < 32:
            raise ValueError("must be at least 32 characters (e.g. `openssl rand -hex 32`)")
        return value.strip()

    @model_validator(mode="after")
    def _heartbeat_below_stale(self) -> Settings:
        if self.heartbeat_s <= 0 or self.stale_after_s <= 2 * self.heartbeat_s:
            raise ValueError("stale_after_s must exceed twice heartbeat_s (and both be > 0)")
        return self

    @cached_property
    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / SQLITE_FILE).resolve()}"

    @property
    def cors_origin_list(self) -> list[str]:
        return [o.strip() for o in self.cors_origins.split(",") if o.strip()]

    @property
    def uploads_dir(self) -> Path:
        return self.data_dir / "uploads"

    @property
    def max_upload_bytes(self) -> int:
        return self.max_upload_mb * 1024 * 1024

    def prepare_dirs(self) -> None:
        """The data directory and its uploads directory, private to the service's user (0700),
        and the SQLite file with its journal files 0600: they hold password hashes and the
        audit trail, and the blobs the drives. An older directory is tightened the same way."""
        for directory in (self.data_dir, self.uploads_dir):
            directory.mkdir(mode=0o700, parents=True, exist_ok=True)
            _private(directory)
        if not self.database_url:
            database = self.data_dir / SQLITE_FILE
            if not database.exists():
                # Created empty with its mode (SQLite takes an empty file as a new database,
                # and gives its -wal and -shm files the database's mode).
                os.close(os.open(database, os.O_CREAT | os.O_WRONLY, 0o600))
            for path in (
                database,
                *(database.with_name(database.name + suffix) for suffix in JOURNALS),
            ):
                if path.exists():
                    _private(path)


SQLITE_FILE = "tpms.sqlite3"
JOURNALS = ("-wal", "-shm", "-journal")


def _private(path: Path) -> None:
    """Take away the group's and others' permissions (a no-op when they have none, or the
    path is not ours to change)."""
    mode = path.stat().st_mode & 0o777
    if mode & 0o077:
        with contextlib.suppress(OSError):  # not ours, or a read-only mount: left as it is
            path.chmod(mode & 0o700)
