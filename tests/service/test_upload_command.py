"""`python -m app upload`: a folder of drive logs to a running server, one bad file among them."""

from __future__ import annotations

import os
import subprocess
import zipfile

import pytest

from tests import prefork
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated, v70

# python -m app upload against a real server.
pytestmark = pytest.mark.service


def upload(service, vehicle_id: int, *paths, options=()) -> subprocess.CompletedProcess:
    return prefork.run(
        [
            "upload",
            "--vehicle",
            str(vehicle_id),
            "--server",
            service.url,
            "--label-from-filename",
            *options,
            *map(str, paths),
        ],
        env=os.environ | {"TPMS_TOKEN": service.token("engineer")},
        check=False,
        timeout=300,
    )


def test_a_folder_uploads_file_by_file_and_a_bad_file_stops_nothing(fresh_service, tmp_path):
    fresh_service.start_server()
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
    folder = tmp_path / "campaign"
    (folder / "day2").mkdir(parents=True)
    (folder / "a-nominal.parquet").write_bytes(parquet_bytes(simulated(seconds=15.0, seed=81)))
    (folder / "b-broken.csv").write_bytes(b"wheel,counter\nFL,12\nFL,banana\n")
    (folder / "day2" / "c-low-rr.csv.gz").write_bytes(
        compressed(csv_bytes(simulated(seconds=15.0, seed=82)), "gzip")
    )
    (folder / ".DS_Store").write_bytes(b"\x00\x01")  # what a copy from a Mac leaves: skipped
    done = upload(fresh_service, vehicle["id"], folder)
    assert done.returncode == 1, "one file was refused: the exit status says so"
    lines = done.stdout.splitlines()
    assert len(lines) == 5, done.stdout  # three answers, then the two drives' final status
    assert lines[0].startswith(f"{folder / 'a-nominal.parquet'}: {fresh_service.url}/drives/")
    assert lines[1] == (
        f"{folder / 'b-broken.csv'}: refused: 422 line 3, column counter: 'banana' is not an "
        "integer"
    ), lines[1]
    assert lines[2].startswith(
        f"{folder / 'day2' / 'c-low-rr.csv.gz'}: {fresh_service.url}/drives/"
    )
    assert lines[3].endswith(" done") and lines[4].endswith(" done"), lines[3:]
    with fresh_service.client() as api:
        drives = api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
    assert sorted(d["label"] for d in drives) == ["a-nominal.parquet", "c-low-rr.csv.gz"]
    assert all(d["status"] == "done" for d in drives), drives
    # Not a terminal: no bar redrawn at 0 %, no httpx line per request (issue 25), a line a file.
    assert "HTTP Request" not in done.stderr and "\r" not in done.stderr, done.stderr
    sent = [line for line in done.stderr.splitlines() if ": sent " in line]
    assert len(sent) == 3 and all("checked and answered in" in line for line in sent), sent


def test_a_zip_goes_up_member_by_member_and_a_damaged_member_is_named(fresh_service, tmp_path):
    fresh_service.start_server()
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
    archive = tmp_path / "campaign.zip"
    damaged = csv_bytes(simulated(seconds=15.0, seed=84))
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("runs/d.csv", csv_bytes(simulated(seconds=15.0, seed=83)), zipfile.ZIP_DEFLATED)
        zf.writestr("runs/e.csv", damaged, zipfile.ZIP_STORED)
        zf.writestr("__MACOSX/runs/._d.csv", b"\x00\x05\x16\x07")
    data = bytearray(archive.read_bytes())
    data[data.index(damaged[:64]) + 5000] ^= 0x01  # only e.csv's CRC-32 can tell
    archive.write_bytes(bytes(data))
    fake = tmp_path / "not-really.zip"
    fake.write_bytes(b"wheel,counter\nFL,1\n")

    done = upload(fresh_service, vehicle["id"], archive, fake)
    assert done.returncode == 1, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 4, done.stdout
    assert lines[0].startswith(f"{archive}/runs/d.csv: {fresh_service.url}/drives/"), lines[0]
    assert lines[1].startswith(f"{archive}/runs/e.csv: refused: damaged in the zip: Bad CRC-32")
    assert lines[2] == f"{fake}: refused: not a readable zip archive: File is not a zip file"
    assert lines[3].startswith(f"{archive}/runs/d.csv: drive ") and lines[3].endswith(" done")
    with fresh_service.client() as api:
        drives = api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
    assert [(d["label"], d["status"]) for d in drives] == [("d.csv", "done")], drives


def test_a_campaign_upload_makes_its_campaign_once_and_puts_every_drive_in_it(
    fresh_service, tmp_path
):
    fresh_service.start_server()
    with fresh_service.client() as api:
        v70_id = api.post("/api/vehicles", json=v70()).json()["id"]
        other_id = api.post("/api/vehicles", json=v70(name="second V70")).json()["id"]
    first = tmp_path / "first"
    first.mkdir()
    (first / "a.csv").write_bytes(csv_bytes(simulated(seconds=12.0, seed=91)))
    (first / "b.csv").write_bytes(csv_bytes(simulated(seconds=12.0, seed=92)))
    second = tmp_path / "second.zip"
    with zipfile.ZipFile(second, "w") as zf:
        zf.writestr("c.csv", csv_bytes(simulated(seconds=12.0, seed=93)))

    made = upload(fresh_service, v70_id, first, options=("--campaign", "Winter 2026"))
    assert made.returncode == 0, made.stdout + made.stderr
    with fresh_service.client() as api:
        (campaign,) = api.get("/api/campaigns").json()
        first_ids = api.get(f"/api/campaigns/{campaign['id']}/drives").json()
    assert campaign["name"] == "Winter 2026" and len(first_ids) == 2, (campaign, first_ids)
    assert (
        f"campaign {campaign['id']}: 2 drive(s) added, 2 in all: "
        f"{fresh_service.url}/campaigns/{campaign['id']}"
    ) in made.stdout.splitlines(), made.stdout

    # Another vehicle's drives and the name in another case: the same campaign.
    again = upload(fresh_service, other_id, second, options=("--campaign", "winter 2026"))
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"campaign {campaign['id']}: 1 drive(s) added, 3 in all" in again.stdout, again.stdout
    # A file of the first vehicle's again: found by its bytes, in the campaign once.
    repeat = upload(fresh_service, v70_id, first / "a.csv", options=("--campaign", "WINTER 2026"))
    assert repeat.returncode == 0, repeat.stdout + repeat.stderr
    assert "(these bytes were uploaded before)" in repeat.stdout, repeat.stdout
    assert f"campaign {campaign['id']}: 0 drive(s) added, 3 in all" in repeat.stdout, repeat.stdout
    # The same bytes under another name: the drive keeps its label, and the answer says so
    # (issue 25: a duplicate with a new label kept the old one silently).
    renamed = tmp_path / "renamed.csv"
    renamed.write_bytes((first / "a.csv").read_bytes())
    relabel = upload(fresh_service, v70_id, renamed)
    assert "uploaded before, labelled 'a.csv': nothing changed)" in relabel.stdout, relabel.stdout
    with fresh_service.client() as api:
        campaigns = api.get("/api/campaigns").json()
        ids = api.get(f"/api/campaigns/{campaign['id']}/drives").json()
        vehicles = {api.get(f"/api/drives/{d}").json()["vehicle_id"] for d in ids}
    assert [c["id"] for c in campaigns] == [campaign["id"]], "no second campaign of that name"
    assert len(ids) == 3 and set(first_ids) < set(ids), ids
    assert vehicles == {v70_id, other_id}, vehicles


def test_a_campaign_the_server_refuses_stops_the_upload_before_any_file(fresh_service, tmp_path):
    fresh_service.start_server(worker=False)  # nothing is uploaded, so nothing to process
    with fresh_service.client() as api:
        vehicle_id = api.post("/api/vehicles", json=v70()).json()["id"]
    drive = tmp_path / "a.csv"
    drive.write_bytes(csv_bytes(simulated(seconds=12.0, seed=94)))
    refused = upload(fresh_service, vehicle_id, drive, options=("--campaign", "x" * 201))
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "campaign" in refused.stderr and "422" in refused.stderr, refused.stderr
    with fresh_service.client() as api:
        assert api.get("/api/drives", params={"vehicle_id": vehicle_id}).json() == []
        assert api.get("/api/campaigns").json() == []


def test_without_a_token_it_says_what_is_missing(tmp_path):
    done = prefork.run(
        ["upload", "--vehicle", "1", str(tmp_path)],
        env={k: v for k, v in os.environ.items() if k != "TPMS_TOKEN"},
        check=False,
        timeout=60,
    )
    assert done.returncode == 2 and "a token is needed: --token or TPMS_TOKEN" in done.stderr
