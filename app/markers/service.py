"""Marker use cases. Each write is one transaction with its audit record; what a marker must
hold beyond its fields' types is checked here, against its drive."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.core.db import Database
from app.core.errors import BadInputError, ConflictError, found
from app.drives import repository as drives
from app.markers import repository
from app.markers.models import PRESSURE, Marker

COLUMNS = ("t_s", "end_s", "kind", "text", "wheel", "pressure_kpa")
END_SLACK_S, END_SLACK_FRACTION = 5.0, 0.01


def create(*, db: Database, actor: Actor, drive_id: int, data: dict[str, Any]) -> Marker:
    with db.write_session() as session:
        drive = found(drives.get(session, drive_id), "drive", drive_id)
        marker = Marker(drive_id=drive_id, **_normalised(data))
        _check(session, marker, drive.duration_s)
        session.add(marker)
        session.flush()
        audit.record(
            session,
            actor,
            "marker.create",
            object_type="marker",
            object_id=marker.id,
            vehicle_id=drive.vehicle_id,
            details={"drive_id": drive_id} | {k: getattr(marker, k) for k in COLUMNS},
        )
    return marker


def list_of_drive(
    *, db: Database, drive_id: int, limit: int | None, offset: int
) -> tuple[Sequence[Marker], int]:
    with db.read_session() as session:
        found(drives.get(session, drive_id), "drive", drive_id)
        return repository.of_drive(session, drive_id, limit=limit, offset=offset)


def update(*, db: Database, actor: Actor, marker_id: int, changes: dict[str, Any]) -> Marker:
    for required in ("t_s", "kind"):
        if required in changes and changes[required] is None:
            raise BadInputError(f"{required} cannot be cleared")
    with db.write_session() as session:
        marker = found(repository.get(session, marker_id), "marker", marker_id)
        drive = found(drives.get(session, marker.drive_id), "drive", marker.drive_id)
        before = {k: getattr(marker, k) for k in COLUMNS}
        for key, value in _normalised(changes).items():
            setattr(marker, key, value)
        _check(session, marker, drive.duration_s)
        after = {k: getattr(marker, k) for k in COLUMNS}
        if changed := audit.changes(before, after):
            audit.record(
                session,
                actor,
                "marker.update",
                object_type="marker",
                object_id=marker_id,
                vehicle_id=drive.vehicle_id,
                details=changed,
            )
    return marker


def delete(*, db: Database, actor: Actor, marker_id: int) -> None:
    with db.write_session() as session:
        marker = found(repository.get(session, marker_id), "marker", marker_id)
        drive = found(drives.get(session, marker.drive_id), "drive", marker.drive_id)
        audit.record(
            session,
            actor,
            "marker.delete",
            object_type="marker",
            object_id=marker_id,
            vehicle_id=drive.vehicle_id,
            details={"drive_id": marker.drive_id} | {k: getattr(marker, k) for k in COLUMNS},
        )
        session.delete(marker)


def _normalised(data: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in data.items() if k in COLUMNS}
    if isinstance(out.get("kind"), str):
        out["kind"] = out["kind"].strip().lower()
        if not out["kind"]:
            raise BadInputError("kind must not be blank")
    if isinstance(out.get("text"), str):
        out["text"] = out["text"].strip() or None
    return out


def _check(session: Session, marker: Marker, duration_s: float | None) -> None:
    """The rules across fields, each refusal naming the field."""
    if marker.end_s is not None and marker.end_s < marker.t_s:
        raise BadInputError(f"end_s ({marker.end_s} s) must not be before t_s ({marker.t_s} s)")
    if duration_s is not None and math.isfinite(duration_s):
        # The log ends at the last tooth event, a little before the car stops and the gauge
        # is read: a few seconds past it are the drive's end; far past it, a mistake (ms?).
        last_s = max(marker.t_s, marker.end_s or 0.0)
        if last_s > duration_s + max(END_SLACK_S, END_SLACK_FRACTION * duration_s):
            raise BadInputError(
                f"t_s/end_s: {last_s} s is past the end of the drive ({duration_s:.1f} s)"
            )
    if marker.kind == PRESSURE:
        missing = [k for k in ("wheel", "pressure_kpa") if getattr(marker, k) is None]
        if missing:
            raise BadInputError(f"a pressure event needs {' and '.join(missing)}")
        if marker.end_s is not None:
            raise BadInputError(
                "end_s: a pressure event is an instant; a valve open from 120 s to 130 s is "
                "two events, at the pressures before and after"
            )
        clash = repository.pressure_event_at(
            session, marker.drive_id, str(marker.wheel), marker.t_s, other_than=marker.id
        )
        if clash is not None:
            raise ConflictError(
                f"marker {clash.id} is already a pressure event of {marker.wheel} at "
                f"{marker.t_s} s; change that one"
            )
    elif marker.pressure_kpa is not None:
        raise BadInputError(f'pressure_kpa belongs to a marker of kind "{PRESSURE}" only')
