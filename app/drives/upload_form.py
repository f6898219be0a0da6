"""The upload form's text fields (label, started_at, pressures_kpa, channel_map): what the
schema says of them, and their checks, each refusal naming the field."""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from pydantic import TypeAdapter, ValidationError

from app.core.errors import BadInputError
from app.core.types import NO_NUL
from app.drives.models import LABEL_MAX_CHARS
from app.drives.receive import FILE_FIELD, UploadForm
from app.drives.service import check_pressures
from app.vehicles.channels import check_channel_map

# Four wheels with before/after are ~100 characters; anything much longer is not pressures.
MAX_PRESSURES_CHARS = 2000
MAX_CHANNEL_MAP_CHARS = 2000

SCHEMA = {
    "type": "object",
    "required": [FILE_FIELD],
    "properties": {
        FILE_FIELD: {
            "type": "string",
            "format": "binary",
            "description": "CSV (plain, gzip, bzip2 or zstd), Parquet or MDF (3.x, 4.x) "
            "drive log (the format is read from the content)",
        },
        "label": {"type": "string", "maxLength": LABEL_MAX_CHARS, "pattern": NO_NUL},
        "started_at": {
            "type": "string",
            "format": "date-time",
            "description": "when the drive started; with a zone it is stored in UTC",
        },
        "pressures_kpa": {
            "type": "string",
            "maxLength": MAX_PRESSURES_CHARS,
            "pattern": NO_NUL,
            "description": 'JSON, e.g. {"FL": 230} or {"FL": {"before": 230, "after": 205}}',
        },
        "channel_map": {
            "type": "string",
            "maxLength": MAX_CHANNEL_MAP_CHARS,
            "pattern": NO_NUL,
            "description": 'JSON, e.g. {"FL": ".*_FL$"}: this file\'s channels instead of the '
            "vehicle's channel_map",
        },
    },
}

_DATETIME = TypeAdapter(datetime)


@dataclass(frozen=True)
class UploadFields:
    label: str | None
    started_at: datetime | None
    pressures_kpa: dict[str, Any] | None
    channel_map: dict[str, str] | None

    @classmethod
    def parse(cls, form: UploadForm) -> UploadFields:
        """The text fields, validated as `SCHEMA` says; errors name the field."""
        unknown = sorted(set(form.fields) - set(SCHEMA["properties"]))
        if unknown:
            raise BadInputError(f"unknown form field {unknown[0][:40]!r}")
        for name, value in form.fields.items():
            if "\x00" in value:  # PostgreSQL's text cannot hold it, and nobody types it
                raise BadInputError(f"{name}: must not contain NUL characters")
        if form.file is None:
            raise BadInputError("file: a file part is required (CSV, Parquet or MDF)")
        label = form.fields.get("label")
        if label is not None and len(label) > LABEL_MAX_CHARS:
            raise BadInputError(f"label: at most {LABEL_MAX_CHARS} characters")
        pressures = json_field(
            form.fields.get("pressures_kpa"), "pressures_kpa", MAX_PRESSURES_CHARS, '{"FL": 230}'
        )
        channels = json_field(
            form.fields.get("channel_map"), "channel_map", MAX_CHANNEL_MAP_CHARS, '{"FL": ".*_FL$"}'
        )
        return cls(
            label=(label or "").strip() or None,
            started_at=_started_at(form.fields.get("started_at", "")),
            pressures_kpa=check_pressures(pressures),
            channel_map=None if channels is None else check_channel_map(channels),
        )


def json_field(text: str | None, name: str, max_chars: int, example: str) -> Any:
    """A form field holding JSON; None when it is absent or blank."""
    if text is None or not text.strip():
        return None
    if len(text) > max_chars:
        raise BadInputError(f"{name} is longer than {max_chars} characters")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInputError(
            f"{name} is not valid JSON: {exc.msg} at column {exc.colno} (e.g. {example})"
        ) from None
    except RecursionError:
        raise BadInputError(f"{name} is nested too deeply") from None


def _started_at(text: str) -> datetime | None:
    if not text.strip():
        return None
    try:
        return _DATETIME.validate_python(text.strip())
    except ValidationError:
        raise BadInputError(
            "started_at: not a date-time (e.g. 2026-12-05T07:30:00+01:00)"
        ) from None
