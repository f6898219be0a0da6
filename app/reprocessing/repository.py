"""Every query on the reprocessing tables, and the drive updates a run makes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy import ColumnElement, exists, func, insert, select, update
from sqlalchemy.orm import Session

from app.core.db import rows_changed
from app.drives.models import Drive, DriveStatus
from app.reprocessing.models import ItemState, ReprocessItem, ReprocessRun

# A drive that is queued or processing is on its way already: a run neither selects it nor
# queues it again.
FINISHED = (DriveStatus.done, DriveStatus.failed)
UNFINISHED_ITEM = (ItemState.pending, ItemState.sent)


@dataclass(frozen=True)
class Candidate:
    """A drive a run may select."""

    drive_id: int
    vehicle_id: int
    pipeline_version: str | None


def candidates(session: Session, vehicle_id: int | None) -> list[Candidate]:
    """The finished drives (of one vehicle, or all), vehicle by vehicle in drive order."""
    query = select(Drive.id, Drive.vehicle_id, Drive.pipeline_version).where(
        Drive.status.in_(FINISHED)
    )
    if vehicle_id is not None:
        query = query.where(Drive.vehicle_id == vehicle_id)
    # Drive order as the judgement's (undated drives by upload, after the dated ones).
    query = query.order_by(Drive.vehicle_id, Drive.started_at.is_(None), Drive.started_at, Drive.id)
    return [Candidate(*row) for row in session.execute(query)]


def covered(session: Session, drive_ids: Sequence[int]) -> set[int]:
    """Those of the drives an active run has still to reprocess."""
    if not drive_ids:
        return set()
    query = (
        select(ReprocessItem.drive_id)
        .join(ReprocessRun, ReprocessRun.id == ReprocessItem.run_id)
        .where(ReprocessRun.finished_at.is_(None), ReprocessItem.state.in_(UNFINISHED_ITEM))
    )
    return set(session.scalars(query)) & set(drive_ids)


def add_run(session: Session, run: ReprocessRun, chosen: Sequence[Candidate]) -> ReprocessRun:
    session.add(run)
    session.flush()
    if chosen:  # one multi-row INSERT: a fleet run selects thousands
        session.execute(
            insert(ReprocessItem),
            [
                {
                    "run_id": run.id,
                    "drive_id": c.drive_id,
                    "vehicle_id": c.vehicle_id,
                    "position": n,
                    "state": ItemState.pending,
                }
                for n, c in enumerate(chosen)
            ],
        )
    return run


def get(session: Session, run_id: int) -> ReprocessRun | None:
    return session.get(ReprocessRun, run_id)


def any_active(session: Session) -> bool:
    query = select(exists().where(ReprocessRun.finished_at.is_(None)))
    return bool(session.scalar(query))


def lock_active(session: Session) -> list[ReprocessRun]:
    """The active runs, oldest first, locked until the transaction ends (PostgreSQL): two
    processes sending at once would each fill the whole window."""
    query = select(ReprocessRun).where(ReprocessRun.finished_at.is_(None)).order_by(ReprocessRun.id)
    return list(session.scalars(query.with_for_update()))


def reconcile(session: Session, run_ids: Sequence[int]) -> int:
    """Sent items whose drive has finished take its outcome; how many did."""
    changed = 0
    for outcome in FINISHED:
        finished_drives = select(Drive.id).where(Drive.status == outcome)
        changed += rows_changed(
            session,
            update(ReprocessItem)
            .where(
                ReprocessItem.run_id.in_(run_ids),
                ReprocessItem.state == ItemState.sent,
                ReprocessItem.drive_id.in_(finished_drives),
            )
            .values(state=ItemState(outcome.value))
            .execution_options(synchronize_session=False),
        )
    return changed


def count_sent(session: Session, run_ids: Sequence[int]) -> int:
    query = select(func.count()).where(
        ReprocessItem.run_id.in_(run_ids), ReprocessItem.state == ItemState.sent
    )
    return int(session.scalar(query) or 0)


def next_pending(session: Session, run_ids: Sequence[int], n: int) -> list[ReprocessItem]:
    """The next `n` items to send: the oldest run's first."""
    query = (
        select(ReprocessItem)
        .where(ReprocessItem.run_id.in_(run_ids), ReprocessItem.state == ItemState.pending)
        .order_by(ReprocessItem.run_id, ReprocessItem.position)
        .limit(n)
    )
    return list(session.scalars(query))


def counts(session: Session, run_ids: Sequence[int]) -> dict[int, dict[str, int]]:
    """Per run, its items per state."""
    out: dict[int, dict[str, int]] = {run_id: {} for run_id in run_ids}
    if not run_ids:
        return out
    query = (
        select(ReprocessItem.run_id, ReprocessItem.state, func.count())
        .where(ReprocessItem.run_id.in_(run_ids))
        .group_by(ReprocessItem.run_id, ReprocessItem.state)
    )
    for run_id, state, n in session.execute(query):
        out[run_id][state] = int(n)
    return out


def cancel_pending(session: Session, run_id: int) -> list[int]:
    """Cancel the run's unsent items; the vehicles they were of."""
    vehicles = session.scalars(
        update(ReprocessItem)
        .where(ReprocessItem.run_id == run_id, ReprocessItem.state == ItemState.pending)
        .values(state=ItemState.cancelled)
        .returning(ReprocessItem.vehicle_id)
        .execution_options(synchronize_session=False)
    )
    return sorted(set(vehicles))


def list_runs(
    session: Session, *, active: bool | None, vehicle_id: int | None, limit: int, offset: int
) -> tuple[list[ReprocessRun], int]:
    """Runs (with drives of `vehicle_id`, if given), newest first, and how many there are."""
    where: list[ColumnElement[bool]] = []
    if vehicle_id is not None:
        where.append(
            select(ReprocessItem.id)
            .where(ReprocessItem.run_id == ReprocessRun.id, ReprocessItem.vehicle_id == vehicle_id)
            .exists()
        )
    if active is not None:
        where.append(
            ReprocessRun.finished_at.is_(None) if active else ReprocessRun.finished_at.is_not(None)
        )
    total = int(session.scalar(select(func.count()).select_from(ReprocessRun).where(*where)) or 0)
    query = (
        select(ReprocessRun).where(*where).order_by(ReprocessRun.id.desc()).limit(limit)
    ).offset(offset)
    return list(session.scalars(query)), total


def vehicle_has_more(session: Session, drive_id: int) -> bool:
    """Whether an active run has another drive of this drive's vehicle still to reprocess
    (unsent, or sent and not finished)."""
    vehicle_id = select(Drive.vehicle_id).where(Drive.id == drive_id).scalar_subquery()
    unfinished_drive = select(Drive.id).where(
        Drive.id == ReprocessItem.drive_id,
        Drive.status.in_((DriveStatus.queued, DriveStatus.processing)),
    )
    query = select(
        exists().where(
            ReprocessItem.vehicle_id == vehicle_id,
            ReprocessItem.drive_id != drive_id,
            ReprocessItem.run_id.in_(
                select(ReprocessRun.id).where(ReprocessRun.finished_at.is_(None))
            ),
            (ReprocessItem.state == ItemState.pending)
            | ((ReprocessItem.state == ItemState.sent) & unfinished_drive.exists()),
        )
    )
    return bool(session.scalar(query))
