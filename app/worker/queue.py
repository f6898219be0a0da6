"""The task queue (huey): SQLite storage on one machine, Redis when scaled out.

huey's SQLite and Redis storages delete a task when a worker dequeues it, so a worker killed
mid-task loses it. The queue is therefore only a wake-up call: the job's state lives in the app
database (`Drive.status`, `heartbeat_at`, `attempts`), and `app.worker.tasks.reap` queues again
whatever a dead worker held. Tasks take a drive id and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable

from huey import Huey, RedisHuey, SqliteHuey

from app.core.config import Settings

TASK_NAME = "process_drive"


def make_huey(settings: Settings) -> Huey:
    if settings.queue_url and settings.queue_url.startswith(("redis://", "rediss://")):
        return RedisHuey("tpms", url=settings.queue_url, results=False)
    if settings.queue_url:
        raise ValueError(f"TPMS_QUEUE_URL must be a redis:// URL, got {settings.queue_url!r}")
    settings.prepare_dirs()
    return SqliteHuey("tpms", filename=str(settings.data_dir / "queue.sqlite3"), results=False)


class JobQueue:
    """Enqueue side (web) and, given a handler, the consumer side (worker) of one huey queue."""

    def __init__(self, settings: Settings, handler: Callable[[int], None] | None = None) -> None:
        self.huey = make_huey(settings)

        def process_drive(drive_id: int) -> None:
            if handler is None:  # the web process never runs tasks
                raise RuntimeError("this process has no worker")
            handler(drive_id)

        self._task = self.huey.task(name=TASK_NAME)(process_drive)

    def enqueue(self, drive_id: int) -> None:
        self._task(drive_id)
