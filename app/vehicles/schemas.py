from __future__ import annotations

from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    WithJsonSchema,
    model_validator,
)

from app.core.types import NO_NUL, Text, UtcDateTime, not_nullable, numbers_only
from app.pipeline.vehicle import WheelName
from app.vehicles.channels import DEFAULT_CHANNEL_MAP, MAX_PATTERN_CHARS, pattern_problem
from app.vehicles.models import Vehicle

# What an ABS unit can be. Rings have 29-100 teeth (magnetic encoders up to ~100 pole pairs);
# ECU timers tick at 1-40 MHz, loggers' time stamps down to 1 kHz; counters are 8-32 bits.
# Beyond these a value is a typo (a clock of 0.4 instead of 0.4e-6), and an implausible spec
# makes a tiny file span years of time.
MIN_TEETH, MAX_TEETH = 8, 500
MIN_CLOCK_PERIOD_S, MAX_CLOCK_PERIOD_S = 1e-9, 1e-3
MIN_COUNTER_BITS, MAX_COUNTER_BITS = 8, 32


# Trimmed, and not empty once trimmed: "  " is no name. The pattern says the same to clients
# (a character that is neither whitespace, as str.strip sees it, nor NUL).
NAME_PATTERN = r"^[^\x00]*[^\x00\s][^\x00]*$"


def _name(value: str) -> str:
    if "\x00" in value:
        raise ValueError("must not contain NUL characters")
    if not value.strip():
        raise ValueError("must not be empty or only spaces")
    return value.strip()


VehicleName = Annotated[
    str,
    # Limits on the name as sent (what the schema says), then trimmed; `_name` is the pattern,
    # with messages a person can read.
    StringConstraints(max_length=200),
    AfterValidator(_name),
    WithJsonSchema({"type": "string", "maxLength": 200, "pattern": NAME_PATTERN}),
]


def _pattern(value: str) -> str:
    if "\x00" in value:  # the schema's pattern says so; no channel name holds one
        raise ValueError("must not contain NUL characters")
    if (problem := pattern_problem(value)) is not None:
        raise ValueError(problem)
    return value


ChannelPattern = Annotated[
    str,
    StringConstraints(min_length=1, max_length=MAX_PATTERN_CHARS),
    AfterValidator(_pattern),
    WithJsonSchema(
        {
            "type": "string",
            "minLength": 1,
            "maxLength": MAX_PATTERN_CHARS,
            "pattern": NO_NUL,
            # Not "format": "regex": JSON Schema means ECMA 262's dialect, these are Python's.
            "description": "a channel name, or a Python regular expression matching one",
        }
    ),
]
CHANNEL_MAP_DESCRIPTION = (
    "Which channel of a logger's file is which wheel: a channel name, or a regular expression "
    'matching exactly one, e.g. {"FL": ".*_FL$"}; omitted wheels are not read. Default: '
    "channels named FL, FR, RL, RR"
)


NUMERIC_FIELDS = (
    "teeth",
    "clock_period_s",
    "counter_bits",
    "nominal_pressure_kpa",
    "rolling_radius_m",
)


class VehicleCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, NUMERIC_FIELDS)

    name: VehicleName
    teeth: int = Field(
        ge=MIN_TEETH, le=MAX_TEETH, description="Teeth on the ABS ring (Table 5.2: 48 or 43)"
    )
    clock_period_s: float = Field(
        ge=MIN_CLOCK_PERIOD_S, le=MAX_CLOCK_PERIOD_S, description="ABS counter clock period, s"
    )
    counter_bits: int = Field(default=16, ge=MIN_COUNTER_BITS, le=MAX_COUNTER_BITS)
    tire: Text | None = Field(default=None, max_length=200)
    nominal_pressure_kpa: float | None = Field(default=None, gt=0, le=2000)
    rolling_radius_m: float | None = Field(
        default=None,
        gt=0.1,
        le=1.0,
        description="Dynamic rolling radius, m; omitted: from the tire size, else 0.31 m",
    )
    channel_map: dict[WheelName, ChannelPattern] | None = Field(
        default=None, min_length=1, description=CHANNEL_MAP_DESCRIPTION
    )


class VehicleUpdate(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra=not_nullable("name", "teeth", "clock_period_s", "counter_bits"),
    )

    name: VehicleName | None = None
    teeth: int | None = Field(default=None, ge=MIN_TEETH, le=MAX_TEETH)
    clock_period_s: float | None = Field(default=None, ge=MIN_CLOCK_PERIOD_S, le=MAX_CLOCK_PERIOD_S)
    counter_bits: int | None = Field(default=None, ge=MIN_COUNTER_BITS, le=MAX_COUNTER_BITS)
    tire: Text | None = Field(default=None, max_length=200)
    nominal_pressure_kpa: float | None = Field(default=None, gt=0, le=2000)
    rolling_radius_m: float | None = Field(default=None, gt=0.1, le=1.0)
    channel_map: dict[WheelName, ChannelPattern] | None = Field(
        default=None, min_length=1, description=CHANNEL_MAP_DESCRIPTION + "; null: the default"
    )

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, NUMERIC_FIELDS)

    @model_validator(mode="after")
    def _required_stay_set(self) -> VehicleUpdate:
        # Left out means "unchanged"; null would mean "none", which these cannot be.
        for name in ("name", "teeth", "clock_period_s", "counter_bits"):
            if name in self.model_fields_set and getattr(self, name) is None:
                raise ValueError(f"{name} cannot be null (leave it out to keep it)")
        return self


class VehicleRead(BaseModel):
    id: int
    name: str
    teeth: int
    clock_period_s: float
    counter_bits: int
    tire: str | None
    nominal_pressure_kpa: float | None
    rolling_radius_m: float | None = Field(description="As set; None when not set")
    effective_rolling_radius_m: float = Field(description="What speeds in km/h are computed with")
    rolling_radius_source: str = Field(description='"set", "tire size" or "default"')
    channel_map: dict[str, str] = Field(description="The map uploads are read with")
    created_at: UtcDateTime

    @classmethod
    def of(cls, vehicle: Vehicle) -> VehicleRead:
        radius, source = vehicle.effective_rolling_radius()
        return cls(
            id=vehicle.id,
            name=vehicle.name,
            teeth=vehicle.teeth,
            clock_period_s=vehicle.clock_period_s,
            counter_bits=vehicle.counter_bits,
            tire=vehicle.tire,
            nominal_pressure_kpa=vehicle.nominal_pressure_kpa,
            rolling_radius_m=vehicle.rolling_radius_m,
            effective_rolling_radius_m=radius,
            rolling_radius_source=source,
            channel_map=vehicle.channel_map or DEFAULT_CHANNEL_MAP,
            created_at=vehicle.created_at,
        )
