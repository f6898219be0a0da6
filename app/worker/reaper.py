"""Queue again the drives whose worker died, or whose wake-up was lost.

Its own module, apart from `app.worker.tasks`: web processes reap too (`app.worker.upkeep`), and
they should not import the pipeline to do it.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timedelta

from app.core.config import Settings
from app.core.db import Database, utcnow
from app.drives import repository
from app.drives.models import DriveStatus

# A drive whose worker died this often is failed, not queued again: it is what kills them.
MAX_ATTEMPTS = 3


@dataclass(frozen=True)
class Requeued:
    """Drives queued again: those whose worker stopped mid-drive, and those queued so long
    that their wake-up was lost (a queue server that lost its data, say)."""

    stopped: list[int]
    lost: list[int]

    @property
    def total(self) -> int:
        return len(self.stopped) + len(self.lost)


def reap(db: Database, settings: Settings, enqueue) -> Requeued:
    """Queue again the drives whose worker died, or whose wake-up was lost; give up after
    `MAX_ATTEMPTS` deaths."""
    now = utcnow()
    stale = timedelta(seconds=settings.stale_after_s)
    stopped, lost = [], []
    with db.write_session() as session:
        for drive in repository.stale_jobs(
            session, processing_before=now - stale, queued_before=now - 5 * stale
        ):
            if drive.status == DriveStatus.processing:
                drive.claim_generation += 1  # the stalled worker, if it wakes, cannot write
                if drive.attempts >= MAX_ATTEMPTS:
                    drive.status = DriveStatus.failed
                    drive.error = (
                        f"gave up after {drive.attempts} attempts: the worker stopped "
                        "responding each time (out of memory or killed?)"
                    )
                    continue
                stopped.append(drive.id)
            else:
                lost.append(drive.id)
            drive.status = DriveStatus.queued
            drive.queued_at = now
    for drive_id in stopped + lost:
        enqueue(drive_id)
    return Requeued(stopped, lost)
