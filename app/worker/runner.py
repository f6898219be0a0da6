"""A worker process: migrate, start its upkeep (reaper, heartbeat), consume the queue until told
to stop."""

from __future__ import annotations

import logging
import threading

from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from app.core.logs import drive_context
from app.core.memory import limit_malloc_arenas
from app.drives import layout
from app.worker import isolation
from app.worker.fanout import advance_runs
from app.worker.queue import JobQueue
from app.worker.supervisor import exit_with_parent
from app.worker.tasks import compact_drive_original, hand_back, process_drive, rejudge_vehicle
from app.worker.upkeep import Upkeep

log = logging.getLogger(__name__)


def _migrate_layout(settings: Settings) -> None:
    db = Database.from_settings(settings)
    try:
        layout.upgrade(db, settings)
    except Exception:  # the next start tries again; nothing is lost meanwhile
        log.exception("moving data into the blob store failed")
    finally:
        db.dispose()


def run_worker(settings: Settings, *, parent_pid: int | None = None) -> None:
    """`parent_pid`: the `serve` process that embeds this worker; the worker exits with it."""
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    limit_malloc_arenas()  # before the consumer's threads; the job processes inherit it
    # First: the job server is a fork of this process while it has one thread and no database
    # connection (app.worker.isolation).
    isolation.prepare(settings.job_memory_mb)
    migrate.upgrade(settings)
    # A data directory of the layout before the blob store is moved forward in the background:
    # its originals are read where they are meanwhile.
    threading.Thread(
        target=_migrate_layout, args=(settings,), name="blob-layout", daemon=True
    ).start()
    db = Database.from_settings(settings)

    def handle(drive_id: int) -> None:
        with drive_context(drive_id):
            result = process_drive(db, settings, drive_id)
            log.info("%s", result)
            if result == "done":  # off the upload's path and after the drive's own line
                compact_drive_original(db, settings, drive_id)
        try:  # the drive may be a reprocess run's: send the run's next one
            advance_runs(db, settings, queue.enqueue)
        except Exception:  # the upkeep tries again; this drive's job is done
            log.exception("reprocessing: could not send the next drives")

    def handle_rejudge(vehicle_id: int) -> None:
        judged = rejudge_vehicle(db, settings, vehicle_id)
        if judged:
            log.info("vehicle %s: %d drive(s) judged", vehicle_id, judged)

    queue = JobQueue(settings, handler=handle, rejudge_handler=handle_rejudge)
    upkeep = Upkeep(db, settings, queue, worker_threads=settings.workers)
    upkeep.start()
    # huey backs its polling off to 10 s when idle; an upload should not wait that long.
    consumer = queue.huey.create_consumer(
        workers=settings.workers,
        worker_type="thread",
        periodic=False,
        initial_delay=min(0.1, settings.queue_poll_s),
        max_delay=settings.queue_poll_s,
    )
    try:
        consumer.run()
    finally:
        # SIGTERM/SIGINT end consumer.run() without waiting for the running jobs: their
        # drives are queued again for another worker, now rather than after stale_after_s.
        if handed := hand_back(db, queue.enqueue):
            log.warning("stopping: handed %d drive(s) back to the queue", handed)
        upkeep.stop()
        upkeep.forget()
        db.dispose()
