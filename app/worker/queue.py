"""The task queue (huey): SQLite storage on one machine, Redis when scaled out.

huey's SQLite and Redis storages delete a task when a worker dequeues it, so a worker killed
mid-task loses it. The queue is therefore only a wake-up call: the job's state lives in the app
database (`Drive.status`, `heartbeat_at`, `claim_generation`), and `app.worker.reaper.reap`
queues again whatever a dead worker held. Tasks take a drive id and nothing else.

A wake-up the queue refuses (Redis down) is kept in memory and sent again by the process's
upkeep (`app.worker.upkeep`); if the process dies first, the reaper finds the drive still
queued. Either way the upload that caused it has been committed and is answered 202.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from huey import Huey, RedisHuey, SqliteHuey

from app.core.config import Settings

TASK_NAME = "process_drive"
log = logging.getLogger(__name__)


def make_huey(settings: Settings) -> Huey:
    if settings.queue_url and settings.queue_url.startswith(("redis://", "rediss://")):
        # Timeouts: without them an unreachable Redis hangs an upload's enqueue forever. The
        # read timeout outlasts huey's 1-s blocking pop.
        import redis  # the `redis` extra; only a Redis deployment needs it

        pool = redis.ConnectionPool.from_url(
            settings.queue_url, socket_connect_timeout=3, socket_timeout=10
        )
        return RedisHuey(settings.queue_name, connection_pool=pool, results=False)
    if settings.queue_url:
        raise ValueError(f"TPMS_QUEUE_URL must be a redis:// URL, got {settings.queue_url!r}")
    settings.prepare_dirs()
    filename = str(settings.data_dir / "queue.sqlite3")
    return SqliteHuey(settings.queue_name, filename=filename, results=False)


class JobQueue:
    """Enqueue side (web) and, given a handler, the consumer side (worker) of one huey queue."""

    def __init__(self, settings: Settings, handler: Callable[[int], None] | None = None) -> None:
        self.huey = make_huey(settings)
        self._owed: set[int] = set()
        self._lock = threading.Lock()

        def process_drive(drive_id: int) -> None:
            if handler is None:  # the web process never runs tasks
                raise RuntimeError("this process has no worker")
            handler(drive_id)

        self._task = self.huey.task(name=TASK_NAME)(process_drive)

    def enqueue(self, drive_id: int) -> bool:
        """Send a wake-up; False (and kept for `send_owed`) when the queue refuses it."""
        try:
            self._task(drive_id)
        except Exception as exc:  # redis.ConnectionError, TimeoutError, sqlite3 errors...
            log.warning("queue unreachable, drive %s will be woken later: %s", drive_id, exc)
            with self._lock:
                self._owed.add(drive_id)
            return False
        return True

    @property
    def owed(self) -> frozenset[int]:
        with self._lock:
            return frozenset(self._owed)

    def send_owed(self) -> int:
        """Send again the wake-ups the queue refused; returns how many went through."""
        with self._lock:
            owed, self._owed = self._owed, set()
        return sum(self.enqueue(drive_id) for drive_id in sorted(owed))

    def ping(self) -> int:
        """Tasks waiting in the queue; raises when the queue cannot be reached."""
        return int(self.huey.pending_count())
