"""Campaign and procedure use cases: each write one transaction with its audit record."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.campaigns import repository
from app.campaigns.models import Campaign, TestProcedure
from app.core.db import Database
from app.core.errors import BadInputError, ConflictError, NotFoundError, found
from app.drives import repository as drives
from app.pipeline.outcomes import Procedure


def create(*, db: Database, actor: Actor, data: dict[str, Any]) -> tuple[Campaign, int]:
    data = data | {"name": data["name"].strip()}
    with db.write_session() as session:
        _unique_name(session, data["name"])
        campaign = Campaign(**data)
        session.add(campaign)
        session.flush()
        audit.record(
            session,
            actor,
            "campaign.create",
            object_type="campaign",
            object_id=campaign.id,
            details=data,
        )
    return campaign, 0


def read(*, db: Database, campaign_id: int) -> tuple[Campaign, int]:
    with db.read_session() as session:
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        return campaign, repository.drive_counts(session, [campaign_id]).get(campaign_id, 0)


def list_all(
    *, db: Database, limit: int | None, offset: int, name: str | None = None
) -> tuple[list[tuple[Campaign, int]], int]:
    with db.read_session() as session:
        page, total = repository.list_all(session, limit=limit, offset=offset, name=name)
        counts = repository.drive_counts(session, [c.id for c in page])
        return [(c, counts.get(c.id, 0)) for c in page], total


def update(
    *, db: Database, actor: Actor, campaign_id: int, changes: dict[str, Any]
) -> tuple[Campaign, int]:
    for required in ("name", "loss_threshold_pct"):
        if required in changes and changes[required] is None:
            raise BadInputError(f"{required} cannot be cleared")
    if "name" in changes:
        changes = changes | {"name": changes["name"].strip()}
    with db.write_session() as session:
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        if "name" in changes and changes["name"].lower() != campaign.name.lower():
            _unique_name(session, changes["name"])
        before = {k: getattr(campaign, k) for k in changes}
        for key, value in changes.items():
            setattr(campaign, key, value)
        if changed := audit.changes(before, changes):
            audit.record(
                session,
                actor,
                "campaign.update",
                object_type="campaign",
                object_id=campaign_id,
                details=changed,
            )
        count = repository.drive_counts(session, [campaign_id]).get(campaign_id, 0)
    return campaign, count


def delete(*, db: Database, actor: Actor, campaign_id: int) -> None:
    """The campaign and its memberships; its drives stay."""
    with db.write_session() as session:
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        audit.record(
            session,
            actor,
            "campaign.delete",
            object_type="campaign",
            object_id=campaign_id,
            details={"name": campaign.name},
        )
        session.delete(campaign)


def add_drives(
    *, db: Database, actor: Actor, campaign_id: int, drive_ids: Sequence[int]
) -> tuple[int, int]:
    """Add these drives (those already in stay); all must exist. (added, drives in all)."""
    wanted = list(dict.fromkeys(drive_ids))
    with db.write_session() as session:
        found(repository.get(session, campaign_id), "campaign", campaign_id)
        existing = drives.existing_ids(session, wanted)
        if missing := [d for d in wanted if d not in existing]:
            shown = ", ".join(str(d) for d in missing[:10])
            more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
            raise ConflictError(f"drive_ids: no drive {shown}{more}; nothing was added")
        added = repository.add_drives(session, campaign_id, wanted)
        if added:
            audit.record(
                session,
                actor,
                "campaign.add_drives",
                object_type="campaign",
                object_id=campaign_id,
                details={"drive_ids": wanted, "added": added},
            )
        count = repository.drive_counts(session, [campaign_id]).get(campaign_id, 0)
    return added, count


def remove_drive(*, db: Database, actor: Actor, campaign_id: int, drive_id: int) -> None:
    with db.write_session() as session:
        found(repository.get(session, campaign_id), "campaign", campaign_id)
        if not repository.remove_drive(session, campaign_id, drive_id):
            raise NotFoundError(f"drive {drive_id} is not in campaign {campaign_id}")
        audit.record(
            session,
            actor,
            "campaign.remove_drive",
            object_type="campaign",
            object_id=campaign_id,
            details={"drive_id": drive_id},
        )


def drive_page(*, db: Database, campaign_id: int, limit: int, offset: int) -> tuple[list[int], int]:
    with db.read_session() as session:
        found(repository.get(session, campaign_id), "campaign", campaign_id)
        ids = repository.drive_ids(session, campaign_id, limit=limit, offset=offset)
        return ids, repository.drive_counts(session, [campaign_id]).get(campaign_id, 0)


def _unique_name(session: Session, name: str) -> None:
    if (clash := repository.by_name(session, name)) is not None:
        raise ConflictError(f"campaign {clash.id} is already named {clash.name!r}")


# --- procedures --------------------------------------------------------------------------------


def procedures(*, db: Database) -> Sequence[TestProcedure]:
    with db.read_session() as session:
        return repository.procedures(session)


def create_procedure(*, db: Database, actor: Actor, data: dict[str, Any]) -> TestProcedure:
    data = data | {"name": data["name"].strip()}
    as_procedure(TestProcedure(**data))  # the rules across fields, each naming its field
    with db.write_session() as session:
        if (clash := repository.procedure_by_name(session, data["name"])) is not None:
            raise ConflictError(f"procedure {clash.id} is already named {clash.name!r}")
        procedure = TestProcedure(**data)
        session.add(procedure)
        session.flush()
        audit.record(
            session,
            actor,
            "procedure.create",
            object_type="procedure",
            object_id=procedure.id,
            details=data,
        )
    return procedure


def delete_procedure(*, db: Database, actor: Actor, procedure_id: int) -> None:
    with db.write_session() as session:
        procedure = found(repository.procedure(session, procedure_id), "procedure", procedure_id)
        audit.record(
            session,
            actor,
            "procedure.delete",
            object_type="procedure",
            object_id=procedure_id,
            details={"name": procedure.name},
        )
        session.delete(procedure)


def as_procedure(row: TestProcedure) -> Procedure:
    try:
        return Procedure(
            row.name,
            row.loss_pct,
            row.tires_min,
            row.tires_max,
            row.time_limit_s,
            row.speed_min_kmh,
            row.speed_max_kmh,
        )
    except ValueError as exc:
        raise BadInputError(str(exc)) from None
