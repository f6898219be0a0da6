"""The worker is a separate process: queued work survives without it, and kill -9 loses nothing."""

import contextlib
import os
import signal
import time
from pathlib import Path

import pytest

from tests.conftest import SQLITE
from tests.service.conftest import make_service, wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70
from tests.service.test_limits import job_server

# Each test starts servers and workers, and kills some.
pytestmark = pytest.mark.service


def upload(api, vehicle_id, data, name="d.parquet"):
    response = api.post(f"/api/vehicles/{vehicle_id}/drives", files={"file": (name, data)})
    assert response.status_code == 202, response.text
    return response.json()["id"]


def test_drives_wait_in_the_queue_until_a_worker_starts(fresh_service):
    fresh_service.start_server(worker=False)
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        drive_id = upload(api, vehicle["id"], parquet_bytes(simulated(seconds=15.0, seed=21)))
        time.sleep(1.0)
        assert api.get(f"/api/drives/{drive_id}").json()["status"] == "queued"
        conflict = api.get(f"/api/drives/{drive_id}/resonance")
        assert conflict.status_code == 409
        assert "is queued; results exist once it is done" in conflict.json()["detail"]
        fresh_service.start_worker()
        assert wait_for(api, drive_id)["status"] == "done"


def test_killed_worker_mid_drive_is_recovered_and_nothing_is_lost(fresh_service):
    fresh_service.start_server(worker=False)
    # Long enough (seconds of work) to be caught mid-drive; the kill lands within 10 ms.
    long_drive = simulated(seconds=300.0, seed=22, wheels=("FL", "FR", "RL", "RR"))
    short_drive = simulated(seconds=15.0, seed=23)
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        first = upload(api, vehicle["id"], parquet_bytes(long_drive), "long.parquet")
        second = upload(api, vehicle["id"], parquet_bytes(short_drive), "short.parquet")
        worker = fresh_service.start_worker()
        deadline = time.monotonic() + 60
        while api.get(f"/api/drives/{first}").json()["status"] != "processing":
            assert time.monotonic() < deadline, "the worker never picked the drive up"
            time.sleep(0.01)
        os.killpg(worker.pid, signal.SIGKILL)  # mid-drive: no cleanup of any kind
        worker.wait()
        stuck = api.get(f"/api/drives/{first}").json()
        assert stuck["status"] == "processing" and stuck["attempts"] == 1

        fresh_service.start_worker()  # its reaper finds the stale heartbeat and queues again
        done = wait_for(api, first, timeout=180)
        assert done["status"] == "done", done
        assert done["attempts"] == 2
        assert set(done["wheels"]) == {"FL", "FR", "RL", "RR"}
        assert all(w["resonance_hz_mean"] for w in done["wheels"].values())
        assert wait_for(api, second)["status"] == "done"
        drives = api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json()
        assert sorted(d["id"] for d in drives) == sorted([first, second]), "none lost or doubled"


@pytest.mark.parametrize(
    "backend", [SQLITE], indirect=True
)  # process supervision: no backend in it
@pytest.mark.parametrize("bad", ["ftp://queue", "redis"])
def test_a_bad_queue_url_is_refused_at_start(fresh_service, bad):
    fresh_service.env["TPMS_QUEUE_URL"] = bad
    proc = fresh_service.start_worker()
    assert proc.wait(timeout=60) != 0
    log = (fresh_service.data_dir / "worker.log").read_text()
    assert "TPMS_QUEUE_URL must be a redis:// URL" in log


def children(pid: int) -> list[int]:
    """The live child processes of `pid` (from /proc: no helper process of our own)."""
    found = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with (
            contextlib.suppress(FileNotFoundError),  # a thread that has just ended
            open(f"/proc/{pid}/task/{task}/children") as fh,
        ):
            found += [int(c) for c in fh.read().split()]
    return found


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[1][0] != "Z"  # a zombie is dead, only not yet reaped
    except FileNotFoundError:
        return False


def wait_until(predicate, timeout=30.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def embedded_worker(server_pid: int, other_than: int | None = None) -> int:
    """The server's one live child, once there is one (and it is not `other_than`).

    /proc is read once per poll: between two reads the worker may die or be replaced,
    and a test that read it twice failed in CI on exactly that race."""
    found: list[int] = []

    def one_new_child() -> bool:
        found[:] = [pid for pid in children(server_pid) if pid != other_than and alive(pid)]
        return len(found) == 1

    wait_until(one_new_child, what="the embedded worker")
    return found[0]


@pytest.mark.parametrize(
    "backend", [SQLITE], indirect=True
)  # process supervision: no backend in it
def test_serve_restarts_its_worker_when_it_dies_and_says_why(fresh_service):
    fresh_service.start_server()
    server = fresh_service.procs[0]
    first = embedded_worker(server.pid)
    os.kill(first, signal.SIGKILL)  # as the kernel's OOM killer would
    embedded_worker(server.pid, other_than=first)  # the restart
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        drive_id = upload(api, vehicle["id"], parquet_bytes(simulated(seconds=12.0, seed=24)))
        assert wait_for(api, drive_id)["status"] == "done", "the new worker takes the uploads"
    log = (fresh_service.data_dir / "server.log").read_text()
    assert "embedded worker killed by SIGKILL; starting another" in log


@pytest.mark.parametrize(
    "backend", [SQLITE], indirect=True
)  # process supervision: no backend in it
@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_stopping_serve_stops_its_worker(fresh_service, how):
    fresh_service.start_server()
    server = fresh_service.procs[0]
    worker = embedded_worker(server.pid)
    os.kill(server.pid, how)  # the server alone, as Ctrl-C or a service manager would
    server.wait(timeout=30)
    wait_until(lambda: not alive(worker), timeout=30, what="the worker to stop with serve")


@pytest.mark.parametrize(
    "backend", [SQLITE], indirect=True
)  # process supervision: no backend in it
def test_serve_gives_up_with_status_1_when_its_worker_keeps_dying(fresh_service):
    fresh_service.start_server()
    server = fresh_service.procs[0]
    killed: list[int] = []
    while server.poll() is None:
        current = children(server.pid)
        if current and current[0] not in killed and alive(current[0]):
            killed.append(current[0])
            os.kill(current[0], signal.SIGKILL)
        assert len(killed) <= 5, "a sixth worker: serve did not give up"
        time.sleep(0.05)
    assert server.wait(timeout=30) == 1 and len(killed) == 5, killed
    assert (
        "died 5 times within 60 s: giving up" in (fresh_service.data_dir / "server.log").read_text()
    )


def web_processes(server_pid: int) -> list[int]:
    """serve's uvicorn web processes (multiprocessing spawn children), not its worker."""
    found = []
    for pid in children(server_pid):
        with contextlib.suppress(FileNotFoundError), open(f"/proc/{pid}/cmdline", "rb") as fh:
            if b"multiprocessing.spawn" in fh.read():
                found.append(pid)
    return found


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_serve_runs_several_web_processes_and_they_all_end_with_it(tmp_path, how):
    svc = make_service(tmp_path / "data", TPMS_WEB_PROCESSES="2")
    svc.start_server()
    server = svc.procs[0]
    try:
        wait_until(lambda: len(web_processes(server.pid)) == 2, what="two web processes")
        web = web_processes(server.pid)
        worker = next(p for p in children(server.pid) if p not in web)
        for pid in web:  # app.core.memory: capped in serve, inherited at exec
            with open(f"/proc/{pid}/environ", "rb") as fh:
                assert b"MALLOC_ARENA_MAX=2" in fh.read().split(b"\0"), f"process {pid}"
        # The worker is a fork of serve (its environ file is serve's at exec, so it says
        # nothing of the cap): it caps itself first thing (app.worker.runner).
        assert Path(f"/proc/{worker}/comm").read_text().strip() == "app worker", worker
        jobs = job_server(worker)  # and its job server a fork of it, not a new interpreter
        assert Path(f"/proc/{jobs}/comm").read_text().strip() == "app jobs", jobs
        with svc.client() as api:  # every request answered, whichever process takes it
            vehicle = api.post("/api/vehicles", json=v70()).json()
            drive_id = upload(api, vehicle["id"], parquet_bytes(simulated(seconds=12.0, seed=25)))
            assert wait_for(api, drive_id)["status"] == "done"
            statuses = {api.get(f"/api/drives/{drive_id}").status_code for _ in range(40)}
            assert statuses == {200}, statuses
        os.kill(web[0], signal.SIGKILL)  # a web process that dies is replaced
        wait_until(
            lambda: len(web_processes(server.pid)) == 2 and web[0] not in web_processes(server.pid),
            what="a new web process",
        )
        everyone = [*web_processes(server.pid), worker]
        os.kill(server.pid, how)
        server.wait(timeout=30)
        wait_until(
            lambda: not any(alive(p) for p in everyone), timeout=30, what="all to end with serve"
        )
    finally:
        svc.stop()


def test_an_execd_serve_forks_its_worker_and_the_worker_its_job_server(tmp_path):
    """As `make run` and the container start it: serve a new interpreter (here its worker has
    to import what it needs itself, which a serve forked from the tests' prefork server has
    already), its worker a fork of it, the job server a fork of the worker."""
    svc = make_service(tmp_path / "data")
    svc.launcher = ["env"]  # exec'd, not forked from the tests' prefork server
    svc.start_server()
    try:
        server = svc.procs[0]
        worker = embedded_worker(server.pid)
        assert Path(f"/proc/{worker}/comm").read_text().strip() == "app worker", worker
        assert b"-m\0app\0serve" in Path(f"/proc/{worker}/cmdline").read_bytes(), "a fork"
        jobs = job_server(worker)
        assert Path(f"/proc/{jobs}/comm").read_text().strip() == "app jobs", jobs
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            drive_id = upload(api, vehicle["id"], parquet_bytes(simulated(seconds=12.0, seed=26)))
            done = wait_for(api, drive_id)
            assert done["status"] == "done", done
        log = (svc.data_dir / "server.log").read_text()
        assert f"embedded worker started (pid {worker}, forked)" in log, log[-2000:]
    finally:
        svc.stop()
