from __future__ import annotations

from datetime import datetime
from enum import StrEnum

from sqlalchemy import CheckConstraint, DateTime, ForeignKey, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class RunScope(StrEnum):
    """What a run reprocesses: one vehicle's drives, every drive, or every drive processed by a
    pipeline older than a version."""

    vehicle = "vehicle"
    all = "all"
    older_than = "older_than"


class ItemState(StrEnum):
    """pending -> sent (its drive queued again) -> done | failed; pending -> cancelled."""

    pending = "pending"
    sent = "sent"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


ITEM_STATE_CHECK = "state IN ({})".format(", ".join(f"'{s}'" for s in ItemState))


class ReprocessRun(Base):
    """A bulk reprocess: the drives it selected when it was asked for (its items), and how far
    it got. A run is active until `finished_at`; `cancelled_at` stops it sending more."""

    __tablename__ = "reprocess_run"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    scope: Mapped[str] = mapped_column(String(20))
    # The scope's argument: the vehicle, or the version below which drives were selected. Kept
    # as asked: the vehicle may be deleted since (its items went with its drives).
    vehicle_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    older_than: Mapped[str | None] = mapped_column(String(20), nullable=True)
    requested_by: Mapped[str] = mapped_column(String(200))
    total: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    cancelled_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True, index=True)


class ReprocessItem(Base):
    """One drive of a run. A worker never takes an item: the run queues its drive again (as a
    single reprocess does) a few at a time, and the drive's own job state does the rest, so
    claims, heartbeats, the reaper and hand-back on stop apply unchanged."""

    __tablename__ = "reprocess_item"
    __table_args__ = (
        CheckConstraint(ITEM_STATE_CHECK, name="state_known"),
        # The next items to send, in order, and the sent ones to reconcile.
        Index("ix_reprocess_item_run_id_state_position", "run_id", "state", "position"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("reprocess_run.id", ondelete="CASCADE"))
    drive_id: Mapped[int] = mapped_column(ForeignKey("drive.id", ondelete="CASCADE"), index=True)
    # Vehicle by vehicle, each in drive order: a vehicle's drives finish together and its
    # judgement is folded again once, not once per drive.
    position: Mapped[int] = mapped_column(Integer)
    vehicle_id: Mapped[int] = mapped_column(Integer)
    state: Mapped[str] = mapped_column(String(20), default=ItemState.pending)
    sent_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
