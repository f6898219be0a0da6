from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, DateTime, ForeignKey, Integer, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class DriveJudgement(Base):
    """The detector's state after a vehicle's drives since a calibration, up to and including
    one drive, judged under one set of detection settings (`DetectionConfig.key`).

    The rows of one (calibration, settings) form a chain in drive order (`position` 0, 1, ...):
    a vehicle's status is the verdict of its last row, and the next drive continues from it
    without reading any earlier track. A row is valid while the drives before it are still the
    vehicle's judged drives in that order, each as it was processed then (`drive_generation`,
    the drive's claim generation, changes with every reprocess); `app.judgements.service`
    checks that from metadata alone and judges again from the first row that is not.
    """

    __tablename__ = "drive_judgement"
    __table_args__ = (
        UniqueConstraint("calibration_id", "settings_key", "position"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    calibration_id: Mapped[int] = mapped_column(ForeignKey("calibration.id", ondelete="CASCADE"))
    settings_key: Mapped[str] = mapped_column(String(40))
    position: Mapped[int] = mapped_column(Integer)
    drive_id: Mapped[int] = mapped_column(ForeignKey("drive.id", ondelete="CASCADE"), index=True)
    drive_generation: Mapped[int] = mapped_column(Integer)
    # A digest of (drive id, generation) of this row and every row before it: equal to the
    # digest of the judged drives now, the whole chain up to here is valid, read from this row
    # alone (`app.judgements.service.prefix_digests`).
    prefix_digest: Mapped[str] = mapped_column(String(32))
    # `DetectorState.to_arrays` as a compressed npz: some tens of kB, whatever the history.
    state: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    judged_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class SingleJudgement(Base):
    """One drive judged on its own against a calibration, under one set of detection settings:
    the detector's state after that drive alone (for the drive tables) and each wheel's
    deviation from the calibration (for the fleet comparison, without reading any state).
    Valid while the drive is on the processing it was judged on (`drive_generation`)."""

    __tablename__ = "single_judgement"
    __table_args__ = (
        UniqueConstraint("drive_id", "calibration_id", "settings_key"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    calibration_id: Mapped[int] = mapped_column(ForeignKey("calibration.id", ondelete="CASCADE"))
    settings_key: Mapped[str] = mapped_column(String(40))
    drive_id: Mapped[int] = mapped_column(ForeignKey("drive.id", ondelete="CASCADE"))
    drive_generation: Mapped[int] = mapped_column(Integer)
    # wheel -> deviation from the calibration over the drive's recent driving (Hz) or null
    deviation_hz: Mapped[dict[str, float | None]] = mapped_column(JSON)
    state: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    judged_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class DetectionSettings(Base):
    """A record of the detector's settings (`DetectionConfig`'s tunable fields), immutable
    once made: a change is a new record. Which one judges a vehicle is its latest activation,
    else the fleet's latest (`vehicle_id` NULL), else the code's defaults."""

    __tablename__ = "detection_settings"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    note: Mapped[str | None] = mapped_column(String(500), nullable=True)
    values: Mapped[dict] = mapped_column(JSON)  # the fields set; the rest are the defaults
    settings_key: Mapped[str] = mapped_column(String(40))  # `DetectionConfig.key` when made
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class DetectionSettingsActivation(Base):
    __tablename__ = "detection_settings_activation"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    settings_id: Mapped[int] = mapped_column(
        ForeignKey("detection_settings.id", ondelete="CASCADE"), index=True
    )
    # NULL: the fleet's default; else this vehicle's own.
    vehicle_id: Mapped[int | None] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), nullable=True, index=True
    )
    activated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
