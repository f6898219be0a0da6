"""The chores every web and worker process does beside its main work, in one thread.

* Reap: queue again the drives whose worker died (`reaper.reap`). It runs in web processes too,
  so drives are recovered even while no worker runs or every worker has crashed; reaps in many
  processes are safe because each row is taken under a lock (`repository.stale_jobs`).
* Send the wake-ups the queue refused (`JobQueue.send_owed`).
* Keep bulk reprocess runs going (`fanout.advance_runs`): a run asked for while no worker ran,
  or left behind by a restart, goes on from its rows.
* Workers only: refresh this process's `WorkerBeat`, which `/healthz` reports.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from datetime import timedelta

from app.core.config import Settings
from app.core.db import Database, utcnow
from app.worker import repository
from app.worker.fanout import advance_runs
from app.worker.queue import JobQueue
from app.worker.reaper import reap

log = logging.getLogger(__name__)
FORGET_WORKERS_AFTER = timedelta(days=1)


class Upkeep:
    def __init__(
        self, db: Database, settings: Settings, queue: JobQueue, *, worker_threads: int = 0
    ) -> None:
        """`worker_threads` > 0: this process is a worker and reports its heartbeat."""
        self.db, self.settings, self.queue = db, settings, queue
        self.worker_threads = worker_threads
        self.name = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="upkeep", daemon=True)
        self._next_reap = 0.0
        self._failing: set[str] = set()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)

    def run_once(self) -> None:
        """One pass of every chore that is due; each failure is logged, none stops the rest."""
        if self.worker_threads:
            self._chore("worker heartbeat", self._beat)
        self._chore("queue", self._send_owed)
        if time.monotonic() >= self._next_reap:
            # At start (a restart after a crash finds its own stale jobs) and then periodically.
            self._next_reap = time.monotonic() + self.settings.stale_after_s / 3
            self._chore("reaper", self._reap)
            self._chore("reprocessing", self._advance_runs)

    def _run(self) -> None:
        while True:
            self.run_once()
            if self._stop.wait(self.settings.heartbeat_s):
                return

    def _chore(self, what: str, chore) -> None:
        try:
            chore()
        except Exception as exc:  # a database or queue outage must not end the thread
            if what not in self._failing:  # the whole story once, not every pass of an outage
                log.exception("%s pass failed; retrying every pass", what)
            else:
                log.debug("%s pass failed again: %s", what, exc)
            self._failing.add(what)
        else:
            if what in self._failing:
                log.info("%s pass works again", what)
            self._failing.discard(what)

    def _reap(self) -> None:
        requeued = reap(self.db, self.settings, self.queue.enqueue)
        if requeued.stopped:
            log.warning("queued %d drive(s) again whose worker had stopped", len(requeued.stopped))
        if requeued.lost:
            waited_s = 5 * self.settings.stale_after_s
            log.warning(
                "queued %d drive(s) again that waited over %g s with no worker taking them "
                "(their wake-up was lost: did the queue's server lose its data?)",
                len(requeued.lost),
                waited_s,
            )

    def _advance_runs(self) -> None:
        if sent := advance_runs(self.db, self.settings, self.queue.enqueue):
            log.info("reprocessing: queued %d more drive(s)", sent)

    def _send_owed(self) -> None:
        if self.queue.owed and (sent := self.queue.send_owed()):
            log.info("queue reachable again: sent %d delayed wake-up(s)", sent)

    def _beat(self) -> None:
        now = utcnow()
        with self.db.write_session() as session:
            repository.beat(
                session,
                name=self.name,
                threads=self.worker_threads,
                now=now,
                forget_before=now - FORGET_WORKERS_AFTER,
            )

    def forget(self) -> None:
        """A worker stopping cleanly removes its row: /healthz then counts only live ones."""
        if self.worker_threads:
            self._chore("worker heartbeat", self._delete_beat)

    def _delete_beat(self) -> None:
        with self.db.write_session() as session:
            repository.forget(session, name=self.name)
