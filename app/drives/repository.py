"""Every drive query."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import delete, func, or_, select
from sqlalchemy.orm import Session, selectinload, undefer

from app.drives.models import Drive, DriveStatus, DriveWheel


def get(session: Session, drive_id: int, *, with_wheels: bool = False) -> Drive | None:
    query = select(Drive).where(Drive.id == drive_id)
    if with_wheels:
        query = query.options(selectinload(Drive.wheels))
    return session.scalars(query).first()


def get_many(session: Session, drive_ids: Sequence[int]) -> dict[int, Drive]:
    """The drives that exist among `drive_ids`, by id, with their wheel rows."""
    query = select(Drive).where(Drive.id.in_(list(drive_ids))).options(selectinload(Drive.wheels))
    return {d.id: d for d in session.scalars(query)}


def results_for(session: Session, drive_ids: Sequence[int]) -> dict[int, dict[str, bytes]]:
    """The small results blob of every processed wheel of these drives, one query."""
    rows = session.execute(
        select(DriveWheel.drive_id, DriveWheel.wheel, DriveWheel.results)
        .where(DriveWheel.drive_id.in_(list(drive_ids)), DriveWheel.results.is_not(None))
        .order_by(DriveWheel.drive_id, DriveWheel.wheel)
    )
    out: dict[int, dict[str, bytes]] = {}
    for drive_id, wheel, blob in rows:
        if blob is not None:  # the query already says so; the column type does not
            out.setdefault(drive_id, {})[wheel] = blob
    return out


def wheel_names(session: Session, drive_id: int) -> list[str]:
    query = select(DriveWheel.wheel).where(DriveWheel.drive_id == drive_id)
    return list(session.scalars(query.order_by(DriveWheel.wheel)))


def by_hash(session: Session, vehicle_id: int, sha256: str) -> Drive | None:
    return session.scalars(
        select(Drive).where(Drive.vehicle_id == vehicle_id, Drive.content_sha256 == sha256)
    ).first()


def list_drives(
    session: Session, vehicle_id: int | None, *, limit: int | None = None, offset: int = 0
) -> tuple[Sequence[Drive], int]:
    """A page of drives, oldest first, and how many there are in all."""
    where = [] if vehicle_id is None else [Drive.vehicle_id == vehicle_id]
    total = session.scalar(select(func.count()).select_from(Drive).where(*where)) or 0
    query = (
        select(Drive)
        .options(selectinload(Drive.wheels))
        .where(*where)
        .order_by(Drive.id)
        .offset(offset)
        .limit(limit)
    )
    return session.scalars(query).all(), total


def wheels(
    session: Session, drive_id: int, *, wheel: str | None = None, with_uniform: bool = False
) -> Sequence[DriveWheel]:
    query = select(DriveWheel).where(DriveWheel.drive_id == drive_id).order_by(DriveWheel.wheel)
    if wheel is not None:
        query = query.where(DriveWheel.wheel == wheel)
    # Load the blobs in the same query (they are deferred for listings).
    query = query.options(undefer(DriveWheel.results))
    if with_uniform:
        query = query.options(undefer(DriveWheel.uniform))
    return session.scalars(query).all()


def add(session: Session, drive: Drive, wheel_rows: list[DriveWheel]) -> Drive:
    session.add(drive)
    session.flush()
    for row in wheel_rows:
        row.drive_id = drive.id
        session.add(row)
    session.flush()
    return drive


def remove(session: Session, drive: Drive) -> None:
    session.execute(delete(DriveWheel).where(DriveWheel.drive_id == drive.id))
    session.delete(drive)
    session.flush()


def hash_in_use(session: Session, sha256: str) -> bool:
    return (
        session.scalars(select(Drive.id).where(Drive.content_sha256 == sha256)).first() is not None
    )


def hashes_for_vehicle(session: Session, vehicle_id: int) -> list[str]:
    return list(session.scalars(select(Drive.content_sha256).where(Drive.vehicle_id == vehicle_id)))


def stale_jobs(
    session: Session, *, processing_before: datetime, queued_before: datetime
) -> Sequence[Drive]:
    """Drives a dead worker held, or whose queue message may have been lost, locked for the
    caller's transaction.

    On PostgreSQL the rows are locked (``FOR UPDATE``) and rows another reaper or a claim holds
    are skipped, so reapers in many processes never both re-queue one drive; a row changed
    meanwhile is checked again against the conditions. SQLite ignores the clause: its write
    transactions are serialised (BEGIN IMMEDIATE) already.
    """
    return session.scalars(
        select(Drive)
        .where(
            or_(
                (Drive.status == DriveStatus.processing) & (Drive.heartbeat_at < processing_before),
                (Drive.status == DriveStatus.queued) & (Drive.queued_at < queued_before),
            )
        )
        .with_for_update(skip_locked=True)
    ).all()
