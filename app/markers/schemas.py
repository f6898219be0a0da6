from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.core.types import Text, UtcDateTime, not_nullable, numbers_only
from app.markers.models import KIND_MAX_CHARS, SUGGESTED_KINDS, TEXT_MAX_CHARS
from app.pipeline.vehicle import WheelName

Seconds = Annotated[float, Field(ge=0, le=1e7, description="seconds into the drive")]
Kind = Annotated[
    Text,
    Field(
        min_length=1,
        max_length=KIND_MAX_CHARS,
        description=f"free text; suggested: {', '.join(SUGGESTED_KINDS)}. "
        '"pressure" is a pressure event: `wheel` and `pressure_kpa` from `t_s` on',
    ),
]
MarkerText = Annotated[Text, Field(max_length=TEXT_MAX_CHARS)]
Kpa = Annotated[float, Field(gt=0, lt=2000)]
FIELDS = ("t_s", "end_s", "pressure_kpa")


class MarkerCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    t_s: Seconds
    end_s: Seconds | None = Field(default=None, description="the end of a stretch (>= t_s)")
    kind: Kind
    text: MarkerText | None = None
    wheel: WheelName | None = None
    pressure_kpa: Kpa | None = None

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, FIELDS)


class MarkerUpdate(BaseModel):
    """What a PATCH may change; omitted fields stay, null clears (t_s and kind cannot be
    cleared)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=not_nullable("t_s", "kind"))

    t_s: Seconds | None = None
    end_s: Seconds | None = None
    kind: Kind | None = None
    text: MarkerText | None = None
    wheel: WheelName | None = None
    pressure_kpa: Kpa | None = None

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, FIELDS)


class MarkerRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    drive_id: int
    t_s: float
    end_s: float | None
    kind: str
    text: str | None
    wheel: str | None
    pressure_kpa: float | None
    created_at: UtcDateTime
