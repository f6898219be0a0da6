"""Every campaign and procedure query."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.campaigns.models import Campaign, CampaignDrive, TestProcedure


def get(session: Session, campaign_id: int) -> Campaign | None:
    return session.get(Campaign, campaign_id)


def by_name(session: Session, name: str) -> Campaign | None:
    return session.scalars(
        select(Campaign).where(func.lower(Campaign.name) == func.lower(name)).limit(1)
    ).first()


def list_all(
    session: Session, *, limit: int | None, offset: int, name: str | None = None
) -> tuple[Sequence[Campaign], int]:
    """A page of campaigns, newest first, and how many there are; with `name`, the one so
    named (names are unique regardless of case)."""
    where = [func.lower(Campaign.name) == func.lower(name.strip())] if name is not None else []
    total = session.scalar(select(func.count()).select_from(Campaign).where(*where)) or 0
    page = select(Campaign).where(*where).order_by(Campaign.id.desc()).offset(offset).limit(limit)
    return session.scalars(page).all(), int(total)


def drive_counts(session: Session, campaign_ids: Sequence[int]) -> dict[int, int]:
    rows = session.execute(
        select(CampaignDrive.campaign_id, func.count())
        .where(CampaignDrive.campaign_id.in_(list(campaign_ids)))
        .group_by(CampaignDrive.campaign_id)
    )
    return {campaign_id: int(n) for campaign_id, n in rows}


def drive_ids(
    session: Session, campaign_id: int, *, limit: int | None = None, offset: int = 0
) -> list[int]:
    """The campaign's drives in id order (a page of them with `limit`)."""
    query = (
        select(CampaignDrive.drive_id)
        .where(CampaignDrive.campaign_id == campaign_id)
        .order_by(CampaignDrive.drive_id)
        .offset(offset)
        .limit(limit)
    )
    return list(session.scalars(query))


def members_among(session: Session, campaign_id: int, drive_ids_: Sequence[int]) -> set[int]:
    query = select(CampaignDrive.drive_id).where(
        CampaignDrive.campaign_id == campaign_id, CampaignDrive.drive_id.in_(list(drive_ids_))
    )
    return set(session.scalars(query))


def add_drives(session: Session, campaign_id: int, drive_ids_: Sequence[int]) -> int:
    """Add the drives not in the campaign yet; how many were added."""
    new = [d for d in drive_ids_ if d not in members_among(session, campaign_id, drive_ids_)]
    session.add_all(CampaignDrive(campaign_id=campaign_id, drive_id=d) for d in new)
    session.flush()
    return len(new)


def remove_drive(session: Session, campaign_id: int, drive_id: int) -> bool:
    result = session.execute(
        delete(CampaignDrive).where(
            CampaignDrive.campaign_id == campaign_id, CampaignDrive.drive_id == drive_id
        )
    )
    return bool(getattr(result, "rowcount", 0))


def procedures(session: Session) -> Sequence[TestProcedure]:
    return session.scalars(select(TestProcedure).order_by(TestProcedure.id)).all()


def procedure(session: Session, procedure_id: int) -> TestProcedure | None:
    return session.get(TestProcedure, procedure_id)


def procedure_by_name(session: Session, name: str) -> TestProcedure | None:
    return session.scalars(
        select(TestProcedure).where(func.lower(TestProcedure.name) == func.lower(name)).limit(1)
    ).first()
