from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response, status
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt

from app.auth.deps import Admin, Viewer
from app.core.db import MAX_ID
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id
from app.core.types import Text, UtcDateTime
from app.judgements import settings
from app.judgements.models import DetectionSettings

router = APIRouter(tags=["detection settings"])


class SettingsCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    values: dict[str, StrictInt | StrictFloat | StrictBool] = Field(
        default_factory=dict,
        description="the settings that differ from the defaults: " + ", ".join(settings.TUNABLE),
    )
    note: Text | None = Field(default=None, max_length=500)


class SettingsActivate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    vehicle_id: int | None = Field(
        default=None, ge=1, le=MAX_ID, description="one vehicle; left out: the fleet's default"
    )


class SettingsRead(BaseModel):
    id: int
    note: str | None
    values: dict[str, Any] = Field(description="every tunable setting, the defaults included")
    settings_key: str = Field(description="names the settings in the stored judgements")
    created_at: UtcDateTime
    active_for: list[int | None] = Field(
        default_factory=list, description="where it is active now: vehicle ids, null the fleet"
    )


class Activated(BaseModel):
    settings_id: int
    vehicle_id: int | None
    rejudging_vehicles: int = Field(description="vehicles whose judgements are redone now")


def _read(record: DetectionSettings, active_for: list[int | None]) -> SettingsRead:
    config = settings.config_of(record.values)
    return SettingsRead(
        id=record.id,
        note=record.note,
        values=settings.as_dict(config),
        settings_key=config.key,  # what the judgements are stored under
        created_at=record.created_at,
        active_for=active_for,
    )


@router.get(
    "/api/detection-settings",
    response_model=list[SettingsRead],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_settings(
    ctx: Context, response: Response, page: DefaultPaging, _: Viewer
) -> list[SettingsRead]:
    """The detector's settings records, newest first, each with where it is active. A vehicle
    is judged under its own activation, else the fleet's, else the code's defaults."""
    found, total = settings.list_all(db=ctx.db, limit=page.limit, offset=page.offset)
    response.headers["X-Total-Count"] = str(total)
    return [_read(r, where) for r, where in found]


@router.post(
    "/api/detection-settings", status_code=status.HTTP_201_CREATED, response_model=SettingsRead
)
def create_settings(data: SettingsCreate, ctx: Context, actor: Admin) -> SettingsRead:
    """A new record (records never change); it judges nothing until activated."""
    record = settings.create(db=ctx.db, actor=actor, values=data.values, note=data.note)
    return _read(record, [])


@router.post("/api/detection-settings/{settings_id}/activate", response_model=Activated)
def activate_settings(
    settings_id: Id, data: SettingsActivate, ctx: Context, actor: Admin
) -> Activated:
    """Judge the fleet (or one vehicle) under this record from now on; the stored judgements
    of the vehicles it changes are redone by the workers, nothing is reprocessed."""
    affected = settings.activate(
        db=ctx.db, actor=actor, settings_id=settings_id, vehicle_id=data.vehicle_id
    )
    for vehicle_id in affected:
        ctx.queue.rejudge(vehicle_id)
    return Activated(
        settings_id=settings_id, vehicle_id=data.vehicle_id, rejudging_vehicles=len(affected)
    )
