"""Every query of the stored judgements."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy import and_, delete, func, or_, select
from sqlalchemy.orm import Session, aliased

from app.core.db import rows_changed
from app.judgements.models import DriveJudgement, SingleJudgement
from app.vehicles.models import Vehicle


@dataclass(frozen=True)
class ChainLink:
    """One stored row without its state: what its validity is checked on."""

    id: int  # never reused: a row replaced meanwhile is told from the one first read
    position: int
    drive_id: int
    drive_generation: int


def chain(session: Session, calibration_id: int, settings_key: str) -> list[ChainLink]:
    """The stored rows of one (calibration, settings), in position order; metadata only."""
    return chains(session, [calibration_id], settings_key)[calibration_id]


def chains(
    session: Session, calibration_ids: Sequence[int], settings_key: str
) -> dict[int, list[ChainLink]]:
    """`chain` of each of these calibrations, one query (past the ORM: a status reads the
    whole chain on every view)."""
    rows = session.connection().execute(
        select(
            DriveJudgement.calibration_id,
            DriveJudgement.id,
            DriveJudgement.position,
            DriveJudgement.drive_id,
            DriveJudgement.drive_generation,
        )
        .where(
            DriveJudgement.calibration_id.in_(list(calibration_ids)),
            DriveJudgement.settings_key == settings_key,
        )
        .order_by(DriveJudgement.calibration_id, DriveJudgement.position)
    )
    out: dict[int, list[ChainLink]] = {calibration_id: [] for calibration_id in calibration_ids}
    for calibration_id, *link in rows:
        out[calibration_id].append(ChainLink(*link))
    return out


def last_links(
    session: Session, calibration_ids: Sequence[int], settings_key: str
) -> dict[int, tuple[ChainLink, str]]:
    """Each chain's last row and its prefix digest, one query (calibrations with no row are
    missing)."""
    last = (
        select(DriveJudgement.calibration_id, func.max(DriveJudgement.position).label("at"))
        .where(
            DriveJudgement.calibration_id.in_(list(calibration_ids)),
            DriveJudgement.settings_key == settings_key,
        )
        .group_by(DriveJudgement.calibration_id)
        .subquery()
    )
    rows = session.execute(
        select(
            DriveJudgement.calibration_id,
            DriveJudgement.id,
            DriveJudgement.position,
            DriveJudgement.drive_id,
            DriveJudgement.drive_generation,
            DriveJudgement.prefix_digest,
        ).join(
            last,
            (last.c.calibration_id == DriveJudgement.calibration_id)
            & (last.c.at == DriveJudgement.position)
            & (DriveJudgement.settings_key == settings_key),
        )
    )
    return {cid: (ChainLink(*link), digest) for cid, *link, digest in rows}


def links_before(
    session: Session, calibration_id: int, settings_key: str, drive_ids: Sequence[int]
) -> dict[int, ChainLink]:
    """Per drive of the chain: the row just before it (a drive first in it has none). One
    query on the chain's (calibration, settings, position) key: the few rows asked for, not
    the whole history."""
    here, before = aliased(DriveJudgement), aliased(DriveJudgement)
    rows = session.execute(
        select(here.drive_id, before.id, before.position, before.drive_id, before.drive_generation)
        .join(
            before,
            and_(
                before.calibration_id == here.calibration_id,
                before.settings_key == here.settings_key,
                before.position == here.position - 1,
            ),
        )
        .where(
            here.calibration_id == calibration_id,
            here.settings_key == settings_key,
            here.drive_id.in_(list(drive_ids)),
        )
    )
    return {drive_id: ChainLink(*link) for drive_id, *link in rows}


def in_chain(
    session: Session, calibration_id: int, settings_key: str, drive_ids: Sequence[int]
) -> set[int]:
    """Which of these drives have a row in the chain (at any position)."""
    rows = session.execute(
        select(DriveJudgement.drive_id).where(
            DriveJudgement.calibration_id == calibration_id,
            DriveJudgement.settings_key == settings_key,
            DriveJudgement.drive_id.in_(list(drive_ids)),
        )
    )
    return set(rows.scalars())


def state_of(session: Session, link: ChainLink) -> bytes | None:
    """The stored state of the row `link` was read from; None once that row has been replaced."""
    return states_of(session, [link]).get(link.id)


def states_of(session: Session, links: Sequence[ChainLink]) -> dict[int, bytes]:
    """The stored states of these rows, by row id (a row replaced meanwhile is missing)."""
    rows = session.execute(
        select(DriveJudgement.id, DriveJudgement.state).where(
            DriveJudgement.id.in_([link.id for link in links])
        )
    )
    return {row_id: state for row_id, state in rows}


def lock_vehicle(session: Session, vehicle_id: int) -> None:
    """Serialise re-judging one vehicle: PostgreSQL locks its row until the transaction ends
    (SQLite's write transactions are serial already, and ignore FOR UPDATE)."""
    session.execute(select(Vehicle.id).where(Vehicle.id == vehicle_id).with_for_update())


def replace_from(
    session: Session,
    *,
    vehicle_id: int,
    calibration_id: int,
    settings_key: str,
    position: int,
    links: Sequence[tuple[int, int, int, str, bytes]],
) -> None:
    """Drop the rows from `position` on and store `links` in their place: (position, drive id,
    drive generation, prefix digest, state) each, the first at `position`."""
    session.execute(
        delete(DriveJudgement).where(
            DriveJudgement.calibration_id == calibration_id,
            DriveJudgement.settings_key == settings_key,
            DriveJudgement.position >= position,
        )
    )
    session.flush()
    session.add_all(
        DriveJudgement(
            vehicle_id=vehicle_id,
            calibration_id=calibration_id,
            settings_key=settings_key,
            position=at,
            drive_id=drive_id,
            drive_generation=generation,
            prefix_digest=digest,
            state=state,
        )
        for at, drive_id, generation, digest, state in links
    )
    session.flush()


@dataclass(frozen=True)
class StoredSingle:
    """A drive's stored judgement on its own, without its state."""

    id: int
    drive_id: int
    drive_generation: int
    deviation_hz: dict[str, float | None]


def singles(
    session: Session, calibration_id: int, settings_key: str, drive_ids: Sequence[int]
) -> dict[int, StoredSingle]:
    """The stored single-drive judgements of these drives, by drive id (metadata only)."""
    rows = session.execute(
        select(
            SingleJudgement.id,
            SingleJudgement.drive_id,
            SingleJudgement.drive_generation,
            SingleJudgement.deviation_hz,
        ).where(
            SingleJudgement.calibration_id == calibration_id,
            SingleJudgement.settings_key == settings_key,
            SingleJudgement.drive_id.in_(list(drive_ids)),
        )
    )
    return {row.drive_id: StoredSingle(*row) for row in rows}


def single_states(session: Session, single_ids: Sequence[int]) -> dict[int, bytes]:
    """The states of these stored single judgements, by their row id."""
    rows = session.execute(
        select(SingleJudgement.id, SingleJudgement.state).where(
            SingleJudgement.id.in_(list(single_ids))
        )
    )
    return {row_id: state for row_id, state in rows}


def forget_other_pairs(
    session: Session, *, vehicle_id: int, calibration_id: int, settings_key: str
) -> int:
    """Drop the vehicle's chain rows and own judgements stored under any other calibration or
    settings: only the active pair is ever read, and each pair's chain holds tens of kB per
    drive, so a fleet that changed its settings kept a dead copy of every vehicle's history.
    A rollback judges again in the worker (about 11 ms a drive). How many rows went."""
    gone = 0
    for table in (DriveJudgement, SingleJudgement):
        gone += rows_changed(
            session,
            delete(table).where(
                table.vehicle_id == vehicle_id,
                or_(table.calibration_id != calibration_id, table.settings_key != settings_key),
            ),
        )
    return gone


def forget_singles(
    session: Session, *, calibration_id: int, settings_key: str, drive_ids: Sequence[int]
) -> None:
    """Drop these drives' own judgements (their chain before them changed: the seasonal
    allowance each starts from may have), so the worker judges them again."""
    session.execute(
        delete(SingleJudgement).where(
            SingleJudgement.calibration_id == calibration_id,
            SingleJudgement.settings_key == settings_key,
            SingleJudgement.drive_id.in_(list(drive_ids)),
        )
    )


def replace_singles(
    session: Session,
    *,
    vehicle_id: int,
    calibration_id: int,
    settings_key: str,
    judged: Sequence[tuple[int, int, dict[str, float | None], bytes]],
) -> None:
    """Store (drive id, drive generation, deviations, state) for each drive, in place of what
    was stored for it under this calibration and settings."""
    session.execute(
        delete(SingleJudgement).where(
            SingleJudgement.calibration_id == calibration_id,
            SingleJudgement.settings_key == settings_key,
            SingleJudgement.drive_id.in_([drive_id for drive_id, *_ in judged]),
        )
    )
    session.flush()
    session.add_all(
        SingleJudgement(
            vehicle_id=vehicle_id,
            calibration_id=calibration_id,
            settings_key=settings_key,
            drive_id=drive_id,
            drive_generation=generation,
            deviation_hz=deviations,
            state=state,
        )
        for drive_id, generation, deviations, state in judged
    )
    session.flush()
