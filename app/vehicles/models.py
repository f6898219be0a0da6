from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, CheckConstraint, DateTime, Float, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow
from app.pipeline.vehicle import DEFAULT_ROLLING_RADIUS_M, rolling_radius_from_tire


class Vehicle(Base):
    """A test vehicle and its ABS sensor (Table 5.2).

    The active calibration is not a column here: it is the vehicle's latest
    `CalibrationActivation`, so activating one appends a row and changes nothing.
    """

    __tablename__ = "vehicle"
    __table_args__ = (
        CheckConstraint("teeth >= 2", name="teeth_min"),
        CheckConstraint("clock_period_s > 0", name="clock_positive"),
        CheckConstraint("counter_bits BETWEEN 2 AND 62", name="counter_bits_range"),
        CheckConstraint("rolling_radius_m > 0", name="rolling_radius_positive"),
        # Ids are never reused: calibrations and logs refer to vehicles and drives by id.
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    teeth: Mapped[int] = mapped_column(Integer)
    clock_period_s: Mapped[float] = mapped_column(Float)
    counter_bits: Mapped[int] = mapped_column(Integer, default=16)
    tire: Mapped[str | None] = mapped_column(String(200), nullable=True)
    nominal_pressure_kpa: Mapped[float | None] = mapped_column(Float, nullable=True)
    # None: taken from the tire size, else a default (app.pipeline.vehicle).
    rolling_radius_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    # Which of a logger's channels is which wheel (app.drives.channels); None: FL, FR, RL, RR.
    channel_map: Mapped[dict[str, str] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    # No relationship to the drives: a vehicle's drives (and calibrations) go with it by the
    # foreign keys' ON DELETE CASCADE, and the vehicles package knows nothing of drives.

    def effective_rolling_radius(self) -> tuple[float, str]:
        """The rolling radius speeds are converted with, and where it comes from."""
        if self.rolling_radius_m is not None:
            return self.rolling_radius_m, "set"
        from_tire = rolling_radius_from_tire(self.tire)
        if from_tire is not None:
            return from_tire, "tire size"
        return DEFAULT_ROLLING_RADIUS_M, "default"
