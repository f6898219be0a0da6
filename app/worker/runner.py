"""A worker process: migrate, start the reaper, consume the queue until told to stop."""

from __future__ import annotations

import logging
import threading

from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.worker.queue import JobQueue
from app.worker.supervisor import exit_with_parent
from app.worker.tasks import process_drive, reap

log = logging.getLogger(__name__)


def run_worker(settings: Settings, *, parent_pid: int | None = None) -> None:
    """`parent_pid`: the `serve` process that embeds this worker; the worker exits with it."""
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    queue = JobQueue(
        settings,
        handler=lambda drive_id: log.info(
            "drive %s: %s", drive_id, process_drive(db, settings, drive_id)
        ),
    )
    stop = threading.Event()

    def reaper() -> None:
        # At start (a restart after a crash finds its own stale jobs) and then periodically.
        while True:
            try:
                n = reap(db, settings, queue.enqueue)
                if n:
                    log.warning("queued %d drive(s) again whose worker had stopped", n)
            except Exception:  # a locked or unreachable database must not kill the reaper
                log.exception("reaper pass failed")
            if stop.wait(settings.stale_after_s / 3):
                return

    thread = threading.Thread(target=reaper, name="reaper", daemon=True)
    thread.start()
    # huey backs its polling off to 10 s when idle; an upload should not wait that long.
    consumer = queue.huey.create_consumer(
        workers=settings.workers, worker_type="thread", periodic=False, max_delay=0.5
    )
    try:
        consumer.run()
    finally:
        stop.set()
        db.dispose()
