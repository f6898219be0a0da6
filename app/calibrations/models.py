from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import JSON, DateTime, Float, ForeignKey, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow
from app.pipeline.nominal import Nominal

if TYPE_CHECKING:  # its module loads scipy.signal and numba: only where priors are built
    from app.pipeline.tooth_errors import ToothErrorPrior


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
    rolling back adds a row and the history of what was active when stays."""

    __tablename__ = "calibration_activation"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicle.id", ondelete="CASCADE"), index=True
    )
    calibration_id: Mapped[int] = mapped_column(ForeignKey("calibration.id", ondelete="CASCADE"))
    activated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
