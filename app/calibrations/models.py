from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import JSON, DateTime, Float, ForeignKey, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow
from app.pipeline.nominal import Nominal

if TYPE_CHECKING:  # its module loads scipy.signal and numba: only where priors are built
    from app.pipeline.tooth_errors import ToothErrorPrior


class CalibrationOrigin(StrEnum):
    manual = "manual"
    auto = "auto"
    swap = "swap"


class Calibration(Base):
    """What a vehicle's tires and rings looked like at nominal pressure, learned from drives.

    A record is never changed after it is made: it keeps what it was learned from (`sources`, a
    snapshot of each drive as it was then, so the record still says so after a drive is
    deleted), the ABS spec and rolling radius it was learned with, and what it learned
    (the `Nominal` of `app.pipeline.nominal`, and each wheel's pooled tooth errors). Read
    and write those two through `learned_nominal`, `tooth_error_priors` and `learned`, never
    through the JSON columns' keys.
    """

    __tablename__ = "calibration"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    note: Mapped[str | None] = mapped_column(Text, nullable=True)
    drive_ids: Mapped[list[int]] = mapped_column(JSON)
    sources: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    teeth: Mapped[int] = mapped_column(Integer)
    clock_period_s: Mapped[float] = mapped_column(Float)
    rolling_radius_m: Mapped[float] = mapped_column(Float)
    pipeline_version: Mapped[str] = mapped_column(String(20))
    nominal: Mapped[dict[str, Any]] = mapped_column(JSON)
    # wheel -> {"tooth_errors_rad": [...], "tooth_error_std_rad": [...]}
    tooth_errors: Mapped[dict[str, Any]] = mapped_column(JSON)
    # Where it came from: an engineer's choice of drives, learned by itself after a reset or a
    # tire change ("auto", `evidence` says what started it), or a swap applied ("swap").
    source: Mapped[str] = mapped_column(String(10), default=CalibrationOrigin.manual)
    evidence: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)

    def learned_nominal(self) -> Nominal:
        return Nominal.from_dict(self.nominal)

    def tooth_error_priors(self) -> dict[str, ToothErrorPrior]:
        """Each wheel's pooled tooth errors, in the numbering of the drives they came from."""
        from app.pipeline.tooth_errors import ToothErrorPrior

        return {
            wheel: ToothErrorPrior(
                np.asarray(entry["tooth_errors_rad"], dtype=np.float64),
                np.asarray(entry["tooth_error_std_rad"], dtype=np.float64),
            )
            for wheel, entry in self.tooth_errors.items()
        }

    def learned(self, nominal: Nominal, tooth_errors: dict[str, ToothErrorPrior]) -> None:
        """Store what the record learned (once, before it is added)."""
        self.nominal = nominal.to_dict()
        self.tooth_errors = {
            wheel: {
                "tooth_errors_rad": [float(x) for x in prior.tooth_errors_rad],
                "tooth_error_std_rad": [float(x) for x in prior.tooth_error_std_rad],
            }
            for wheel, prior in tooth_errors.items()
        }


class CalibrationActivation(Base):
    """Append-only: the vehicle's active calibration is the one of its latest activation, so
    rolling back adds a row and the history of what was active when stays. An activation of
    no calibration (`calibration_id` None) is a vehicle learning its tires anew: nothing
    judges against the old ones."""

    __tablename__ = "calibration_activation"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="CASCADE"), nullable=True
    )
    activated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class VehicleLearning(Base):
    """A vehicle learning its tires by itself (a reset, a tire change): the drives recorded
    from `since` on are learned from until the calibration's criteria hold, then the record
    it learned (`calibration_id`) ends it. The worker keeps `driving_s` (the progress),
    `drive_ids` (what it would learn from) and `refusal` (why it will not finish yet) up to
    date; a status reads them, it never learns itself."""

    __tablename__ = "vehicle_learning"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    reason: Mapped[str] = mapped_column(String(20))  # "reset", or the change that started it
    note: Mapped[str | None] = mapped_column(Text, nullable=True)
    evidence: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    started_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    since: Mapped[datetime] = mapped_column(DateTime)
    driving_s: Mapped[float] = mapped_column(Float, default=0.0)
    drive_ids: Mapped[list[int]] = mapped_column(JSON, default=list)
    refusal: Mapped[str | None] = mapped_column(Text, nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL"), nullable=True
    )


class VehicleChange(Base):
    """What a drive showed changed since the calibration it was judged against (a wheel
    swap, new tires), and what became of it: a swap is proposed until an engineer applies
    (a new record, source "swap") or dismisses it; new tires start learning at once."""

    __tablename__ = "vehicle_change"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    # The record it was found against (None: a reset of a vehicle with none active).
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="CASCADE"), nullable=True
    )
    drive_id: Mapped[int | None] = mapped_column(
        ForeignKey("drive.id", ondelete="SET NULL"), nullable=True
    )
    kind: Mapped[str] = mapped_column(String(20))
    name: Mapped[str | None] = mapped_column(String(60), nullable=True)
    permutation: Mapped[dict[str, str] | None] = mapped_column(JSON, nullable=True)
    evidence: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(10))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    decided_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    result_calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL"), nullable=True
    )


class DriveChangeScan(Base):
    """A drive looked at for changes against a calibration, on one processing of it: each is
    looked at once, so a new drive costs what one drive costs."""

    __tablename__ = "drive_change_scan"

    drive_id: Mapped[int] = mapped_column(
        ForeignKey("drive.id", ondelete="CASCADE"), primary_key=True
    )
    calibration_id: Mapped[int] = mapped_column(
        ForeignKey("calibration.id", ondelete="CASCADE"), primary_key=True
    )
    drive_generation: Mapped[int] = mapped_column(Integer)
