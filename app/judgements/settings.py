"""The detector's settings as records: versioned (a record never changes; a change is a new
one), audited, activated for the fleet or for one vehicle. A vehicle is judged under its own
latest activation, else the fleet's latest, else the code's defaults (`DetectionConfig()`,
no record: `settings_id` None). Every judgement is stored under its settings' key, so an
activation invalidates exactly the judgements it changes; the worker judges them again.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.core.db import Database
from app.core.errors import BadInputError, found
from app.judgements.models import DetectionSettings, DetectionSettingsActivation
from app.pipeline.detection import DetectionConfig

DEFAULTS = DetectionConfig()
# What a record may set: the tests' allowances, shifts, threshold and rules. Not the track's
# geometry (window, block, estimates per window): those follow the pipeline's tracking.
TUNABLE = (
    "common_drift_hz",
    "wheel_drift_hz",
    "absolute_shift_hz",
    "relative_shift_hz",
    "threshold",
    "max_step_sigma",
    "min_alarm_steps",
    "recent_s",
    "min_estimates",
    "radius_drift",
    "radius_shift",
    "min_speed_kmh",
    "fuse_radius",
    "recovered_fraction",
    "seasonal_rate_hz_per_day",
    "seasonal_cap_hz",
)


@dataclass(frozen=True)
class ActiveSettings:
    settings_id: int | None  # None: the code's defaults
    config: DetectionConfig


CODE_DEFAULTS = ActiveSettings(None, DEFAULTS)


def config_of(values: Mapping[str, Any]) -> DetectionConfig:
    """The settings a record's values give (the defaults for the rest); refusals name the field."""
    unknown = sorted(set(values) - set(TUNABLE))
    if unknown:
        raise BadInputError(
            f"values: {unknown[0]} is not a detection setting ({', '.join(TUNABLE)})"
        )
    types = {f.name: f.type for f in fields(DetectionConfig)}
    for name, value in values.items():
        kind = types[name]
        is_bool = kind in (bool, "bool")
        is_int = kind in (int, "int")
        if is_bool != isinstance(value, bool) or not isinstance(value, int | float):
            want = "true or false" if is_bool else "a number"
            raise BadInputError(f"values.{name} must be {want}")
        if is_int and not isinstance(value, int):
            raise BadInputError(f"values.{name} must be a whole number")
    # JSON has one kind of number: 15 and 15.0 are the same setting and must get one key
    # (`DetectionConfig.key` reprs each value), so a float setting is a float however sent.
    floats = {f.name for f in fields(DetectionConfig) if f.type in (float, "float")}
    values = {k: float(v) if k in floats else v for k, v in values.items()}
    try:
        return replace(DEFAULTS, **values)
    except (ValueError, TypeError) as exc:
        raise BadInputError(f"values: {exc}") from None


def active(session: Session, vehicle_id: int) -> ActiveSettings:
    return active_for(session, [vehicle_id])[vehicle_id]


def active_for(session: Session, vehicle_ids: Sequence[int]) -> dict[int, ActiveSettings]:
    """Each vehicle's settings: its own latest activation, else the fleet's; three queries
    for all of them."""
    own = dict(
        session.execute(
            select(DetectionSettingsActivation.vehicle_id, func.max(DetectionSettingsActivation.id))
            .where(DetectionSettingsActivation.vehicle_id.in_(list(vehicle_ids)))
            .group_by(DetectionSettingsActivation.vehicle_id)
        ).all()
    )
    fleet = _fleet_activation(session)
    resolved = _resolved(session, {*own.values(), *([fleet] if fleet is not None else [])})
    out = {}
    for vehicle_id in vehicle_ids:
        activation = own.get(vehicle_id, fleet)
        out[vehicle_id] = CODE_DEFAULTS if activation is None else resolved[activation]
    return out


def fleet_default(session: Session) -> ActiveSettings:
    """What judges a vehicle without an activation of its own."""
    fleet = _fleet_activation(session)
    return CODE_DEFAULTS if fleet is None else _resolved(session, {fleet})[fleet]


def _fleet_activation(session: Session) -> int | None:
    return session.scalar(
        select(func.max(DetectionSettingsActivation.id)).where(
            DetectionSettingsActivation.vehicle_id.is_(None)
        )
    )


def _resolved(session: Session, activation_ids: set[int]) -> dict[int, ActiveSettings]:
    """The settings each of these activations activated, one query."""
    rows = session.execute(
        select(DetectionSettingsActivation.id, DetectionSettings)
        .join(DetectionSettings, DetectionSettings.id == DetectionSettingsActivation.settings_id)
        .where(DetectionSettingsActivation.id.in_(sorted(activation_ids)))
    )
    return {aid: ActiveSettings(r.id, config_of(r.values)) for aid, r in rows}


def create(
    *, db: Database, actor: Actor, values: dict[str, Any], note: str | None
) -> DetectionSettings:
    config = config_of(values)
    with db.write_session() as session:
        record = DetectionSettings(values=values, note=note, settings_key=config.key)
        session.add(record)
        session.flush()
        audit.record(
            session,
            actor,
            "detection_settings.create",
            object_type="detection_settings",
            object_id=record.id,
            details={"values": values, "note": note},
        )
    return record


def activate(*, db: Database, actor: Actor, settings_id: int, vehicle_id: int | None) -> list[int]:
    """Activate a record for the fleet (`vehicle_id` None: every vehicle without its own) or
    for one vehicle; the vehicles whose verdicts it changes, to judge again."""
    from app.vehicles import repository as vehicles  # the one place settings meet vehicles

    with db.write_session() as session:
        found(session.get(DetectionSettings, settings_id), "detection settings", settings_id)
        if vehicle_id is not None:
            found(vehicles.get(session, vehicle_id), "vehicle", vehicle_id)
            affected = [vehicle_id]
        else:
            with_own = set(
                session.scalars(
                    select(DetectionSettingsActivation.vehicle_id).where(
                        DetectionSettingsActivation.vehicle_id.is_not(None)
                    )
                )
            )
            affected = [v.id for v in vehicles.list_all(session)[0] if v.id not in with_own]
        session.add(DetectionSettingsActivation(settings_id=settings_id, vehicle_id=vehicle_id))
        audit.record(
            session,
            actor,
            "detection_settings.activate",
            object_type="detection_settings",
            object_id=settings_id,
            vehicle_id=vehicle_id,
            details={"for": "fleet" if vehicle_id is None else f"vehicle {vehicle_id}"},
        )
    return affected


def list_all(
    *, db: Database, limit: int, offset: int
) -> tuple[list[tuple[DetectionSettings, list[int | None]]], int]:
    """A page of the records, newest first, each with where it is active now (None: the
    fleet's default)."""
    with db.read_session() as session:
        total = session.scalar(select(func.count()).select_from(DetectionSettings)) or 0
        page = session.scalars(
            select(DetectionSettings)
            .order_by(DetectionSettings.id.desc())
            .offset(offset)
            .limit(limit)
        ).all()
        latest = session.execute(
            select(
                DetectionSettingsActivation.vehicle_id, func.max(DetectionSettingsActivation.id)
            ).group_by(DetectionSettingsActivation.vehicle_id)
        ).all()
        current = dict(
            session.execute(
                select(
                    DetectionSettingsActivation.id, DetectionSettingsActivation.settings_id
                ).where(DetectionSettingsActivation.id.in_([a for _, a in latest]))
            ).all()
        )
        where: dict[int, list[int | None]] = {}
        for vehicle_id, activation_id in latest:
            where.setdefault(current[activation_id], []).append(vehicle_id)
        return [(r, where.get(r.id, [])) for r in page], int(total)


def as_dict(config: DetectionConfig) -> dict[str, Any]:
    every = asdict(config)
    return {name: every[name] for name in TUNABLE}
