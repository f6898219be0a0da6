"""Queue again the drives whose worker died, or whose wake-up was lost.

Its own module, apart from `app.worker.tasks`: web processes reap too (`app.worker.upkeep`), and
they should not import the pipeline to do it.
"""

from __future__ import annotations

from datetime import timedelta

from app.core.config import Settings
from app.core.db import Database, utcnow
from app.drives import repository
from app.drives.models import DriveStatus

# A drive whose worker died this often is failed, not queued again: it is what kills them.
MAX_ATTEMPTS = 3


def reap(db: Database, settings: Settings, enqueue) -> int:
    """Queue again the drives whose worker died, or whose wake-up was lost; give up after
    `MAX_ATTEMPTS` deaths. Returns how many drives were queued again."""
    now = utcnow()
    stale = timedelta(seconds=settings.stale_after_s)
    requeue = []
    with db.write_session() as session:
        for drive in repository.stale_jobs(
            session, processing_before=now - stale, queued_before=now - 5 * stale
        ):
            if drive.status == DriveStatus.processing:
                drive.claim_generation += 1  # the stalled worker, if it wakes, cannot write
            if drive.status == DriveStatus.processing and drive.attempts >= MAX_ATTEMPTS:
                drive.status = DriveStatus.failed
                drive.error = (
                    f"gave up after {drive.attempts} attempts: the worker stopped "
                    "responding each time (out of memory or killed?)"
                )
                continue
            drive.status = DriveStatus.queued
            drive.queued_at = now
            requeue.append(drive.id)
    for drive_id in requeue:
        enqueue(drive_id)
    return len(requeue)
