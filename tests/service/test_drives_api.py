import hashlib
import json
import time

import numpy as np
import pytest

from app.drives.storage import original_key
from tests.service.conftest import stored_files, wait_for
from tests.service.drive_files import csv_bytes, mdf_bytes, parquet_bytes, simulated, v70


@pytest.fixture(scope="module")
def drive():
    return simulated(seconds=30.0, seed=3)


@pytest.fixture
def vehicle(api):
    return api.post("/api/vehicles", json=v70()).json()


def upload(api, vehicle_id, name, data, **form):
    return api.post(f"/api/vehicles/{vehicle_id}/drives", files={"file": (name, data)}, data=form)


@pytest.mark.parametrize(
    ("fmt", "name"),
    [
        ("csv", "drive.csv"),
        ("csv_time", "drive_t.csv"),
        ("parquet", "drive.parquet"),
        ("mdf4", "drive.mf4"),
    ],
)
def test_every_format_is_processed_to_the_same_answer(api, vehicle, drive, tmp_path, fmt, name):
    data = {
        "csv": lambda: csv_bytes(drive),
        "csv_time": lambda: csv_bytes(drive, "time_s"),
        "parquet": lambda: parquet_bytes(drive),
        "mdf4": lambda: mdf_bytes(drive, tmp_path),
    }[fmt]()
    response = upload(
        api,
        vehicle["id"],
        name,
        data,
        label=f"format {fmt}",
        pressures_kpa=json.dumps({"FL": 230, "RR": {"before": 161, "after": 160}}),
    )
    assert response.status_code == 202, response.text
    assert response.json()["status"] == "queued"
    body = wait_for(api, response.json()["id"])
    assert body["status"] == "done", body
    assert body["file_format"] == ("mdf4" if fmt == "mdf4" else fmt.split("_")[0])
    assert body["pressures_kpa"] == {
        "FL": {"before": 230.0},
        "RR": {"before": 161.0, "after": 160.0},
    }
    assert set(body["wheels"]) == {"FL", "RR"}
    for name_, wheel in drive.wheels.items():
        summary = body["wheels"][name_]
        assert summary["events"] == wheel.counter.size
        assert summary["valid_fraction"] == pytest.approx(1.0, abs=0.01)
        truth = float(np.mean(wheel.resonance_hz))
        assert summary["resonance_hz_mean"] == pytest.approx(truth, abs=0.3), (fmt, name_)
    assert body["duration_s"] == pytest.approx(30.0, abs=0.5)
    assert body["pipeline_version"]


def test_results_endpoints(api, vehicle, drive):
    drive_id = upload(api, vehicle["id"], "r.csv", csv_bytes(drive)).json()["id"]
    wait_for(api, drive_id)
    resonance = api.get(f"/api/drives/{drive_id}/resonance").json()["wheels"]
    assert set(resonance) == {"FL", "RR"}
    fl = resonance["FL"]
    assert len(fl["t_s"]) == len(fl["f_hz"]) == len(fl["std_hz"]) >= 12
    assert np.mean(resonance["FL"]["f_hz"]) - np.mean(resonance["RR"]["f_hz"]) == pytest.approx(
        3.0, abs=0.5
    ), "the 70 % wheel sits 3 Hz low"
    window = api.get(f"/api/drives/{drive_id}/resonance", params={"t0_s": 10, "t1_s": 20}).json()
    assert all(10 <= t <= 20 for t in window["wheels"]["FL"]["t_s"])

    speed = api.get(f"/api/drives/{drive_id}/speed", params={"max_points": 50}).json()["wheels"]
    assert len(speed["FL"]["t_s"]) <= 50
    assert np.mean(speed["FL"]["speed_rad_s"]) == pytest.approx(80 / 3.6 / 0.31, rel=0.01)

    teeth = api.get(f"/api/drives/{drive_id}/tooth_errors").json()["wheels"]["FL"]
    truth = drive.wheels["FL"].tooth_errors_rad
    assert np.linalg.norm(np.array(teeth["tooth_errors_rad"]) - truth) < 0.05 * np.linalg.norm(
        truth
    )

    spec = api.get(
        f"/api/drives/{drive_id}/spectrogram", params={"wheel": "RR", "max_columns": 10}
    ).json()
    assert spec["wheel"] == "RR" and 0 < len(spec["t_s"]) <= 10
    assert len(spec["power_db"]) == len(spec["t_s"]) and len(spec["power_db"][0]) == len(
        spec["f_hz"]
    )
    assert max(spec["f_hz"]) <= 120.0


def test_original_bytes_come_back_and_duplicates_are_not_stored_twice(api, vehicle, drive):
    data = parquet_bytes(drive)
    first = upload(api, vehicle["id"], "same.parquet", data)
    assert first.status_code == 202
    again = upload(api, vehicle["id"], "renamed.parquet", data)
    assert again.status_code == 200, again.text
    assert again.json()["id"] == first.json()["id"]
    listed = api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
    assert [d["id"] for d in listed] == [first.json()["id"]]
    assert api.get(f"/api/drives/{first.json()['id']}/file").content == data


def test_reprocess_and_delete(api, vehicle, service):
    own = simulated(seconds=20.0, seed=9)  # bytes no other test uploads, so the file can go
    drive_id = upload(api, vehicle["id"], "x.csv", csv_bytes(own, "time_s")).json()["id"]
    assert wait_for(api, drive_id)["attempts"] == 1
    response = api.post(f"/api/drives/{drive_id}/reprocess")
    assert response.status_code == 202 and response.json()["status"] == "queued"
    assert wait_for(api, drive_id)["status"] == "done"
    sha = hashlib.sha256(csv_bytes(own, "time_s")).hexdigest()
    # The worker moves the original to its final key just after `done` (Originals.compact).
    deadline = time.monotonic() + 60
    while f"blob:{original_key(sha)}" not in (files_before := stored_files(service)):
        assert time.monotonic() < deadline, files_before
        time.sleep(0.1)
    assert api.delete(f"/api/drives/{drive_id}").status_code == 204
    assert api.get(f"/api/drives/{drive_id}").status_code == 404
    files_after = stored_files(service)
    assert set(files_before) - set(files_after) == {f"blob:{original_key(sha)}"}, (
        "the original file, and only it, went with the drive"
    )


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("get", "/api/drives/999999"),
        ("get", "/api/drives/999999/resonance"),
        ("get", "/api/drives/999999/speed"),
        ("get", "/api/drives/999999/spectrogram"),
        ("get", "/api/drives/999999/file"),
        ("get", "/api/drives/999999/tooth_errors"),
        ("post", "/api/drives/999999/reprocess"),
        ("delete", "/api/drives/999999"),
    ],
)
def test_unknown_drive_is_404(api, method, path):
    response = getattr(api, method)(path)
    assert response.status_code == 404
    assert response.json()["detail"] == "drive 999999 does not exist"


def test_drive_list_of_unknown_vehicle_is_404(api):
    assert api.get("/api/drives", params={"vehicle_id": 999999}).status_code == 404


def test_series_download_as_csv(api, vehicle):
    own = simulated(seconds=15.0, seed=31)
    drive_id = upload(api, vehicle["id"], "c.csv", csv_bytes(own)).json()["id"]
    wait_for(api, drive_id)
    as_json = api.get(f"/api/drives/{drive_id}/resonance").json()["wheels"]
    assert set(as_json["FL"]) == {"t_s", "f_hz", "std_hz", "speed_rad_s", "speed_kmh"}
    radius_m = api.get(f"/api/vehicles/{vehicle['id']}").json()["effective_rolling_radius_m"]
    np.testing.assert_allclose(
        as_json["FL"]["speed_kmh"],
        np.asarray(as_json["FL"]["speed_rad_s"]) * radius_m * 3.6,
        rtol=1e-4,
        err_msg="km/h is rad/s times the vehicle's rolling radius",
    )
    response = api.get(f"/api/drives/{drive_id}/resonance", params={"format": "csv"})
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = response.text.strip().splitlines()
    assert rows[0] == "wheel,t_s,resonance_hz,resonance_std_hz,speed_kmh,speed_rad_s"
    fl = [r.split(",") for r in rows[1:] if r.startswith("FL,")]
    assert [float(r[2]) for r in fl] == as_json["FL"]["f_hz"], "CSV holds the same numbers"
    speed = api.get(f"/api/drives/{drive_id}/speed", params={"format": "csv"}).text
    assert speed.splitlines()[0] == "wheel,t_s,speed_kmh,speed_rad_s"
    assert api.get(f"/api/drives/{drive_id}/speed", params={"format": "xml"}).status_code == 422
    periodogram = api.get(f"/api/drives/{drive_id}/periodogram").json()["wheels"]["FL"]
    assert (
        len(periodogram["f_hz"]) == len(periodogram["raw_db"]) == len(periodogram["corrected_db"])
    )
    # Each content type these answer is the schema's (issue 22, defect 14: schemathesis found
    # text/csv undocumented).
    spec = api.get("/openapi.json").json()["paths"]
    for path, params in (
        ("resonance", {"format": "csv"}),
        ("speed", {"format": "csv"}),
        ("resonance", {}),
        ("file", {}),
    ):
        answered = api.get(f"/api/drives/{drive_id}/{path}", params=params)
        media = answered.headers["content-type"].split(";")[0]
        documented = spec[f"/api/drives/{{drive_id}}/{path}"]["get"]["responses"]["200"]
        assert media in documented["content"], (path, params, media, documented)


def test_drive_metadata_can_be_edited_after_the_drive(api, vehicle):
    own = simulated(seconds=10.0, seed=32)
    drive_id = upload(api, vehicle["id"], "m.csv", csv_bytes(own)).json()["id"]
    wait_for(api, drive_id)
    patched = api.patch(
        f"/api/drives/{drive_id}",
        json={
            "label": "  after the drive  ",
            "started_at": "2026-12-05T07:30:00",
            "pressures_kpa": {"RR": {"before": 154, "after": 150}, "FL": 220},
        },
    )
    assert patched.status_code == 200, patched.text
    body = patched.json()
    assert body["label"] == "after the drive"
    assert body["started_at"] == "2026-12-05T07:30:00Z"
    assert body["pressures_kpa"] == {
        "RR": {"before": 154.0, "after": 150.0},
        "FL": {"before": 220.0},
    }
    assert body["status"] == "done", "metadata does not reprocess"
    assert api.get(f"/api/drives/{drive_id}").json()["label"] == "after the drive"
    cleared = api.patch(f"/api/drives/{drive_id}", json={"label": None}).json()
    assert cleared["label"] is None and cleared["started_at"] == "2026-12-05T07:30:00Z"
    # null is "not measured": a reading never given, or deleted; the other wheels stay.
    unmeasured = {"pressures_kpa": {"RL": {"before": 210, "after": None}}}
    partly = api.patch(f"/api/drives/{drive_id}", json=unmeasured)
    assert partly.status_code == 200, partly.text
    assert partly.json()["pressures_kpa"] == {
        "RR": {"before": 154.0, "after": 150.0},
        "FL": {"before": 220.0},
        "RL": {"before": 210.0},
    }
    bad = api.patch(f"/api/drives/{drive_id}", json={"pressures_kpa": {"XX": 200}})
    assert bad.status_code == 422, bad.text
    assert "pressures_kpa.XX" in bad.json()["detail"] and "'FL', 'FR', 'RL' or 'RR'" in bad.text
    extra = api.patch(f"/api/drives/{drive_id}", json={"status": "failed"})
    assert extra.status_code == 422 and "status" in extra.json()["detail"]
    assert api.patch("/api/drives/999999", json={"label": "x"}).status_code == 404
    assert api.get(f"/api/drives/{drive_id}").json()["status"] == "done"


def test_a_pressure_patch_merges_per_wheel_and_reading_and_null_deletes(api, vehicle):
    """Issue 25, defect 3: the README's own example deleted FL's reading and RL's "before",
    which the calibration refusals read."""
    drive_id = upload(
        api,
        vehicle["id"],
        "p.csv",
        csv_bytes(simulated(seconds=10.0, seed=35)),
        pressures_kpa=json.dumps({"FL": {"before": 220, "after": 221}, "RL": {"before": 176}}),
    ).json()["id"]
    wait_for(api, drive_id)
    url = f"/api/drives/{drive_id}"
    merged = api.patch(url, json={"pressures_kpa": {"RL": {"after": 150}}})
    assert merged.status_code == 200, merged.text
    assert merged.json()["pressures_kpa"] == {
        "FL": {"before": 220.0, "after": 221.0},
        "RL": {"before": 176.0, "after": 150.0},
    }, "only RL's after changed"
    gone = api.patch(url, json={"pressures_kpa": {"FL": {"after": None}, "RL": None}}).json()
    assert gone["pressures_kpa"] == {"FL": {"before": 220.0}}, gone["pressures_kpa"]
    assert api.patch(url, json={"pressures_kpa": {"FR": 230}}).json()["pressures_kpa"] == {
        "FL": {"before": 220.0},
        "FR": {"before": 230.0},
    }, "a bare number is the reading before"
    assert api.patch(url, json={"pressures_kpa": None}).json()["pressures_kpa"] is None


def test_csv_downloads_are_full_resolution(api, vehicle):
    own = simulated(seconds=60.0, seed=33)
    drive_id = upload(api, vehicle["id"], "full.csv", csv_bytes(own)).json()["id"]
    wait_for(api, drive_id)
    full = api.get(f"/api/drives/{drive_id}/speed", params={"max_points": 100000}).json()
    samples = len(full["wheels"]["FL"]["t_s"])
    assert samples > 500, "10 Hz over a minute"
    assert full["decimated"] is False, "every sample fits: the client need not refetch a zoom"
    thinned = api.get(f"/api/drives/{drive_id}/speed", params={"max_points": 100}).json()
    assert len(thinned["wheels"]["FL"]["t_s"]) <= 100 and thinned["decimated"] is True
    csv = api.get(f"/api/drives/{drive_id}/speed", params={"format": "csv", "max_points": 100})
    rows = [r for r in csv.text.splitlines()[1:] if r.startswith("FL,")]
    assert len(rows) == samples, "the CSV is not thinned like the plot"


def test_the_summary_spread_is_the_spread_of_the_estimates_not_their_standard_error(api, vehicle):
    own = simulated(seconds=90.0, seed=34, low_rr=False)
    drive_id = upload(api, vehicle["id"], "spread.csv", csv_bytes(own)).json()["id"]
    summary = wait_for(api, drive_id)["wheels"]["FL"]
    track = api.get(f"/api/drives/{drive_id}/resonance", params={"max_points": 100000}).json()
    f = np.asarray(track["wheels"]["FL"]["f_hz"])
    se = np.asarray(track["wheels"]["FL"]["std_hz"])
    assert summary["resonance_hz_mean"] == pytest.approx(f.mean(), abs=1e-3)
    assert summary["resonance_hz_std"] == pytest.approx(f.std(), rel=1e-3), "std over the drive"
    assert abs(summary["resonance_hz_std"] - se.mean()) > 1e-3, "not the mean standard error"


def test_lists_are_paginated_with_a_total(api, vehicle):
    ids = [
        upload(api, vehicle["id"], f"p{s}.csv", csv_bytes(simulated(seconds=8.0, seed=s))).json()[
            "id"
        ]
        for s in (91, 92, 93)
    ]
    listed = api.get("/api/drives", params={"vehicle_id": vehicle["id"], "limit": 2})
    assert listed.headers["X-Total-Count"] == "3"
    assert [d["id"] for d in listed.json()] == ids[:2], "oldest first"
    rest = api.get("/api/drives", params={"vehicle_id": vehicle["id"], "limit": 2, "offset": 2})
    assert [d["id"] for d in rest.json()] == ids[2:] and rest.headers["X-Total-Count"] == "3"
    whole = api.get("/api/drives", params={"vehicle_id": vehicle["id"]})
    assert [d["id"] for d in whole.json()] == ids, "no limit: the first 100"
    everyone = api.get("/api/vehicles")
    total = int(everyone.headers["X-Total-Count"])
    assert len(everyone.json()) == min(total, 100), "a page of 100 unless asked"
    last = api.get("/api/vehicles", params={"limit": 1, "offset": total - 1})
    assert [v["id"] for v in last.json()] == [vehicle["id"]]
    api.post(
        "/api/users",
        json={"name": f"pager-{vehicle['id']}", "role": "viewer", "password": "a long password 1"},
    )
    # The query goes in `params` whole: httpx drops a URL's own query when `params` is given,
    # so "/api/tokens?user_id=0" with {"limit": 1} asked for the bootstrap's own tokens (none),
    # and the test failed whenever an earlier test on the same server had made a token.
    for path, query in (
        ("/api/users", {}),
        ("/api/tokens", {"user_id": 0}),
        (f"/api/vehicles/{vehicle['id']}/calibrations", {}),
        ("/api/audit", {}),
    ):
        listed = api.get(path, params=query)
        assert listed.status_code == 200, (path, listed.text)
        total = int(listed.headers["X-Total-Count"])
        assert len(listed.json()) == min(total, 100), path
        one = api.get(path, params=query | {"limit": 1})
        assert len(one.json()) == min(total, 1) and one.headers["X-Total-Count"] == str(total), path
    for bad in ({"limit": 0}, {"limit": 1001}, {"offset": -1}):
        response = api.get("/api/drives", params=bad)
        assert response.status_code == 422, (bad, response.text)
        assert next(iter(bad)) in response.json()["detail"]


def test_drives_are_found_by_status_label_vehicle_name_and_day_newest_first(api):
    vehicle = api.post("/api/vehicles", json=v70(name="Filter Falcon")).json()
    other = api.post("/api/vehicles", json=v70(name="filter other")).json()
    made = {}
    for label, when, seed, where in (
        ("Morning 100%", "2026-11-30T23:30:00", 94, vehicle),
        ("evening 50_percent", "2026-12-04T18:00:00", 95, vehicle),
        ("morning", "2026-12-04T07:00:00", 96, other),
    ):
        data = {"label": label, "started_at": when}
        made[label] = upload(
            api, where["id"], f"{seed}.csv", csv_bytes(simulated(8.0, seed=seed)), **data
        ).json()["id"]
    for drive_id in made.values():
        assert wait_for(api, drive_id)["status"] == "done"

    def found(**params):
        listed = api.get("/api/drives", params={"limit": 1000} | params)
        assert listed.status_code == 200, listed.text
        ids = [d["id"] for d in listed.json()]
        assert int(listed.headers["X-Total-Count"]) == len(ids)
        return [i for i in ids if i in made.values()]

    assert found(q="MORNING") == [made["Morning 100%"], made["morning"]], "label, any case"
    assert found(q="falcon") == [made["Morning 100%"], made["evening 50_percent"]], "vehicle"
    assert found(q="2026-12-04") == [made["evening 50_percent"], made["morning"]], "the day"
    assert found(q="2026-11") == [made["Morning 100%"]], "the month"
    assert found(q="100%") == [made["Morning 100%"]], "% is a character, not a wildcard"
    assert found(q="50_") == [made["evening 50_percent"]], "_ too"
    assert found(q="morning", order="newest") == [made["morning"], made["Morning 100%"]]
    assert found(q="morning", status="queued") == []
    assert found(q="morning", status="done", vehicle_id=other["id"]) == [made["morning"]]
    # The vehicle page narrows a vehicle's whole history (issue 21: its filter applied to the
    # page of 100 it had): the label alone (not the vehicle's name), and days driven, UTC.
    mine = {"vehicle_id": vehicle["id"]}
    assert found(label="falcon", **mine) == [], "the label only"
    assert found(label="MORNING", **mine) == [made["Morning 100%"]]
    assert found(driven_from="2026-12-01", **mine) == [made["evening 50_percent"]]
    assert found(driven_to="2026-11-30", **mine) == [made["Morning 100%"]], "the whole last day"
    both = {"driven_from": "2026-11-30", "driven_to": "2026-12-04"}
    assert found(**both, **mine) == [made["Morning 100%"], made["evening 50_percent"]]
    assert found(**both, label="50_", **mine) == [made["evening 50_percent"]]
    assert found(driven_from="2026-12-04", driven_to="2026-12-01", **mine) == [], "no such days"
    # One page of the verdicts holds the same drives as that page of the list.
    for offset in (0, 1):
        params = {"limit": 1, "offset": offset, **both}
        listed = api.get("/api/drives", params=params | mine)
        verdicts = api.get(f"/api/vehicles/{vehicle['id']}/assessments", params=params)
        assert verdicts.status_code == 200, verdicts.text
        assert [str(d["id"]) for d in listed.json()] == list(verdicts.json()), offset
        assert listed.headers["X-Total-Count"] == verdicts.headers["X-Total-Count"] == "2"
    for bad, name in (
        ({"status": "finished"}, "status"),
        ({"q": "x" * 201}, "q"),
        ({"order": "up"}, "order"),
        ({"label": "x" * 201}, "label"),
        ({"driven_from": "04.12.2026"}, "driven_from"),
        ({"driven_to": "0"}, "driven_to"),  # pydantic's Unix time, found by schemathesis
        ({"driven_to": "2026-13-01"}, "driven_to"),
    ):
        narrowing = set(bad) <= {"label", "driven_from", "driven_to"}
        for url in ["/api/drives"] + [f"/api/vehicles/{vehicle['id']}/assessments"] * narrowing:
            response = api.get(url, params=bad)
            assert response.status_code == 422, (bad, url, response.text)
            assert name in response.text, (bad, url)
