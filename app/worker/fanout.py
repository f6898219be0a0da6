"""Keep bulk reprocess runs going (`app.reprocessing.service`): after each drive a worker
finishes, and in every process's upkeep, which is how a run resumes after a restart."""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import timedelta

from app.core.config import Settings
from app.core.db import Database, utcnow
from app.reprocessing import service as reprocessing
from app.worker import repository

log = logging.getLogger(__name__)


def advance_runs(db: Database, settings: Settings, enqueue: Callable[[int], object]) -> int:
    """Top every active run's window up to what the live workers can take; how many drives
    were queued. Nothing is written while no run is active."""
    if not reprocessing.any_active(db):
        return 0
    with db.read_session() as session:
        live_after = utcnow() - timedelta(seconds=settings.stale_after_s)
        threads = repository.live_threads(session, live_after=live_after)
    return reprocessing.dispatch(db, enqueue, window=reprocessing.window_for(threads))
