"""Campaigns (named sets of drives, judged against their truth) and the test procedures they
are judged by. Procedures are rows, not code: a team adds its own without a release."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow

NAME_MAX_CHARS = 200
DEFAULT_LOSS_THRESHOLD_PCT = 10.0


class Campaign(Base):
    __tablename__ = "campaign"
    __table_args__ = (
        UniqueConstraint("name"),
        CheckConstraint(
            "loss_threshold_pct > 0 AND loss_threshold_pct < 100", name="threshold_a_percentage"
        ),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS))
    description: Mapped[str | None] = mapped_column(Text, nullable=True)
    # Below this true loss a tire counts as nominal: a warning on it is a false warning.
    loss_threshold_pct: Mapped[float] = mapped_column(
        Float, default=DEFAULT_LOSS_THRESHOLD_PCT, server_default="10"
    )
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class CampaignDrive(Base):
    """A drive's membership of a campaign (a drive may be in several)."""

    __tablename__ = "campaign_drive"

    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaign.id", ondelete="CASCADE"), primary_key=True
    )
    drive_id: Mapped[int] = mapped_column(
        ForeignKey("drive.id", ondelete="CASCADE"), primary_key=True, index=True
    )
    added_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class TestProcedure(Base):
    """`tires_min`..`tires_max` tires at least `loss_pct` below nominal, each warned within
    `time_limit_s` of driving between `speed_min_kmh` and `speed_max_kmh`."""

    __tablename__ = "test_procedure"
    __table_args__ = (
        UniqueConstraint("name"),
        CheckConstraint("loss_pct > 0 AND loss_pct < 100", name="loss_a_percentage"),
        CheckConstraint(
            "tires_min >= 1 AND tires_min <= tires_max AND tires_max <= 4", name="tires"
        ),
        CheckConstraint("time_limit_s > 0", name="time_limit_positive"),
        CheckConstraint("speed_min_kmh >= 0 AND speed_min_kmh < speed_max_kmh", name="speed_band"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS))
    description: Mapped[str | None] = mapped_column(Text, nullable=True)
    loss_pct: Mapped[float] = mapped_column(Float)
    tires_min: Mapped[int] = mapped_column(Integer)
    tires_max: Mapped[int] = mapped_column(Integer)
    time_limit_s: Mapped[float] = mapped_column(Float)
    speed_min_kmh: Mapped[float] = mapped_column(Float)
    speed_max_kmh: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
