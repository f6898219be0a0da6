from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, ForeignKey, Integer, LargeBinary, String, UniqueConstraint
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
    # `DetectorState.to_arrays` as a compressed npz: some tens of kB, whatever the history.
    state: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    judged_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
