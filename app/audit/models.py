from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, DateTime, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class AuditEvent(Base):
    """One change, or one login attempt. Append-only: the migration adds triggers that refuse
    UPDATE and DELETE (and TRUNCATE on PostgreSQL), so not even a bug here can rewrite history.
    No foreign keys: an event outlives the vehicle or drive it is about."""

    __tablename__ = "audit_event"
    __table_args__ = (
        Index("ix_audit_event_object", "object_type", "object_id"),
        Index("ix_audit_event_action_at", "action", "at"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, index=True)
    # Who: the name as it was (also for a failed login: the name that was tried).
    actor_name: Mapped[str] = mapped_column(String(64))
    actor_user_id: Mapped[int | None] = mapped_column(Integer, nullable=True, index=True)
    actor_role: Mapped[str | None] = mapped_column(String(16), nullable=True)
    via: Mapped[str] = mapped_column(String(16))
    token_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    address: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    # What: e.g. "drive.upload", on ("drive", 12); `vehicle_id` puts it in a vehicle's history.
    action: Mapped[str] = mapped_column(String(64))
    object_type: Mapped[str | None] = mapped_column(String(32), nullable=True)
    object_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    vehicle_id: Mapped[int | None] = mapped_column(Integer, nullable=True, index=True)
    # The change itself, e.g. {"teeth": [48, 50]} (before, after), or what was created.
    details: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
