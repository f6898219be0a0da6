"""One log format for every process the service runs, with the drive on every worker line."""

import re
import time
from pathlib import Path

from tests.service.conftest import wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70

LINE = re.compile(
    r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} (?P<pid>\d+) "
    r"(?P<level>DEBUG|INFO|WARNING|ERROR|CRITICAL) (?P<logger>\S+?)(?: drive=(?P<drive>\d+))?: "
)


def _wait_for_lines(log: Path, drive_ids: list[int], timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        logged = {
            m["drive"]
            for line in log.read_text().splitlines()
            if (m := LINE.match(line)) and m["logger"] == "app.worker.runner"
        }
        if all(str(drive_id) in logged for drive_id in drive_ids):
            return
        time.sleep(0.1)


def test_web_worker_and_job_lines_share_one_format_and_worker_lines_name_their_drive(
    fresh_service,
):
    # Two web processes (uvicorn starts them) and the embedded worker: three interpreters.
    fresh_service.env["TPMS_WEB_PROCESSES"] = "2"
    fresh_service.start_server()
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        drive_ids = []
        for seed in (31, 32):
            data = parquet_bytes(simulated(seconds=15.0, seed=seed))
            response = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("d.parquet", data)}
            )
            assert response.status_code == 202, response.text
            drive_ids.append(response.json()["id"])
        for drive_id in drive_ids:
            assert wait_for(api, drive_id)["status"] == "done"
    # A drive reads "done" once its results are committed; the runner logs it after the
    # vehicle's judgement is brought up to date. Stopping at once raced that line (a CI run
    # lost drive 2's line to the SIGTERM).
    _wait_for_lines(fresh_service.data_dir / "server.log", drive_ids)
    fresh_service.stop()
    lines = (fresh_service.data_dir / "server.log").read_text().splitlines()
    # A record may span lines (a traceback, huey's list of tasks); its first line is the header.
    entries = [m for line in lines if (m := LINE.match(line))]
    assert lines and LINE.match(lines[0]), lines[:1]
    looks_like_a_header = re.compile(r"^(\d{4}-\d\d-\d\d|INFO|WARNING|ERROR|DEBUG)")
    stray = [line for line in lines if not LINE.match(line) and looks_like_a_header.match(line)]
    assert not stray, f"records in another format: {stray[:5]}"
    pids = {m["pid"] for m in entries if m}
    assert len(pids) >= 3, f"serve, its web processes and the worker all log: {pids}"
    for drive_id in drive_ids:
        done = [m for m in entries if m and m["logger"] == "app.worker.runner" and m["drive"]]
        assert any(m["drive"] == str(drive_id) for m in done), (drive_id, done)
    access = [m for m in entries if m and m["logger"] == "uvicorn.access"]
    assert access and not any(m["drive"] for m in access), "web requests belong to no drive"
    assert not any(m["logger"] == "alembic.runtime.plugins" for m in entries), "plugin noise"
