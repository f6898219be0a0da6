"""Reprocessing at fleet scale: one vehicle's drives, every drive, or those of an older pipeline.

A run is its selection (items, in the database) and a window. It queues a few of its drives at
a time, as a single reprocess would; whichever worker process on whichever machine wakes up
takes them through the drive's own claim, so everything a drive's job already guarantees
(one holder, heartbeats, the reaper, hand-back on stop, the memory and time limits) holds for
a run unchanged. Each finished drive tops the window up (`dispatch`, from the worker and from
every process's upkeep), so the run resumes by itself after any restart: its state is only
rows.

Why a window and not every drive queued at once: a queued drive shows no results until it is
done again. A fleet run of 10,000 drives queued at once would blank every page for hours and
put every new upload behind it; with a window, at most a few drives per worker are between two
processings, and a new upload waits for at most one window.

A vehicle's judgement is folded again after its last drive of a run, not after each (every
reprocessed drive invalidates the chain from its place on: judging after each would cost the
square of the history).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime

from app.audit import service as audit
from app.auth.roles import Actor, Role
from app.core.db import Database, utcnow
from app.core.errors import BadInputError, ConflictError, ForbiddenError, found
from app.drives import repository as drives
from app.reprocessing import repository
from app.reprocessing.models import ItemState, ReprocessRun, RunScope
from app.vehicles import repository as vehicles

Enqueue = Callable[[int], object]
# Drives in flight per live worker thread: one being processed and one waiting, so no thread
# idles between two drives while the next is sent.
PER_THREAD = 2
# Before any worker has beaten (a run asked for while none runs): what is sent at once.
MIN_WINDOW = 2
VERSION_PATTERN = r"^\d+(\.\d+){0,3}$"
_VERSION = re.compile(VERSION_PATTERN)


def window_for(live_threads: int) -> int:
    """How many of a run's drives may be in flight with this many live worker threads."""
    return max(MIN_WINDOW, PER_THREAD * live_threads)


def parse_version(text: str) -> tuple[int, ...]:
    """A pipeline version ("1.1.1") as numbers, for ordering; BadInputError naming it."""
    if not _VERSION.match(text):
        raise BadInputError(
            f"older_than must be a pipeline version like 1.2.0 (digits and dots), got {text!r}"
        )
    return tuple(int(part) for part in text.split("."))


def _older(version: str | None, limit: tuple[int, ...]) -> bool:
    if version is None or not _VERSION.match(version):
        return True  # never processed to the end, or by a version of another form
    return parse_version(version) < limit


@dataclass(frozen=True)
class RunProgress:
    """A run and how far it got: its items per state, and an estimate of the time left from
    its pace so far (None until a drive has finished, and once it has ended)."""

    id: int
    scope: str
    vehicle_id: int | None
    older_than: str | None
    requested_by: str
    created_at: datetime
    cancelled_at: datetime | None
    finished_at: datetime | None
    total: int
    pending: int
    in_flight: int
    done: int
    failed: int
    cancelled: int

    @property
    def state(self) -> str:
        """running, cancelling (cancelled, its sent drives not finished yet), cancelled, done."""
        if self.finished_at is None:
            return "cancelling" if self.cancelled_at else "running"
        return "cancelled" if self.cancelled_at else "done"

    @property
    def finished(self) -> int:
        return self.done + self.failed

    @property
    def remaining_s(self) -> float | None:
        if self.finished_at is not None or self.finished == 0:
            return None
        elapsed_s = (utcnow() - self.created_at).total_seconds()
        return round(elapsed_s / self.finished * (self.pending + self.in_flight), 1)

    @classmethod
    def of(cls, run: ReprocessRun, counts: dict[str, int]) -> RunProgress:
        return cls(
            id=run.id,
            scope=run.scope,
            vehicle_id=run.vehicle_id,
            older_than=run.older_than,
            requested_by=run.requested_by,
            created_at=run.created_at,
            cancelled_at=run.cancelled_at,
            finished_at=run.finished_at,
            total=run.total,
            pending=counts.get(ItemState.pending, 0),
            in_flight=counts.get(ItemState.sent, 0),
            done=counts.get(ItemState.done, 0),
            failed=counts.get(ItemState.failed, 0),
            cancelled=counts.get(ItemState.cancelled, 0),
        )


def start(
    *,
    db: Database,
    actor: Actor,
    enqueue: Enqueue,
    scope: RunScope,
    vehicle_id: int | None = None,
    older_than: str | None = None,
    window: int = MIN_WINDOW,
) -> RunProgress:
    """Select the drives, store the run, and send its first `window` drives. Drives another
    active run has still to reprocess are left to it; ConflictError when that is all of them."""
    if (scope == RunScope.vehicle) != (vehicle_id is not None):
        raise BadInputError("vehicle_id is given exactly when the scope is one vehicle")
    if (scope == RunScope.older_than) != (older_than is not None):
        raise BadInputError("older_than is given exactly when the scope is older_than")
    limit = parse_version(older_than) if older_than is not None else None
    with db.write_session() as session:
        if vehicle_id is not None:
            found(vehicles.get(session, vehicle_id), "vehicle", vehicle_id)
        selected = repository.candidates(session, vehicle_id)
        if limit is not None:
            selected = [c for c in selected if _older(c.pipeline_version, limit)]
        taken = repository.covered(session, [c.drive_id for c in selected])
        chosen = [c for c in selected if c.drive_id not in taken]
        if not chosen:
            if taken:
                raise ConflictError(
                    f"nothing to reprocess: the {len(taken)} matching drive(s) are in an active "
                    "run already (GET /api/reprocess?active=true)"
                )
            raise ConflictError(
                "nothing to reprocess: no finished drive matches (queued and processing drives "
                "are on their way already)"
            )
        run = repository.add_run(
            session,
            ReprocessRun(
                scope=scope,
                vehicle_id=vehicle_id,
                older_than=older_than,
                requested_by=actor.name[:200],
                total=len(chosen),
            ),
            chosen,
        )
        audit.record(
            session,
            actor,
            "reprocess.start",
            object_type="reprocess_run",
            object_id=run.id,
            vehicle_id=vehicle_id,
            details={
                "scope": str(scope),
                "older_than": older_than,
                "drives": len(chosen),
                "left_to_other_runs": len(taken),
            },
        )
        run_id = run.id
    dispatch(db, enqueue, window=window)
    return progress(db=db, run_id=run_id)


def any_active(db: Database) -> bool:
    """Whether a run is going (a read: most calls of `dispatch` find none)."""
    with db.read_session() as session:
        return repository.any_active(session)


def dispatch(db: Database, enqueue: Enqueue, *, window: int) -> int:
    """Take the active runs' finished drives' outcomes, end the runs with nothing left, and
    queue pending drives until `window` are in flight; how many were queued. Safe in many
    processes at once: the active runs are locked while it decides."""
    now = utcnow()
    with db.write_session() as session:
        runs = repository.lock_active(session)
        if not runs:
            return 0
        run_ids = [r.id for r in runs]
        repository.reconcile(session, run_ids)
        room = window - repository.count_sent(session, run_ids)
        items = repository.next_pending(session, run_ids, room) if room > 0 else []
        for item in items:
            item.state = ItemState.sent
            item.sent_at = now
        # A drive queued or processing meanwhile (a single reprocess, the reaper) is on its
        # way already; its item finishes with it.
        queued = drives.queue_again(session, [i.drive_id for i in items], now=now)
        session.flush()
        counts = repository.counts(session, run_ids)
        for run in runs:
            left = counts[run.id].get(ItemState.pending, 0) + counts[run.id].get(ItemState.sent, 0)
            if left == 0:
                run.finished_at = now
    for drive_id in queued:  # after the commit; a lost one is re-sent by the reaper
        enqueue(drive_id)
    return len(queued)


def cancel(
    *, db: Database, actor: Actor, run_id: int, rejudge: Enqueue | None = None
) -> RunProgress:
    """Send no more of the run's drives; those in flight finish (a queued drive must be
    processed again to show results). ConflictError once the run has ended."""
    with db.write_session() as session:
        run = found(repository.get(session, run_id), "reprocess run", run_id)
        if run.scope != RunScope.vehicle and not actor.role.covers(Role.admin):
            raise ForbiddenError(f"cancelling a fleet-wide run needs the {Role.admin} role")
        if run.finished_at is not None:
            raise ConflictError(f"reprocess run {run_id} has ended already ({run.finished_at}Z)")
        if run.cancelled_at is None:
            run.cancelled_at = utcnow()
        touched = repository.cancel_pending(session, run_id)
        audit.record(
            session,
            actor,
            "reprocess.cancel",
            object_type="reprocess_run",
            object_id=run_id,
            vehicle_id=run.vehicle_id,
            details={"vehicles": len(touched)},
        )
    # A vehicle whose last sent drive finished before the cancel was not judged again (more
    # of its drives were to come): have it judged now.
    if rejudge is not None:
        for vehicle_id in touched:
            rejudge(vehicle_id)
    dispatch(db, lambda _id: None, window=0)  # ends the run if nothing is in flight
    return progress(db=db, run_id=run_id)


def progress(*, db: Database, run_id: int) -> RunProgress:
    with db.read_session() as session:
        run = found(repository.get(session, run_id), "reprocess run", run_id)
        return RunProgress.of(run, repository.counts(session, [run_id])[run_id])


def runs(
    *, db: Database, active: bool | None, vehicle_id: int | None, limit: int, offset: int
) -> tuple[list[RunProgress], int]:
    """Runs (those with drives of `vehicle_id`, if given), newest first, with their progress;
    and how many there are."""
    with db.read_session() as session:
        page, total = repository.list_runs(
            session, active=active, vehicle_id=vehicle_id, limit=limit, offset=offset
        )
        counts = repository.counts(session, [r.id for r in page])
        return [RunProgress.of(r, counts[r.id]) for r in page], total


def judging_deferred(db: Database, drive_id: int) -> bool:
    """Whether judging the drive's vehicle waits for more of its drives an active run is
    reprocessing (`app.worker.tasks`): the last of them judges it once."""
    with db.read_session() as session:
        return repository.vehicle_has_more(session, drive_id)
