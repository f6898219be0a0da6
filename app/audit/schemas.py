from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.audit.models import AuditEvent
from app.core.types import UtcDateTime


class AuditEventRead(BaseModel):
    id: int
    at: UtcDateTime
    actor_name: str = Field(description="who (for a failed login: the name that was tried)")
    actor_user_id: int | None
    actor_role: str | None
    via: str = Field(description="session, token, bootstrap, password (a login), cli or system")
    token_id: int | None
    address: str | None = Field(description="the client's address; only in /api/audit")
    action: str = Field(description='e.g. "drive.upload", "vehicle.update", "auth.login_failed"')
    object_type: str | None
    object_id: int | None
    vehicle_id: int | None
    details: dict[str, Any] | None = Field(
        description="what changed, as {field: [before, after]}, or what was created"
    )

    @classmethod
    def of(cls, event: AuditEvent, *, with_address: bool = True) -> AuditEventRead:
        return cls(
            id=event.id,
            at=event.at,
            actor_name=event.actor_name,
            actor_user_id=event.actor_user_id,
            actor_role=event.actor_role,
            via=event.via,
            token_id=event.token_id,
            address=event.address if with_address else None,
            action=event.action,
            object_type=event.object_type,
            object_id=event.object_id,
            vehicle_id=event.vehicle_id,
            details=event.details,
        )
