from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy import text as sql_text
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.core.db import Base, utcnow
from app.vehicles import models as _vehicles  # noqa: F401  (the table a drive refers to)

# A drive's label: what the column holds, the API accepts and the pages let one type.
LABEL_MAX_CHARS = 500


class DriveStatus(StrEnum):
    """A drive's processing state: queued -> processing -> done | failed (reprocess and the
    reaper put it back to queued). Stored as its text; equal to it as a string."""

    queued = "queued"
    processing = "processing"
    done = "done"
    failed = "failed"


# The database holds drive.status to these (migration 0007 has them frozen as of then).
STATUS_CHECK = "status IN ({})".format(", ".join(f"'{s}'" for s in DriveStatus))


# When a drive was driven: its start, else its upload. A query ordering a vehicle's drives by
# `func.coalesce(Drive.started_at, Drive.created_at)` reads them from `ix_drive_vehicle_driven`.
DRIVEN = "coalesce(started_at, created_at)"


class Drive(Base):
    """One uploaded test drive. Its job state lives here too, so nothing depends on the queue
    keeping a task: a worker claims the drive, refreshes `heartbeat_at`, and a drive whose
    heartbeat went stale is queued again."""

    __tablename__ = "drive"
    __table_args__ = (
        UniqueConstraint("vehicle_id", "content_sha256"),
        CheckConstraint(STATUS_CHECK, name="status_known"),
        # A vehicle's drives newest first by when they were driven (`DRIVEN`): its latest
        # drive of a kind is found at the index's end, whatever its history holds.
        Index("ix_drive_vehicle_driven", "vehicle_id", sql_text(DRIVEN), "id"),
        {"sqlite_autoincrement": True},  # ids are never reused (calibrations name their drives)
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    label: Mapped[str | None] = mapped_column(String(LABEL_MAX_CHARS), nullable=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    pressures_kpa: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    original_filename: Mapped[str] = mapped_column(String(500))
    file_format: Mapped[str] = mapped_column(String(20))
    file_size: Mapped[int] = mapped_column(BigInteger)
    content_sha256: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(20), default=DriveStatus.queued, index=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    pipeline_version: Mapped[str | None] = mapped_column(String(20), nullable=True)
    duration_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    # Plain sentences for the user, e.g. that the declared ABS spec does not fit the data.
    warnings: Mapped[list[str] | None] = mapped_column(JSON, nullable=True)
    # Wheel -> when (s into the drive) its mean resonance over 2 min of driving first sat too
    # far below the other wheels' (`app.pipeline.judgement.recent_relative_lows`; {}: none
    # did), for the verdicts without a calibration, which never read a track. NULL: processed
    # before that test existed (pipeline < 1.2.0), judged on its mean alone until reprocessed.
    recent_relative_lows: Mapped[dict[str, float] | None] = mapped_column(JSON, nullable=True)
    # The calibration whose tooth errors the last processing started from, if any.
    tooth_error_calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL"), nullable=True
    )
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    # The claim token: raised by every claim, reprocess and re-queue, and never reset (attempts
    # is reset by a reprocess). Only the worker holding the current generation may write.
    claim_generation: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    queued_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)

    wheels: Mapped[list[DriveWheel]] = relationship(
        back_populates="drive",
        lazy="raise",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="DriveWheel.wheel",
    )


class DriveWheel(Base):
    """One wheel of a drive: its raw events (to reprocess any time) and, once processed, its
    results (small, in the row) and its corrected speed (in the blob store)."""

    __tablename__ = "drive_wheel"
    __table_args__ = (UniqueConstraint("drive_id", "wheel"), {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    drive_id: Mapped[int] = mapped_column(ForeignKey("drive.id", ondelete="CASCADE"), index=True)
    wheel: Mapped[str] = mapped_column(String(2))
    events: Mapped[int] = mapped_column(Integer)
    raw_kind: Mapped[str] = mapped_column(String(10))  # "counter" or "time_s"
    valid_fraction: Mapped[float | None] = mapped_column(Float, nullable=True)
    resonance_hz_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    resonance_hz_std: Mapped[float | None] = mapped_column(Float, nullable=True)
    dropped: Mapped[list[dict[str, Any]] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    # The tooth count the data itself shows (app.pipeline.speccheck), and the windows whose
    # fitted peak was a narrow line rather than a tire.
    pattern_teeth: Mapped[int | None] = mapped_column(Integer, nullable=True)
    line_estimates: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # The raw events and the corrected speed at 240 Hz, packed in the blob store
    # (`app.drives.storage.WheelBlobs`) under these content keys; a wheel shares a blob with
    # any other whose content is the same.
    raw_key: Mapped[str | None] = mapped_column(String(100), nullable=True, index=True)
    uniform_key: Mapped[str | None] = mapped_column(String(100), nullable=True, index=True)
    # The blobs come last, in this order (migrations 0003, 0012): SQLite walks every blob stored
    # before a column it reads. All are deferred: listing drives must not load megabytes.
    results: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)
    # Rows stored before the blob store held the speed and the raw events here (.npz), until
    # `python -m app migrate` moves them out; new rows leave both empty.
    uniform: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)
    raw: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)

    drive: Mapped[Drive] = relationship(back_populates="wheels", lazy="raise")
