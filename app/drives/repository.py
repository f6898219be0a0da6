"""Every drive query."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import date, datetime, timedelta
from typing import Any

from sqlalchemy import (
    Boolean,
    DateTime,
    String,
    Update,
    cast,
    delete,
    func,
    or_,
    select,
    type_coerce,
    update,
)
from sqlalchemy.orm import Session, selectinload, undefer

from app.core.db import rows_changed
from app.drives.models import Drive, DriveStatus, DriveWheel
from app.drives.results import StoredWheel
from app.vehicles.models import Vehicle


def get(session: Session, drive_id: int, *, with_wheels: bool = False) -> Drive | None:
    query = select(Drive).where(Drive.id == drive_id)
    if with_wheels:
        query = query.options(selectinload(Drive.wheels))
    return session.scalars(query).first()


def get_many(session: Session, drive_ids: Sequence[int]) -> dict[int, Drive]:
    """The drives that exist among `drive_ids`, by id, with their wheel rows."""
    query = select(Drive).where(Drive.id.in_(list(drive_ids))).options(selectinload(Drive.wheels))
    return {d.id: d for d in session.scalars(query)}


def existing_ids(session: Session, drive_ids: Sequence[int]) -> set[int]:
    """Which of these drives exist."""
    return set(session.scalars(select(Drive.id).where(Drive.id.in_(list(drive_ids)))))


def stored_results(session: Session, drive_ids: Sequence[int]) -> dict[int, dict[str, StoredWheel]]:
    """The stored results of every processed wheel of these drives (without the uniform
    speed), one query."""
    rows = session.execute(
        select(DriveWheel.drive_id, DriveWheel.wheel, DriveWheel.results)
        .where(DriveWheel.drive_id.in_(list(drive_ids)), DriveWheel.results.is_not(None))
        .order_by(DriveWheel.drive_id, DriveWheel.wheel)
    )
    out: dict[int, dict[str, StoredWheel]] = {}
    for drive_id, wheel, blob in rows:
        if blob is not None:  # the query already says so; the column type does not
            out.setdefault(drive_id, {})[wheel] = StoredWheel(blob)
    return out


def one_wheel_results(session: Session, drive_ids: Sequence[int]) -> dict[int, StoredWheel]:
    """The stored results of one processed wheel of each of these drives (the first by name):
    for what all wheels share, as the speed over time."""
    first = (
        select(DriveWheel.drive_id, func.min(DriveWheel.wheel).label("wheel"))
        .where(DriveWheel.drive_id.in_(list(drive_ids)), DriveWheel.results.is_not(None))
        .group_by(DriveWheel.drive_id)
        .subquery()
    )
    rows = session.execute(
        select(DriveWheel.drive_id, DriveWheel.results).join(
            first,
            (DriveWheel.drive_id == first.c.drive_id) & (DriveWheel.wheel == first.c.wheel),
        )
    )
    return {drive_id: StoredWheel(blob) for drive_id, blob in rows if blob is not None}


@dataclass(frozen=True)
class DriveRef:
    """What judging needs to know of a drive before it reads any track: its place in time,
    its state, whether its declared ABS spec fits, and which processing it is on."""

    id: int
    when: datetime  # started_at, or the upload time for a drive without one
    status: str
    spec_fits: bool
    generation: int


def drive_refs(session: Session, vehicle_id: int) -> list[DriveRef]:
    """Every drive of the vehicle in time order ((when, id)), from its columns alone."""
    return drive_refs_of(session, [vehicle_id])[vehicle_id]


def drive_refs_of(session: Session, vehicle_ids: Sequence[int]) -> dict[int, list[DriveRef]]:
    """`drive_refs` of each of these vehicles, one query. A vehicle's status reads this for its
    whole history on every view, so the database orders the rows and says whether the spec
    fits (no warnings), and the rows skip the ORM: ~1 us a drive instead of ~10."""
    when = func.coalesce(Drive.started_at, Drive.created_at)
    no_warnings = or_(Drive.warnings.is_(None), cast(Drive.warnings, String).in_(("null", "[]")))
    rows = session.connection().execute(
        select(
            Drive.vehicle_id,
            Drive.id,
            type_coerce(when, DateTime),
            Drive.status,
            type_coerce(no_warnings, Boolean),
            Drive.claim_generation,
        )
        .where(Drive.vehicle_id.in_(list(vehicle_ids)))
        .order_by(Drive.vehicle_id, when, Drive.id)
    )
    refs: dict[int, list[DriveRef]] = {vehicle_id: [] for vehicle_id in vehicle_ids}
    for vehicle_id, drive_id, driven, status, fits, generation in rows:
        refs[vehicle_id].append(DriveRef(drive_id, driven, status, bool(fits), generation))
    return refs


def latest_judgeable(session: Session, vehicle_ids: Sequence[int]) -> dict[int, Drive]:
    """Per vehicle: its latest done drive (by when it was driven, then id) whose declared spec
    fits and that has resonance estimates on two or more wheels: the newest drive its wheels
    can be compared on. A crawl after it (no estimate) does not hide what it showed. One query
    (and one for the wheels), whatever the number of vehicles; each vehicle's is read from the
    newest end of `ix_drive_vehicle_driven`, so its history's length costs nothing."""
    if not vehicle_ids:
        return {}
    when = func.coalesce(Drive.started_at, Drive.created_at)
    no_warnings = or_(Drive.warnings.is_(None), cast(Drive.warnings, String).in_(("null", "[]")))
    estimated = (
        select(func.count())
        .select_from(DriveWheel)
        .where(DriveWheel.drive_id == Drive.id, DriveWheel.resonance_hz_mean.is_not(None))
        .correlate(Drive)
        .scalar_subquery()
    )
    newest = (
        select(Drive.id)
        .where(
            Drive.vehicle_id == Vehicle.id,
            Drive.status == DriveStatus.done,
            no_warnings,
            estimated >= 2,
        )
        .order_by(when.desc(), Drive.id.desc())
        .limit(1)
        .correlate(Vehicle)
        .scalar_subquery()
    )
    drive_ids = [
        drive_id
        for drive_id in session.scalars(select(newest).where(Vehicle.id.in_(list(vehicle_ids))))
        if drive_id is not None
    ]
    if not drive_ids:
        return {}
    drives = session.scalars(
        select(Drive).where(Drive.id.in_(drive_ids)).options(selectinload(Drive.wheels))
    )
    return {d.vehicle_id: d for d in drives}


def done_refs_since(
    session: Session, vehicle_id: int, since: datetime, *, limit: int
) -> list[DriveRef]:
    """The vehicle's newest `limit` done drives whose spec fits, driven at `since` or later,
    in time order: what a vehicle learning its tires learns from, bounded whatever its
    history."""
    when = func.coalesce(Drive.started_at, Drive.created_at)
    no_warnings = or_(Drive.warnings.is_(None), cast(Drive.warnings, String).in_(("null", "[]")))
    rows = session.connection().execute(
        select(Drive.id, type_coerce(when, DateTime), Drive.status, Drive.claim_generation)
        .where(
            Drive.vehicle_id == vehicle_id,
            Drive.status == DriveStatus.done,
            no_warnings,
            when >= since,
        )
        .order_by(when.desc(), Drive.id.desc())
        .limit(limit)
    )
    refs = [DriveRef(i, driven, status, True, generation) for i, driven, status, generation in rows]
    return refs[::-1]


def wheel_names_of(session: Session, drive_ids: Sequence[int]) -> dict[int, list[str]]:
    """The wheels of each of these drives, one query."""
    out: dict[int, list[str]] = {drive_id: [] for drive_id in drive_ids}
    query = select(DriveWheel.drive_id, DriveWheel.wheel).where(
        DriveWheel.drive_id.in_(list(drive_ids))
    )
    for drive_id, wheel in session.execute(query.order_by(DriveWheel.drive_id, DriveWheel.wheel)):
        out[drive_id].append(wheel)
    return out


def vehicle_of(session: Session, drive_id: int) -> int | None:
    return session.scalar(select(Drive.vehicle_id).where(Drive.id == drive_id))


def wheel_names(session: Session, drive_id: int) -> list[str]:
    query = select(DriveWheel.wheel).where(DriveWheel.drive_id == drive_id)
    return list(session.scalars(query.order_by(DriveWheel.wheel)))


def by_hash(session: Session, vehicle_id: int, sha256: str) -> Drive | None:
    return session.scalars(
        select(Drive).where(Drive.vehicle_id == vehicle_id, Drive.content_sha256 == sha256)
    ).first()


@dataclass(frozen=True)
class DriveFilter:
    """Which drives a list shows: one vehicle's, in one status, matching a search (a day or
    month "2026-12-04" / "2026-12" of when it was driven, else a piece of its label or its
    vehicle's name, in any case), with a piece of `label` (any case), driven on or after
    `driven_from` and on or before `driven_to` (days, UTC)."""

    vehicle_id: int | None = None
    status: str | None = None
    search: str | None = None
    newest_first: bool = False
    label: str | None = None
    driven_from: date | None = None
    driven_to: date | None = None

    def clauses(self) -> list[Any]:
        where: list[Any] = []
        if self.vehicle_id is not None:
            where.append(Drive.vehicle_id == self.vehicle_id)
        if self.status is not None:
            where.append(Drive.status == self.status)
        if self.label and self.label.strip():
            where.append(func.lower(Drive.label).like(func.lower(_like(self.label)), escape="\\"))
        driven = func.coalesce(Drive.started_at, Drive.created_at)
        if self.driven_from is not None:
            where.append(driven >= datetime.combine(self.driven_from, datetime.min.time()))
        if self.driven_to is not None:
            end = datetime.combine(self.driven_to, datetime.min.time()) + timedelta(days=1)
            where.append(driven < end)
        if self.search:
            text = self.search.strip()
            day = _as_period(text)
            if day is not None:
                where += [driven >= day[0], driven < day[1]]
            else:
                pattern = _like(text)
                names = select(Vehicle.id).where(
                    func.lower(Vehicle.name).like(func.lower(pattern), escape="\\")
                )
                where.append(
                    or_(
                        func.lower(Drive.label).like(func.lower(pattern), escape="\\"),
                        Drive.vehicle_id.in_(names),
                    )
                )
        return where


def _like(text: str) -> str:
    """A LIKE pattern (escaped with a backslash) matching `text` anywhere. Its case is folded
    in SQL, as the column's is: Python folds "Ä" and SQLite's lower() does not, so a pattern
    folded here would not find the very label it was typed from."""
    escaped = text.strip().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return f"%{escaped}%"


def _as_period(text: str) -> tuple[datetime, datetime] | None:
    """[start, end) of "YYYY-MM-DD" or "YYYY-MM", else None."""
    for fmt, months in (("%Y-%m-%d", 0), ("%Y-%m", 1)):
        try:
            start = datetime.strptime(text, fmt)
        except ValueError:
            continue
        if months:
            end = start.replace(year=start.year + start.month // 12, month=start.month % 12 + 1)
        else:
            end = start + timedelta(days=1)
        return start, end
    return None


def list_drives(
    session: Session,
    vehicle_id: int | None,
    *,
    limit: int | None = None,
    offset: int = 0,
    which: DriveFilter | None = None,
) -> tuple[Sequence[Drive], int]:
    """A page of drives, oldest first (or newest, as `which` says), and how many there are."""
    which = which or DriveFilter()
    where = replace(which, vehicle_id=vehicle_id).clauses()
    order = Drive.id.desc() if which.newest_first else Drive.id
    total = session.scalar(select(func.count()).select_from(Drive).where(*where)) or 0
    query = (
        select(Drive)
        .options(selectinload(Drive.wheels))
        .where(*where)
        .order_by(order)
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


def hashes_in_use(session: Session, hashes: Sequence[str]) -> set[str]:
    """Those of the SHA-256s some drive's original still has."""
    if not hashes:
        return set()
    return set(
        session.scalars(select(Drive.content_sha256).where(Drive.content_sha256.in_(hashes)))
    )


def blob_keys_in_use(session: Session, keys: Sequence[str]) -> set[str]:
    """Those of the keys a wheel row still names (as its raw events or its speed)."""
    if not keys:
        return set()
    raw = select(DriveWheel.raw_key).where(DriveWheel.raw_key.in_(keys))
    speed = select(DriveWheel.uniform_key).where(DriveWheel.uniform_key.in_(keys))
    return set(session.scalars(raw.union(speed)))


@dataclass(frozen=True)
class InlineBlobs:
    """A wheel row that still holds its events or speed itself (stored before the blob
    store), with what it takes to pack them."""

    id: int
    raw_kind: str
    counter_bits: int
    raw: bytes | None
    uniform: bytes | None


def wheels_with_inline_blobs(session: Session, limit: int) -> list[InlineBlobs]:
    query = (
        select(
            DriveWheel.id,
            DriveWheel.raw_kind,
            Vehicle.counter_bits,
            DriveWheel.raw,
            DriveWheel.uniform,
        )
        .join(Drive, Drive.id == DriveWheel.drive_id)
        .join(Vehicle, Vehicle.id == Drive.vehicle_id)
        .where(DriveWheel.raw.is_not(None) | DriveWheel.uniform.is_not(None))
        .order_by(DriveWheel.id)
        .limit(limit)
    )
    return [InlineBlobs(*row) for row in session.execute(query)]


def name_wheel_blobs(
    session: Session, wheel_id: int, *, raw_key: str | None, uniform_key: str | None
) -> int:
    """Name the row's blobs in the store and clear its own copies; 1 when it was changed."""
    values: dict[str, Any] = {}
    if raw_key is not None:
        values |= {"raw_key": raw_key, "raw": None}
    if uniform_key is not None:
        values |= {"uniform_key": uniform_key, "uniform": None}
    values = values or {"uniform": None}  # a speed blob that did not read: nothing to keep
    return rows_changed(
        session,
        update(DriveWheel)
        .where(DriveWheel.id == wheel_id)
        .values(**values)
        .execution_options(synchronize_session=False),
    )


def blob_keys_of_drive(session: Session, drive_id: int) -> list[str]:
    rows = session.execute(
        select(DriveWheel.raw_key, DriveWheel.uniform_key).where(DriveWheel.drive_id == drive_id)
    )
    return [k for pair in rows for k in pair if k]


def blob_keys_of_vehicle(session: Session, vehicle_id: int) -> list[str]:
    rows = session.execute(
        select(DriveWheel.raw_key, DriveWheel.uniform_key)
        .join(Drive, Drive.id == DriveWheel.drive_id)
        .where(Drive.vehicle_id == vehicle_id)
    )
    return [k for pair in rows for k in pair if k]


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


# ----------------------------------------------------------------------------------------------
# The worker's claim on a drive. Every statement that changes a claimed drive names the claim
# generation it holds, so a worker that lost its claim (the drive was deleted, reprocessed or
# handed to another worker meanwhile) changes nothing.
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Taken:
    vehicle_id: int
    generation: int
    content_sha256: str


def claim(
    session: Session, drive_id: int, *, now: datetime, stale_before: datetime
) -> Taken | None:
    """Take the drive if it is queued, or processing under a worker silent since
    `stale_before`; None when it is done, failed, deleted, or a live worker has it.

    One conditional UPDATE takes the drive or finds it taken, so two workers (or a worker and
    a duplicate wake-up) never both hold it, on SQLite and on PostgreSQL alike: a
    read-then-write lets both read "queued" on PostgreSQL."""
    taken = session.execute(
        update(Drive)
        .where(
            Drive.id == drive_id,
            or_(
                Drive.status == DriveStatus.queued,
                (Drive.status == DriveStatus.processing)
                & or_(Drive.heartbeat_at.is_(None), Drive.heartbeat_at < stale_before),
            ),
        )
        .values(
            status=DriveStatus.processing,
            attempts=Drive.attempts + 1,
            claim_generation=Drive.claim_generation + 1,
            heartbeat_at=now,
            error=None,
        )
        .returning(Drive.vehicle_id, Drive.claim_generation, Drive.content_sha256)
        .execution_options(synchronize_session=False)
    ).one_or_none()
    if taken is None:
        return None
    return Taken(taken.vehicle_id, taken.claim_generation, taken.content_sha256)


def _held(drive_id: int, generation: int) -> Update:
    return update(Drive).where(
        Drive.id == drive_id,
        Drive.claim_generation == generation,
        Drive.status == DriveStatus.processing,
    )


def heartbeat(session: Session, drive_id: int, generation: int, *, now: datetime) -> None:
    session.execute(_held(drive_id, generation).values(heartbeat_at=now))


def hand_back(session: Session, drive_id: int, generation: int, *, now: datetime) -> bool:
    """Queue the drive again under a new generation; whether the claim was still held."""
    return bool(
        rows_changed(
            session,
            _held(drive_id, generation)
            .values(
                status=DriveStatus.queued,
                claim_generation=Drive.claim_generation + 1,
                # This attempt did not die: it should not count towards the attempts allowed.
                attempts=Drive.attempts - 1,
                queued_at=now,
            )
            .execution_options(synchronize_session=False),
        )
    )


def store_outcome(
    session: Session,
    drive_id: int,
    generation: int,
    *,
    drive_values: dict[str, Any],
    wheel_values: dict[str, dict[str, Any]],
) -> list[str] | None:
    """Write a job's results while its claim is held (checked by the statement that writes);
    None when it was not, else the speed blob keys the rows named before (for the caller to
    delete once no row names them)."""
    held = rows_changed(
        session,
        _held(drive_id, generation)
        .values(**drive_values)
        .execution_options(synchronize_session=False),
    )
    if held != 1:
        return None
    replaced = [
        k
        for k in session.scalars(
            select(DriveWheel.uniform_key).where(
                DriveWheel.drive_id == drive_id, DriveWheel.wheel.in_(list(wheel_values))
            )
        )
        if k
    ]
    for wheel, values in wheel_values.items():
        session.execute(
            update(DriveWheel)
            .where(DriveWheel.drive_id == drive_id, DriveWheel.wheel == wheel)
            .values(**values)
            .execution_options(synchronize_session=False)
        )
    return replaced


def queue_again(session: Session, drive_ids: Sequence[int], *, now: datetime) -> list[int]:
    """Queue the finished ones of these drives again, as a single reprocess does (a worker on
    the old claim can no longer write); the ids that were queued."""
    if not drive_ids:
        return []
    queued = session.scalars(
        update(Drive)
        .where(Drive.id.in_(drive_ids), Drive.status.in_((DriveStatus.done, DriveStatus.failed)))
        .values(
            status=DriveStatus.queued,
            error=None,
            attempts=0,
            claim_generation=Drive.claim_generation + 1,
            queued_at=now,
        )
        .returning(Drive.id)
        .execution_options(synchronize_session=False)
    )
    return sorted(queued)
