"""Bounded work (issue 9, defect 4): uploads over a limit get a 4xx naming it, found while
reading and before anything large is allocated, leaving nothing behind; implausible ABS specs
are refused; a drive over the per-job memory or time limit ends `failed` once, saying which,
and the worker goes on."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.worker import isolation
from tests.service.conftest import make_service, stored_files, wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70
from tests.service.test_bad_input import lines

# Each test starts a server (with a worker) held to small limits.
pytestmark = pytest.mark.service

EVENT_LIMIT = 1_000_000


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    svc = make_service(
        tmp_path_factory.mktemp("limited"),
        TPMS_MAX_EVENTS_PER_WHEEL=str(EVENT_LIMIT),
        TPMS_MAX_DECOMPRESSED_MB="64",
    )
    svc.start_server(worker=False)
    yield svc
    svc.stop()


def parquet(table: dict, **options) -> bytes:
    buffer = io.BytesIO()
    pq.write_table(pa.table(table), buffer, **options)
    return buffer.getvalue()


def post(api, vehicle_id, name, data):
    return api.post(f"/api/vehicles/{vehicle_id}/drives", files={"file": (name, data)})


def assert_nothing_stored(api, svc, vehicle_id):
    assert stored_files(svc) == [], "no original and no temp file"
    assert api.get("/api/drives", params={"vehicle_id": vehicle_id}).json() == [], "no drive"


def test_a_small_parquet_that_unpacks_to_many_events_is_refused_by_the_event_limit(limited):
    rows = 3 * EVENT_LIMIT  # one wheel, one repeated value: a few KB on disk
    bomb = parquet({"wheel": pa.array(["FL"] * rows).dictionary_encode(), "counter": [7] * rows})
    assert len(bomb) < 100_000, len(bomb)
    with limited.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        response = post(api, vehicle["id"], "bomb.parquet", bomb)
        assert response.status_code == 413, response.text
        detail = response.json()["detail"]
        assert "wheel FL has more than 1,000,000 tooth events" in detail, detail
        assert "TPMS_MAX_EVENTS_PER_WHEEL" in detail
        assert_nothing_stored(api, limited, vehicle["id"])


def test_a_parquet_that_unpacks_beyond_the_size_limit_is_refused_from_its_footer(limited):
    rows = 4_400_000  # 67 MB in memory (16 bytes a row), a few KB on disk
    data = parquet({"wheel": pa.array(["FL"] * rows).dictionary_encode(), "counter": [7] * rows})
    with limited.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        response = post(api, vehicle["id"], "big.parquet", data)
        assert response.status_code == 413, response.text
        detail = response.json()["detail"]
        assert "unpacks to 67 MB, more than the limit of 64 MB (TPMS_MAX_DECOMPRESSED_MB)" in (
            detail
        ), detail
        assert_nothing_stored(api, limited, vehicle["id"])


def test_a_csv_over_the_event_limit_is_refused_while_it_is_read(limited):
    data = lines("wheel,counter", *[f"RR,{3000 * i % 65536}" for i in range(EVENT_LIMIT + 10)])
    with limited.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        response = post(api, vehicle["id"], "long.csv", data)
        assert response.status_code == 413, response.text
        assert "wheel RR has more than 1,000,000 tooth events" in response.json()["detail"]
        assert_nothing_stored(api, limited, vehicle["id"])


@pytest.mark.parametrize(
    ("spec", "rows", "message"),
    [
        (  # 399 counter steps of 2 M ticks of 1 ms: 221.7 hours
            {"clock_period_s": 1e-3, "counter_bits": 32},
            ["wheel,counter", *[f"FL,{2_000_000 * i % 2**32}" for i in range(400)]],
            "wheel FL spans 221.7 h, longer than the limit of 12 h per drive "
            "(TPMS_MAX_DRIVE_DURATION_S); is the vehicle's clock period right?",
        ),
        (
            {},
            ["wheel,time_s", *[f"FL,{120.0 * i}" for i in range(400)]],
            "wheel FL spans 13.3 h, longer than the limit of 12 h per drive",
        ),
    ],
    ids=["counter", "time_s"],
)
def test_a_tiny_file_spanning_days_is_refused_by_the_duration_limit(limited, spec, rows, message):
    with limited.client() as api:
        vehicle = api.post("/api/vehicles", json=v70(**spec)).json()
        response = post(api, vehicle["id"], "slow.csv", lines(*rows))
        assert response.status_code == 422, response.text
        assert message in response.json()["detail"], response.json()["detail"]
        assert_nothing_stored(api, limited, vehicle["id"])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("clock_period_s", 0.4),  # 0.4e-6 with the exponent forgotten
        ("clock_period_s", 1e-12),
        ("teeth", 4),
        ("teeth", 1000),
        ("counter_bits", 4),
        ("counter_bits", 40),
    ],
)
def test_an_implausible_abs_spec_is_refused_naming_the_field(limited, field, value):
    with limited.client() as api:
        created = api.post("/api/vehicles", json=v70(**{field: value}))
        assert created.status_code == 422 and field in created.json()["detail"], created.text
        vehicle = api.post("/api/vehicles", json=v70()).json()
        patched = api.patch(f"/api/vehicles/{vehicle['id']}", json={field: value})
        assert patched.status_code == 422 and field in patched.json()["detail"], patched.text


def descendants(pid: int) -> list[int]:
    children = []
    with contextlib.suppress(FileNotFoundError):  # the process, or a thread, has just ended
        for task in os.listdir(f"/proc/{pid}/task"):
            with (
                contextlib.suppress(FileNotFoundError),  # a thread that has just ended
                open(f"/proc/{pid}/task/{task}/children") as fh,
            ):
                children += [int(c) for c in fh.read().split()]
    return children + [d for c in children for d in descendants(c)]


def is_job_server(pid: int) -> bool:
    """A worker's job forkserver: a fork of the worker named so (app.worker.isolation), or
    where the worker could not fork it, multiprocessing's exec'd one."""
    with contextlib.suppress(FileNotFoundError):
        if Path(f"/proc/{pid}/comm").read_text().strip() == isolation.JOB_SERVER_NAME:
            return True
        return b"multiprocessing.forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes()
    return False


def job_server(server_pid: int, timeout_s: float = 60.0) -> int:
    """The worker's job forkserver under `server_pid` (started with the worker)."""
    deadline = time.monotonic() + timeout_s
    while True:
        for pid in descendants(server_pid):
            if is_job_server(pid):
                return pid
        assert time.monotonic() < deadline, "the worker's job server never started"
        time.sleep(0.05)


def job_children(server_pid: int) -> list[int]:
    """The per-drive job processes: children of the worker's job forkserver."""
    servers = [pid for pid in descendants(server_pid) if is_job_server(pid)]
    return [job for pid in servers for job in descendants(pid)]


def test_a_drive_over_the_memory_limit_fails_once_and_the_worker_goes_on(tmp_path):
    """The limit is what a job adds to the address space it is born with (~1.8 GB of library
    reservations). Measured on this machine (/proc/self/status VmPeak in the job): a 15-s 2-wheel
    drive adds 128 MB, nearly all of it its two threads' malloc arenas (64 MB reserved each). A
    1-h 4-wheel drive at 130 km/h (3.2 M events a wheel) adds ~140 MB per wheel in flight: ~400
    MB when both threads' wheels peak together, ~270 MB when they happen not to overlap. The
    limit sits between with room both ways; at 80 km/h and 250 MB (before) the non-overlapping
    order fit under the limit and a loaded CI machine passed the drive. Measured before the
    worker capped malloc arenas at two (app.core.memory), which its jobs inherit: the threads now
    share one arena, which lowers both figures, and the short drives still fit and the heavy one
    still does not."""
    svc = make_service(tmp_path / "data", TPMS_JOB_MEMORY_MB="200")
    svc.start_server()
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            short = [parquet_bytes(simulated(seconds=15.0, seed=s)) for s in (51, 52)]
            heavy_drive = simulated(
                seconds=3600.0, seed=53, wheels=("FL", "FR", "RL", "RR"), speed_kmh=130.0
            )
            files = [short[0], parquet_bytes(heavy_drive), short[1]]
            ids = [
                post(api, vehicle["id"], f"{i}.parquet", d).json()["id"]
                for i, d in enumerate(files)
            ]
            first, heavy, after = (wait_for(api, i, timeout=180) for i in ids)
            assert heavy["status"] == "failed", heavy
            # MemoryError in Python, or a native library (OpenBLAS) that exits when it cannot
            # allocate: either way the reason names the limit.
            assert "the limit of 200 MB per drive (TPMS_JOB_MEMORY_MB)" in heavy["error"], heavy
            assert heavy["attempts"] == 1, "failed once, not re-queued to fail again"
            assert first["status"] == "done" and after["status"] == "done", (first, after)
        log = (svc.data_dir / "server.log").read_text()
        assert "starting another" not in log, "the worker itself never died"
    finally:
        svc.stop()


def test_a_drive_over_the_time_limit_is_stopped_once_and_the_worker_goes_on(tmp_path):
    """The job is frozen (SIGSTOP) so that it cannot finish in time however fast the machine."""
    svc = make_service(tmp_path / "data", TPMS_JOB_TIMEOUT_S="4")
    svc.start_server()
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            server_pid = svc.procs[0].pid
            # The worker beats only after its job server's start-up job (which warms it) has
            # ended: a job child seen before that is not the drive's.
            deadline = time.monotonic() + 60
            while api.get("/healthz").json()["workers"]["alive"] < 1:
                assert time.monotonic() < deadline, "the worker never came up"
                time.sleep(0.05)
            long_drive = simulated(seconds=300.0, seed=54, wheels=("FL", "FR", "RL", "RR"))
            stuck_id = post(api, vehicle["id"], "stuck.parquet", parquet_bytes(long_drive))
            stuck_id = stuck_id.json()["id"]
            while not (jobs := job_children(server_pid)):
                assert time.monotonic() < deadline, "the job never started"
                time.sleep(0.005)
            for pid in jobs:
                os.kill(pid, signal.SIGSTOP)
            stuck = wait_for(api, stuck_id, timeout=60)
            assert stuck["status"] == "failed", stuck
            assert "took longer than the limit of 4 s per drive" in stuck["error"], stuck
            assert stuck["attempts"] == 1
            assert not any(os.path.exists(f"/proc/{pid}") for pid in jobs), "the job was killed"
            short = post(api, vehicle["id"], "s.parquet", parquet_bytes(simulated(15.0, 55)))
            assert wait_for(api, short.json()["id"])["status"] == "done", "the worker goes on"
        assert "starting another" not in (svc.data_dir / "server.log").read_text()
    finally:
        svc.stop()
