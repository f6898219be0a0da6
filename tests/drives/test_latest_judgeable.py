"""The newest drive each vehicle's wheels can be compared on (a vehicle without a calibration
is judged from it): which drive it is, and that finding it costs the same whatever the history
and the fleet hold. On a real migrated SQLite file (and PostgreSQL where the backends run)."""

from __future__ import annotations

import secrets
import sqlite3
from datetime import datetime, timedelta

import pytest
import sqlalchemy as sa

from app.core.db import Database
from app.drives import repository
from app.drives.models import Drive, DriveStatus, DriveWheel
from app.vehicles.models import Vehicle

T0 = datetime(2026, 12, 1, 8)


def add_vehicles(db: Database, n: int) -> list[int]:
    with db.write_session() as session:
        made = [Vehicle(name=f"v{k}", teeth=48, clock_period_s=4e-7) for k in range(n)]
        session.add_all(made)
        session.flush()
        return [v.id for v in made]


def add_drives(
    db: Database, vehicle_id: int, kinds: list[str], *, start: datetime = T0
) -> list[int]:
    """Drives one hour apart: "ok" (four wheels estimated), "crawl" (none), "one" (one
    wheel), "spec" (a spec warning), "failed"."""
    rows = []
    for k, kind in enumerate(kinds):
        rows.append(
            {
                "vehicle_id": vehicle_id,
                "original_filename": "d.csv",
                "file_format": "csv",
                "file_size": 1,
                "content_sha256": secrets.token_hex(32),
                "status": DriveStatus.failed if kind == "failed" else DriveStatus.done,
                "started_at": start + timedelta(hours=k),
                "warnings": ["the declared ABS spec does not fit"] if kind == "spec" else None,
                "created_at": T0,
            }
        )
    with db.write_session() as session:
        ids = list(session.scalars(sa.insert(Drive).returning(Drive.id), rows))
        estimated = {"ok": 4, "spec": 4, "crawl": 0, "one": 1, "failed": 0}
        wheels = [
            {
                "drive_id": drive_id,
                "wheel": wheel,
                "events": 1,
                "raw_kind": "counter",
                "resonance_hz_mean": 45.0 if n < estimated[kind] else None,
            }
            for drive_id, kind in zip(ids, kinds, strict=True)
            for n, wheel in enumerate(("FL", "FR", "RL", "RR"))
        ]
        session.execute(sa.insert(DriveWheel), wheels)
    return ids


def test_it_is_the_newest_done_drive_with_two_wheels_estimated_and_a_fitting_spec(db):
    a, b, c = add_vehicles(db, 3)
    ids_a = add_drives(db, a, ["ok", "ok", "crawl", "one", "spec", "failed"])
    ids_b = add_drives(db, b, ["crawl"])
    # Driven before the others though uploaded after: the time driven decides.
    late = add_drives(db, a, ["ok"], start=T0 - timedelta(days=1))
    with db.read_session() as session:
        found = repository.latest_judgeable(session, [a, b, c])
        assert {v: d.id for v, d in found.items()} == {a: ids_a[1]}, (found, ids_a, ids_b, late)
        assert [w.wheel for w in found[a].wheels] == ["FL", "FR", "RL", "RR"], "with its wheels"
        assert repository.latest_judgeable(session, []) == {}


def _vm_steps(db: Database, vehicle_ids: list[int]) -> int:
    """SQLite's virtual-machine steps to find them: the work done, whatever the machine's load."""
    steps = 0

    def count() -> int:
        nonlocal steps
        steps += 1
        return 0

    with db.read_session() as session:
        connection = session.connection().connection.dbapi_connection
        assert isinstance(connection, sqlite3.Connection)
        connection.set_progress_handler(count, 1)
        try:
            found = repository.latest_judgeable(session, vehicle_ids)
        finally:
            connection.set_progress_handler(None, 1)
    assert set(found) == set(vehicle_ids), "every vehicle of the page has one"
    return steps


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_the_cost_does_not_grow_with_the_history_or_the_fleet(db):
    page = add_vehicles(db, 10)
    for vehicle_id in page:
        add_drives(db, vehicle_id, ["ok"] * 10 + ["crawl"])
    small = _vm_steps(db, page)
    # Ten times the history on the page's vehicles, and a fleet of 40 more vehicles beside it.
    for vehicle_id in page:
        add_drives(db, vehicle_id, ["ok"] * 100, start=T0 - timedelta(days=30))
    for vehicle_id in add_vehicles(db, 40):
        add_drives(db, vehicle_id, ["ok"] * 25)
    large = _vm_steps(db, page)
    print(f"VM steps: {small} at 11 drives a vehicle, {large} at 111 and 40 more vehicles")
    assert large <= 1.2 * small, f"{small} steps for 11 drives a vehicle, {large} for 111"
