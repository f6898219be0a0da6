"""`python -m app upload`: a folder of drive logs to a running server, one bad file among them."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.service.conftest import REPO
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated, v70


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
    token = fresh_service.token("engineer")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "upload",
            "--vehicle",
            str(vehicle["id"]),
            "--server",
            fresh_service.url,
            "--label-from-filename",
            str(folder),
        ],
        cwd=REPO,
        env=os.environ | {"TPMS_TOKEN": token},
        capture_output=True,
        text=True,
        timeout=300,
    )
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
