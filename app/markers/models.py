"""Markers on a drive's timeline: notes ("gravel", "trailer attached") and pressure events, the
truth a campaign judges the product against (`app.pipeline.truth`)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, DateTime, Float, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow

PRESSURE = "pressure"  # the kind of a pressure event: a wheel's pressure from t_s on
LOGGER = "logger"  # a marker the logger wrote into the file (MDF 4 event blocks)
SUGGESTED_KINDS = (PRESSURE, "note", "road", "load", "weather", LOGGER)
KIND_MAX_CHARS = 40
TEXT_MAX_CHARS = 500


class Marker(Base):
    __tablename__ = "marker"
    __table_args__ = (
        CheckConstraint("end_s IS NULL OR end_s >= t_s", name="ends_after_start"),
        CheckConstraint(
            f"kind != '{PRESSURE}' OR (wheel IS NOT NULL AND pressure_kpa IS NOT NULL"
            " AND end_s IS NULL)",
            name="pressure_event_complete",
        ),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    drive_id: Mapped[int] = mapped_column(ForeignKey("drive.id", ondelete="CASCADE"), index=True)
    t_s: Mapped[float] = mapped_column(Float)  # seconds into the drive
    end_s: Mapped[float | None] = mapped_column(Float, nullable=True)  # a stretch, not an instant
    kind: Mapped[str] = mapped_column(String(KIND_MAX_CHARS))
    text: Mapped[str | None] = mapped_column(String(TEXT_MAX_CHARS), nullable=True)
    wheel: Mapped[str | None] = mapped_column(String(2), nullable=True)
    pressure_kpa: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
