import hashlib
import time
import uuid

import pytest

from tests.service.drive_files import V70, v70


def test_create_read_update_delete(api):
    created = api.post(
        "/api/vehicles", json=v70(**{"tire": "Conti 195/65 R15", "nominal_pressure_kpa": 220})
    )
    assert created.status_code == 201, created.text
    vehicle = created.json()
    assert vehicle["teeth"] == 48 and vehicle["counter_bits"] == 16 and vehicle["id"] > 0
    assert api.get(f"/api/vehicles/{vehicle['id']}").json() == vehicle
    assert vehicle["id"] in [v["id"] for v in api.get("/api/vehicles").json()]

    patched = api.patch(f"/api/vehicles/{vehicle['id']}", json={"name": "V70 renamed"})
    assert patched.status_code == 200 and patched.json()["name"] == "V70 renamed"
    assert patched.json()["teeth"] == 48, "unset fields stay"

    assert api.delete(f"/api/vehicles/{vehicle['id']}").status_code == 204
    assert api.get(f"/api/vehicles/{vehicle['id']}").status_code == 404


def test_counter_bits_defaults_to_16(api):
    body = {k: v for k, v in v70().items() if k != "counter_bits"}
    assert api.post("/api/vehicles", json=body).json()["counter_bits"] == 16


@pytest.mark.parametrize("method", ["get", "patch", "delete"])
def test_unknown_vehicle_is_404(api, method):
    kwargs = {"json": {"name": "x"}} if method == "patch" else {}
    response = getattr(api, method)("/api/vehicles/999999", **kwargs)
    assert response.status_code == 404
    assert response.json()["detail"] == "vehicle 999999 does not exist"


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (V70 | {"teeth": 1}, "teeth"),
        (V70 | {"clock_period_s": 0}, "clock_period_s"),
        (V70 | {"counter_bits": 80}, "counter_bits"),
        ({k: v for k, v in V70.items() if k != "name"}, "name"),
        (V70 | {"colour": "red"}, "colour"),
        (V70 | {"teeth": "many"}, "teeth"),
    ],
)
def test_bad_vehicle_is_422_naming_the_field(api, body, field):
    response = api.post("/api/vehicles", json=body)
    assert response.status_code == 422, response.text
    assert field in response.json()["detail"]


def test_bad_patch_changes_nothing(api):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    response = api.patch(f"/api/vehicles/{vehicle['id']}", json={"teeth": 0})
    assert response.status_code == 422
    assert api.get(f"/api/vehicles/{vehicle['id']}").json()["teeth"] == 48


def test_deleting_a_vehicle_deletes_its_drives_and_their_files(api, service):
    from app.drives.storage import zstd_key
    from tests.service.conftest import blobs_of, stored_files, wait_for
    from tests.service.drive_files import csv_bytes, simulated

    vehicle = api.post("/api/vehicles", json=v70()).json()
    data = csv_bytes(simulated(seconds=12.0, seed=77))
    drive_id = api.post(
        f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("v.csv", data)}
    ).json()["id"]
    wait_for(api, drive_id)
    # Once the worker has moved its original to the final key (just after `done`): a listing
    # during the move can miss the blob under both keys (a CI run's failure of this test).
    deadline = time.monotonic() + 60
    as_uploaded = zstd_key(hashlib.sha256(data).hexdigest())
    while blobs_of(service).exists(as_uploaded):
        assert time.monotonic() < deadline, "the original was never compacted"
        time.sleep(0.05)
    files = set(stored_files(service))
    assert api.delete(f"/api/vehicles/{vehicle['id']}").status_code == 204
    assert api.get(f"/api/drives/{drive_id}").status_code == 404
    left = set(stored_files(service))
    assert len(files - left) == 1, "its original upload is gone"


def test_openapi_is_served_with_each_operations_role(api):
    spec = api.get("/openapi.json").json()
    for path in (
        "/api/vehicles",
        "/api/vehicles/{vehicle_id}/drives",
        "/api/drives/{drive_id}",
        "/api/drives/{drive_id}/resonance",
        "/api/drives/{drive_id}/spectrogram",
    ):
        assert path in spec["paths"], path
    assert spec["paths"]["/api/vehicles"]["post"]["x-required-role"] == "admin"


def test_ids_are_never_reused(api):
    first = api.post("/api/vehicles", json=v70(**{"name": "id probe"})).json()
    assert api.delete(f"/api/vehicles/{first['id']}").status_code == 204
    second = api.post("/api/vehicles", json=v70(**{"name": "id probe 2"})).json()
    assert second["id"] > first["id"], "a deleted vehicle's id is not handed out again"


def test_rolling_radius_from_the_record_the_tire_or_a_default(api):
    plain = api.post("/api/vehicles", json=v70()).json()
    assert plain["rolling_radius_m"] is None
    assert (
        plain["effective_rolling_radius_m"] == 0.31 and plain["rolling_radius_source"] == "default"
    )
    sized = api.post("/api/vehicles", json=v70(**{"tire": "Conti 195/65 R15"})).json()
    assert sized["effective_rolling_radius_m"] == 0.308
    assert sized["rolling_radius_source"] == "tire size"
    patched = api.patch(f"/api/vehicles/{sized['id']}", json={"rolling_radius_m": 0.3}).json()
    assert (
        patched["effective_rolling_radius_m"] == 0.3 and patched["rolling_radius_source"] == "set"
    )
    bad = api.patch(f"/api/vehicles/{sized['id']}", json={"rolling_radius_m": 0})
    assert bad.status_code == 422 and "rolling_radius_m" in bad.json()["detail"]


def test_names_are_trimmed_required_and_unique(api):
    first = api.post("/api/vehicles", json=v70(name="  Unique V70  ")).json()
    assert first["name"] == "Unique V70", "trimmed"
    blank = api.post("/api/vehicles", json=v70(name="   "))
    assert blank.status_code == 422 and "name" in blank.json()["detail"]
    clash = api.post("/api/vehicles", json=v70(name="unique v70"))
    assert clash.status_code == 409
    assert clash.json()["detail"] == f"vehicle {first['id']} is already named 'Unique V70'"
    other = api.post("/api/vehicles", json=v70()).json()
    renamed = api.patch(f"/api/vehicles/{other['id']}", json={"name": "UNIQUE V70"})
    assert renamed.status_code == 409
    assert api.get(f"/api/vehicles/{other['id']}").json()["name"] == other["name"], "unchanged"
    same = api.patch(f"/api/vehicles/{first['id']}", json={"name": "Unique V70"})
    assert same.status_code == 200, "keeping one's own name is no clash"


def test_vehicles_are_listed_by_id_to_name_a_page_of_drives(api):
    made = [api.post("/api/vehicles", json=v70()).json()["id"] for _ in range(3)]
    asked = api.get("/api/vehicles", params=[("id", made[2]), ("id", made[0]), ("id", 999_999)])
    assert asked.status_code == 200, asked.text
    assert [v["id"] for v in asked.json()] == [made[0], made[2]], (
        "those asked that exist, oldest first"
    )
    assert asked.headers["X-Total-Count"] == "2", "the total is of those asked"
    paged = api.get("/api/vehicles", params=[("id", made[0]), ("id", made[1]), ("limit", 1)])
    assert [v["id"] for v in paged.json()] == [made[0]] and paged.headers["X-Total-Count"] == "2"
    for bad in ("0", "x"):
        refused = api.get("/api/vehicles", params={"id": bad})
        assert refused.status_code == 422 and "id" in refused.text, refused.text
    too_many = api.get("/api/vehicles", params=[("id", n) for n in range(1, 1002)])
    assert too_many.status_code == 422 and "id" in too_many.text, too_many.status_code


def test_a_name_with_a_non_ascii_capital_is_a_clash_not_a_server_error(api):
    """Schemathesis found POST /api/campaigns answer 500 for a name sent twice: the clash check
    folded "Ä" in Python ("äpk") and compared it with SQLite's lower(), which keeps it
    ("Äpk"), so it missed the clash and the unique index refused the insert. Vehicles and
    procedures checked their names the same way."""
    suffix = uuid.uuid4().hex[:6]
    made = api.post("/api/vehicles", json=v70(name=f"Öland Ä {suffix}"))
    assert made.status_code == 201, made.text
    again = api.post("/api/vehicles", json=v70(name=f"Öland Ä {suffix}"))
    assert again.status_code == 409, again.text
    campaign = {"name": f"Ärger-Test {suffix}"}
    assert api.post("/api/campaigns", json=campaign).status_code == 201
    twice = api.post("/api/campaigns", json=campaign)
    assert twice.status_code == 409, twice.text
    found = api.get("/api/campaigns", params={"name": campaign["name"]})
    assert [c["name"] for c in found.json()] == [campaign["name"]], found.text
    procedure = {
        "name": f"Prüfung Ü {suffix}",
        "loss_pct": 20,
        "tires_min": 1,
        "tires_max": 1,
        "time_limit_s": 600,
        "speed_min_kmh": 40,
        "speed_max_kmh": 120,
    }
    assert api.post("/api/procedures", json=procedure).status_code == 201
    clash = api.post("/api/procedures", json=procedure)
    assert clash.status_code == 409, clash.text
