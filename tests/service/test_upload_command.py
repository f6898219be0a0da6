"""`python -m app upload`: a folder of drive logs to a running server, one bad file among them."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest

from tests.service.conftest import REPO
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated, v70

# python -m app upload against a real server.
pytestmark = pytest.mark.service


def upload(service, vehicle_id: int, *paths) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "upload",
            "--vehicle",
            str(vehicle_id),
            "--server",
            service.url,
            "--label-from-filename",
            *map(str, paths),
        ],
        cwd=REPO,
        env=os.environ | {"TPMS_TOKEN": service.token("engineer")},
        capture_output=True,
        text=True,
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
    assert "B/s" in done.stderr or "100%" in done.stderr, "a progress bar per file"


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


def test_without_a_token_it_says_what_is_missing(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "app", "upload", "--vehicle", "1", str(tmp_path)],
        cwd=REPO,
        env={k: v for k, v in os.environ.items() if k != "TPMS_TOKEN"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "a token is needed: --token or TPMS_TOKEN" in done.stderr
