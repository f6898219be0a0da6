from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, DateTime, Float, Integer, String
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.core.db import Base, utcnow


class Vehicle(Base):
    """A test vehicle and its ABS sensor (Table 5.2)."""

    __tablename__ = "vehicle"
    __table_args__ = (
        CheckConstraint("teeth >= 2", name="teeth_min"),
        CheckConstraint("clock_period_s > 0", name="clock_positive"),
        CheckConstraint("counter_bits BETWEEN 2 AND 62", name="counter_bits_range"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    teeth: Mapped[int] = mapped_column(Integer)
    clock_period_s: Mapped[float] = mapped_column(Float)
    counter_bits: Mapped[int] = mapped_column(Integer, default=16)
    tire: Mapped[str | None] = mapped_column(String(200), nullable=True)
    nominal_pressure_kpa: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)

    drives: Mapped[list["Drive"]] = relationship(  # noqa: F821, UP037
        back_populates="vehicle", lazy="raise", cascade="all, delete-orphan", passive_deletes=True
    )
