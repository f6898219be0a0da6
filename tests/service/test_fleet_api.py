"""GET /api/fleet (issue 21): the fleet a page at a time, each vehicle with its drive counts, its
latest drive and its tires now; paged by default, sortable, bad parameters named."""

from __future__ import annotations

import pytest

from tests.service.conftest import settled_status
from tests.service.drive_files import parquet_bytes, simulated, v70


def upload(api, vehicle_id, data, **form) -> dict:
    made = api.post(
        f"/api/vehicles/{vehicle_id}/drives", files={"file": ("d.parquet", data)}, data=form
    )
    assert made.status_code == 202, made.text
    return made.json()


@pytest.fixture
def fleet(fresh_service):
    """Three vehicles (names in mixed case) on a server of their own without a worker: two
    drives of `alpha` stay queued, the second uploaded later but driven earlier."""
    fresh_service.start_server(worker=False)
    with fresh_service.client() as api:
        made = {
            n: api.post("/api/vehicles", json=v70(name=n)).json()
            for n in ("bravo", "Alpha", "charlie")
        }
        alpha = made["Alpha"]["id"]
        driven_last = upload(
            api, alpha, parquet_bytes(simulated(5.0, seed=1)), started_at="2026-12-10T08:00:00"
        )
        upload(api, alpha, parquet_bytes(simulated(5.0, seed=2)), started_at="2026-12-01T08:00:00")
        yield api, driven_last


def names(rows) -> list[str]:
    return [r["vehicle"]["name"] for r in rows]


def test_each_vehicle_comes_with_its_counts_latest_drive_and_verdict(fleet):
    api, driven_last = fleet
    got = api.get("/api/fleet")
    assert got.status_code == 200, got.text
    assert got.headers["X-Total-Count"] == "3"
    rows = got.json()
    assert names(rows) == ["Alpha", "bravo", "charlie"], "by name, ignoring case"
    alpha = rows[0]
    assert alpha["drives"] == {"total": 2, "queued": 2, "processing": 0, "done": 0, "failed": 0}
    assert alpha["last_drive"]["id"] == driven_last["id"], "the latest driven, not uploaded"
    assert rows[1]["last_drive"] is None and rows[1]["drives"]["total"] == 0
    for row in rows:
        own = settled_status(api, row["vehicle"]["id"])
        assert row["status"] == own, "the same verdict as the vehicle's own status"
        assert row["vehicle"] == api.get(f"/api/vehicles/{row['vehicle']['id']}").json()


def test_it_sorts_and_pages(fleet):
    api, _ = fleet
    by_last = api.get("/api/fleet", params={"sort": "-last_drive"}).json()
    assert names(by_last) == ["Alpha", "bravo", "charlie"], "driven first, then by id"
    by_id = api.get("/api/fleet", params={"sort": "-id"}).json()
    assert names(by_id) == ["charlie", "Alpha", "bravo"]
    first = api.get("/api/fleet", params={"limit": 2})
    second = api.get("/api/fleet", params={"limit": 2, "offset": 2})
    assert names(first.json()) == ["Alpha", "bravo"] and names(second.json()) == ["charlie"]
    assert first.headers["X-Total-Count"] == second.headers["X-Total-Count"] == "3"


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"limit": 0}, "limit"),
        ({"limit": 1001}, "limit"),
        ({"offset": -1}, "offset"),
        ({"sort": "speed"}, "sort"),
    ],
)
def test_bad_parameters_are_named(api, params, named):
    got = api.get("/api/fleet", params=params)
    assert got.status_code == 422, got.text
    assert named in got.json()["detail"], got.text


def test_it_pages_by_default(fresh_service):
    fresh_service.start_server(worker=False)
    with fresh_service.client() as api:
        for _ in range(101):
            assert api.post("/api/vehicles", json=v70()).status_code == 201
        got = api.get("/api/fleet")
        assert len(got.json()) == 100 and got.headers["X-Total-Count"] == "101"
