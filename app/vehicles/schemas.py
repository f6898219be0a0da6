from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field


class VehicleCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200)
    teeth: int = Field(ge=2, le=1000, description="Teeth on the ABS ring (Table 5.2: 48 or 43)")
    clock_period_s: float = Field(gt=0, le=1.0, description="ABS counter clock period, seconds")
    counter_bits: int = Field(default=16, ge=2, le=62)
    tire: str | None = Field(default=None, max_length=200)
    nominal_pressure_kpa: float | None = Field(default=None, gt=0, le=2000)


class VehicleUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(default=None, min_length=1, max_length=200)
    teeth: int | None = Field(default=None, ge=2, le=1000)
    clock_period_s: float | None = Field(default=None, gt=0, le=1.0)
    counter_bits: int | None = Field(default=None, ge=2, le=62)
    tire: str | None = Field(default=None, max_length=200)
    nominal_pressure_kpa: float | None = Field(default=None, gt=0, le=2000)


class VehicleRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    teeth: int
    clock_period_s: float
    counter_bits: int
    tire: str | None
    nominal_pressure_kpa: float | None
    created_at: datetime
