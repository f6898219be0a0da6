"""Markers over real HTTP: notes and pressure events on a drive's timeline (issue 23)."""

from __future__ import annotations

from tests.service.conftest import wait_for
from tests.service.drive_files import csv_bytes, simulated, v70


def a_drive(api, seed: int) -> dict:
    vehicle = api.post("/api/vehicles", json=v70()).json()
    upload = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        files={"file": ("m.csv", csv_bytes(simulated(seconds=12.0, seed=seed)))},
    )
    assert upload.status_code == 202, upload.text
    drive = wait_for(api, upload.json()["id"])
    assert drive["status"] == "done", drive
    return drive


def test_markers_are_created_listed_in_time_order_edited_and_deleted(api):
    drive = a_drive(api, 2301)
    url = f"/api/drives/{drive['id']}/markers"
    made = [
        api.post(url, json={"t_s": 9.0, "kind": "pressure", "wheel": "RL", "pressure_kpa": 176}),
        api.post(url, json={"t_s": 2.5, "end_s": 6.0, "kind": " Road ", "text": "gravel "}),
        api.post(url, json={"t_s": 4.0, "kind": "pressure", "wheel": "RL", "pressure_kpa": 230}),
    ]
    assert [m.status_code for m in made] == [201, 201, 201], [m.text for m in made]
    road = made[1].json()
    assert (road["kind"], road["text"], road["wheel"]) == ("road", "gravel", None), road
    listed = api.get(url)
    assert listed.headers["X-Total-Count"] == "3"
    assert [m["t_s"] for m in listed.json()] == [2.5, 4.0, 9.0], "in time order"
    page = api.get(url, params={"limit": 1, "offset": 1}).json()
    assert [m["id"] for m in page] == [made[2].json()["id"]], page

    # A PATCH changes what it names and keeps the rest; null clears.
    patched = api.patch(f"/api/markers/{road['id']}", json={"end_s": None, "text": "wet gravel"})
    assert patched.status_code == 200, patched.text
    assert (patched.json()["t_s"], patched.json()["end_s"], patched.json()["text"]) == (
        2.5,
        None,
        "wet gravel",
    )
    assert api.delete(f"/api/markers/{road['id']}").status_code == 204
    assert api.patch(f"/api/markers/{road['id']}", json={"text": "x"}).status_code == 404
    assert api.get(url).headers["X-Total-Count"] == "2"

    trail = api.get("/api/audit", params={"object_type": "marker", "limit": 1000}).json()
    mine = [(e["action"], e["object_id"]) for e in trail if e["object_id"] == road["id"]]
    assert sorted(mine) == [
        ("marker.create", road["id"]),
        ("marker.delete", road["id"]),
        ("marker.update", road["id"]),
    ], mine

    # Deleting the drive deletes its markers.
    assert api.delete(f"/api/drives/{drive['id']}").status_code == 204
    assert api.patch(f"/api/markers/{made[0].json()['id']}", json={"text": "x"}).status_code == 404


BAD = [
    ({"t_s": 1.0, "kind": "pressure", "pressure_kpa": 200}, 422, "wheel"),
    ({"t_s": 1.0, "kind": "pressure", "wheel": "FL"}, 422, "pressure_kpa"),
    ({"t_s": 1.0, "kind": "note", "pressure_kpa": 200}, 422, "pressure_kpa"),
    ({"t_s": 5.0, "end_s": 4.0, "kind": "note"}, 422, "end_s"),
    ({"t_s": 1, "end_s": 3, "kind": "pressure", "wheel": "FL", "pressure_kpa": 2}, 422, "end_s"),
    ({"t_s": 500.0, "kind": "note"}, 422, "past the end of the drive"),
    ({"t_s": -1.0, "kind": "note"}, 422, "t_s"),
    ({"t_s": 1.0, "kind": "   "}, 422, "kind"),
    ({"t_s": 1.0, "kind": "pressure", "wheel": "XX", "pressure_kpa": 200}, 422, "wheel"),
    ({"t_s": "1", "kind": "note"}, 422, "t_s"),
    ({"t_s": 1.0, "kind": "note", "colour": "red"}, 422, "colour"),
    ({"t_s": 3.0, "kind": "pressure", "wheel": "FR", "pressure_kpa": 199}, 409, "marker"),
]


def test_a_bad_marker_is_refused_naming_the_field_and_stores_nothing(api):
    drive = a_drive(api, 2302)
    url = f"/api/drives/{drive['id']}/markers"
    first = {"t_s": 3.0, "kind": "pressure", "wheel": "FR", "pressure_kpa": 200}
    assert api.post(url, json=first).status_code == 201
    for body, status, names in BAD:
        refused = api.post(url, json=body)
        assert refused.status_code == status, f"{body}: {refused.text}"
        assert names in refused.json()["detail"], f"{body}: {refused.text}"
    assert api.get(url).headers["X-Total-Count"] == "1", "nothing stored"
    marker_id = api.get(url).json()[0]["id"]
    edit = api.patch(f"/api/markers/{marker_id}", json={"kind": "note"})
    assert edit.status_code == 422 and "pressure_kpa" in edit.json()["detail"], edit.text
    cleared = api.patch(f"/api/markers/{marker_id}", json={"t_s": None})
    assert cleared.status_code == 422 and "t_s" in cleared.json()["detail"], cleared.text
    assert api.get(url).json()[0]["kind"] == "pressure", "the refused edits changed nothing"
    assert api.post("/api/drives/999999/markers", json=first).status_code == 404
