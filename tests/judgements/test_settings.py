"""Detection settings records: which judges a vehicle, and what a record may hold. On a real
migrated SQLite file (and PostgreSQL where the backends run)."""

from __future__ import annotations

import pytest

from app.auth.roles import Actor, Via
from app.core.db import Database
from app.core.errors import BadInputError
from app.judgements import settings as detection_settings
from app.pipeline.detection import DetectionConfig
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate

ADMIN = Actor.local("test", Via.system)


def vehicle(db: Database, name: str) -> int:
    body = VehicleCreate(name=name, teeth=48, clock_period_s=4e-7, counter_bits=16)
    return vehicles.create(db=db, actor=ADMIN, data=body).id


def active(db: Database, *ids: int) -> dict[int, int | None]:
    with db.read_session() as session:
        return {v: a.settings_id for v, a in detection_settings.active_for(session, ids).items()}


def test_a_vehicle_is_judged_by_its_own_record_else_the_fleets_else_the_code(db):
    car, van = vehicle(db, "car"), vehicle(db, "van")
    assert active(db, car, van) == {car: None, van: None}, "no record: the code's defaults"
    strict = detection_settings.create(db=db, actor=ADMIN, values={"threshold": 6.0}, note=None)
    loose = detection_settings.create(db=db, actor=ADMIN, values={"threshold": 14.0}, note="x")
    assert detection_settings.activate(
        db=db, actor=ADMIN, settings_id=strict.id, vehicle_id=van
    ) == [van]
    assert active(db, car, van) == {car: None, van: strict.id}
    # The fleet's default reaches every vehicle without its own, and only those.
    assert detection_settings.activate(
        db=db, actor=ADMIN, settings_id=loose.id, vehicle_id=None
    ) == [car]
    assert active(db, car, van) == {car: loose.id, van: strict.id}
    with db.read_session() as session:
        got = detection_settings.active(session, car).config
        assert got == DetectionConfig(threshold=14.0) and got.key == loose.settings_key
        assert detection_settings.fleet_default(session).settings_id == loose.id
    listed = {r.id: where for r, where in detection_settings.list_all(db=db, limit=10, offset=0)[0]}
    assert listed == {loose.id: [None], strict.id: [van]}, listed


@pytest.mark.parametrize(
    ("values", "names"),
    [
        ({"window_s": 5.0}, "window_s is not a detection setting"),
        ({"threshold": -1.0}, "threshold"),
        ({"threshold": True}, "values.threshold must be a number"),
        ({"fuse_radius": 1}, "values.fuse_radius must be true or false"),
        ({"min_alarm_steps": 2.5}, "values.min_alarm_steps must be a whole number"),
    ],
)
def test_a_bad_record_is_refused_naming_the_setting_and_stores_nothing(db, values, names):
    with pytest.raises(BadInputError, match=names):
        detection_settings.create(db=db, actor=ADMIN, values=values, note=None)
    assert detection_settings.list_all(db=db, limit=10, offset=0)[1] == 0


def test_a_setting_sent_as_15_or_as_15_point_0_is_one_setting_with_one_key(db):
    # JSON (and a browser's JSON.stringify) writes 15.0 as 15: the key must not tell them apart,
    # or a record adopted from the operating curve is never the point it came from.
    whole = detection_settings.create(db=db, actor=ADMIN, values={"threshold": 15}, note=None)
    real = detection_settings.create(db=db, actor=ADMIN, values={"threshold": 15.0}, note=None)
    expected = DetectionConfig(threshold=15.0).key
    assert whole.settings_key == real.settings_key == expected, (whole.settings_key, expected)
    same_as_defaults = detection_settings.config_of({"recent_s": 300, "min_estimates": 5})
    assert same_as_defaults.key == DetectionConfig().key, "the defaults, however written"
    assert isinstance(detection_settings.config_of({"min_estimates": 5}).min_estimates, int)
