"""The task queue (huey): SQLite storage on one machine, Redis when scaled out.

huey's SQLite and Redis storages delete a task when a worker dequeues it, so a worker killed
mid-task loses it. The queue is therefore only a wake-up call: the job's state lives in the app
database (`Drive.status`, `heartbeat_at`, `claim_generation`), and `app.worker.reaper.reap`
queues again whatever a dead worker held. Tasks take a drive id and nothing else.

A wake-up the queue refuses (Redis down) is kept in memory and sent again by the process's
upkeep (`app.worker.upkeep`); if the process dies first, the reaper finds the drive still
queued. Either way the upload that caused it has been committed and is answered 202.

A second task takes a vehicle id: re-judge it (`app.judgements.service.rejudge`). Its state is
the stored judgement itself, so a lost one costs nothing but time: the next status view that
finds the judgement behind sends another.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from huey import Huey, RedisHuey, SqliteHuey

from app.core.config import Settings

TASK_NAME = "process_drive"
REJUDGE_TASK_NAME = "rejudge_vehicle"
# A vehicle's re-judging wake-up is sent at most this often by one process: every status view
# of a vehicle being re-judged asks for it.
REJUDGE_EVERY_S = 5.0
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

    def __init__(
        self,
        settings: Settings,
        handler: Callable[[int], None] | None = None,
        rejudge_handler: Callable[[int], None] | None = None,
    ) -> None:
        self.huey = make_huey(settings)
        self._owed: set[int] = set()
        self._lock = threading.Lock()
        self._rejudge_sent: dict[int, float] = {}

        def process_drive(drive_id: int) -> None:
            if handler is None:  # the web process never runs tasks
                raise RuntimeError("this process has no worker")
            handler(drive_id)

        def rejudge_vehicle(vehicle_id: int) -> None:
            if rejudge_handler is None:
                raise RuntimeError("this process has no worker")
            rejudge_handler(vehicle_id)

        self._task = self.huey.task(name=TASK_NAME)(process_drive)
        self._rejudge_task = self.huey.task(name=REJUDGE_TASK_NAME)(rejudge_vehicle)

    def remind_rejudge(self, vehicle_id: int) -> bool:
        """`rejudge`, unless this process sent one for the vehicle in the last
        `REJUDGE_EVERY_S`: every view of a vehicle whose judgement is behind asks for it."""
        now = time.monotonic()
        with self._lock:
            if now - self._rejudge_sent.get(vehicle_id, -REJUDGE_EVERY_S) < REJUDGE_EVERY_S:
                return False
            if len(self._rejudge_sent) > 10_000:  # forget the old ones, not the fleet
                self._rejudge_sent = {
                    v: t for v, t in self._rejudge_sent.items() if now - t < REJUDGE_EVERY_S
                }
        return self.rejudge(vehicle_id)

    def rejudge(self, vehicle_id: int) -> bool:
        """Ask a worker to bring the vehicle's stored judgement up to date (after a change
        to its drives or calibration); False when the queue refuses it."""
        with self._lock:
            self._rejudge_sent[vehicle_id] = time.monotonic()
        try:
            self._rejudge_task(vehicle_id)
        except Exception as exc:  # as enqueue: the next status view asks again
            log.warning(
                "queue unreachable, vehicle %s will be re-judged later: %s", vehicle_id, exc
            )
            return False
        return True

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
