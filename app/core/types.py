"""Field types the API's schemas share."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import PlainSerializer, StringConstraints
from pydantic_core import PydanticCustomError


def _rfc3339_utc(value: datetime) -> str:
    # Stored times are naive UTC (app.core.db.utcnow, as_stored_time); RFC 3339 wants the zone.
    aware = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    return aware.isoformat().replace("+00:00", "Z")


# A time in a response: RFC 3339 `date-time` in UTC, e.g. "2026-12-05T07:30:00Z", as the
# OpenAPI schema says (a naive ISO string is not a valid `date-time`).
UtcDateTime = Annotated[datetime, PlainSerializer(_rfc3339_utc, return_type=str, when_used="json")]


def numbers_only(data: Any, names: tuple[str, ...]) -> Any:
    """For a model's `mode="before"` validator: JSON true is not 1 tooth, nor "48" 48 teeth,
    as the schema's `number`/`integer` say (pydantic's lax mode would take both). Lax mode
    stays for the rest: 384.0 is an integer to JSON Schema too. (A per-field validator would
    keep pydantic from writing the bounds into the schema as `minimum`/`maximum`.)"""
    if isinstance(data, dict):
        for name in names:
            if isinstance(data.get(name), bool | str):
                # The field in the context: a model's validator has no field location, and a
                # form names the field its own way (app/main.py's validation handler).
                raise PydanticCustomError(
                    "json_number", "{field} must be a JSON number", {"field": name}
                )
    return data


# Text a user types: any characters but NUL, which PostgreSQL's text cannot hold (and no person
# types); the schema says so, so that clients and fuzzers know.
NO_NUL = r"^[^\x00]*$"
Text = Annotated[str, StringConstraints(pattern=NO_NUL)]


def not_nullable(*names: str):
    """Schema edit (`json_schema_extra`): these optional fields of a PATCH may be left out,
    not set to null (they cannot be cleared)."""

    def edit(schema: dict[str, Any]) -> None:
        for name in names:
            prop = schema["properties"][name]
            options = [o for o in prop.pop("anyOf", []) if o.get("type") != "null"]
            if options:
                prop.update(options[0])
            prop.pop("default", None)

    return edit
