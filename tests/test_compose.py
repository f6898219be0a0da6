"""docker-compose.yml and the Dockerfile, checked without a Docker engine (none runs in CI):
the file's services, health checks, volumes and commands against the app's real CLI and
settings; then the same topology run as plain processes on real PostgreSQL and Redis: the
one-shot migrate, one web server and two workers sharing one data directory."""

from __future__ import annotations

import ipaddress
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import yaml

from app.cli import build_parser
from app.core.config import Settings
from tests.service.conftest import REPO, free_port, wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70

COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
APP_SERVICES = ("migrate", "web", "worker")


def command_of(service: str) -> list[str]:
    command = SERVICES[service]["command"]
    return shlex.split(command) if isinstance(command, str) else list(command)


def test_the_compose_file_has_the_scaled_out_topology():
    assert {"postgres", "redis", "minio", "migrate", "web", "worker"} <= set(SERVICES)
    for name in ("postgres", "redis", "minio"):
        assert SERVICES[name]["healthcheck"]["test"], f"{name} has no health check"
        volumes = [v.split(":")[0] for v in SERVICES[name]["volumes"]]
        assert all(v in COMPOSE["volumes"] for v in volumes), f"{name}: {volumes} not declared"
    for name in APP_SERVICES:
        service = SERVICES[name]
        assert service["build"] == ".", f"{name} is not built from the Dockerfile"
        needs = service["depends_on"]
        for backend in ("postgres", "redis", "minio"):
            assert needs[backend]["condition"] == "service_healthy", (name, needs)
        if name != "migrate":
            assert needs["migrate"]["condition"] == "service_completed_successfully", name
            # Scalable: no fixed container name and no host port of their own.
            assert "container_name" not in service and "ports" not in service, name
    assert SERVICES["migrate"]["restart"] == "no", "a one-shot step must not be restarted"
    assert "healthcheck" in SERVICES["web"], "web has no health check"
    assert "/healthz" in " ".join(SERVICES["web"]["healthcheck"]["test"])


def test_forwarded_headers_are_trusted_from_the_proxy_alone():
    """Issue 22, defect 6: with "*", anything that reached a web container could forge its
    address and pass the per-address limits."""
    trusted = SERVICES["web"]["environment"]["TPMS_FORWARDED_ALLOW_IPS"]
    assert "*" not in trusted and "," not in trusted, trusted
    proxy_networks = SERVICES["proxy"]["networks"]
    (shared,) = [n for n in proxy_networks if n in SERVICES["web"]["networks"]]
    assert proxy_networks[shared]["ipv4_address"] == trusted, "the proxy's own fixed address"
    subnet = ipaddress.ip_network(COMPOSE["networks"][shared]["ipam"]["config"][0]["subnet"])
    assert ipaddress.ip_address(trusted) in subnet
    for name, service in SERVICES.items():
        networks = service.get("networks") or {}
        if name != "proxy" and isinstance(networks, dict):
            fixed = [n for n, given in networks.items() if (given or {}).get("ipv4_address")]
            assert not fixed, f"{name} has a fixed address of its own on {fixed}"


def test_web_and_workers_share_the_uploads_volume_at_the_data_dir():
    mounts = {}
    for name in APP_SERVICES:
        env = SERVICES[name]["environment"]
        (volume,) = [v for v in SERVICES[name]["volumes"] if v.endswith(":" + env["TPMS_DATA_DIR"])]
        mounts[name] = volume
        assert volume.split(":")[0] in COMPOSE["volumes"], volume
    assert mounts["web"] == mounts["worker"], "a second replica would answer 404 for /file"


@pytest.mark.parametrize("service", APP_SERVICES)
def test_each_command_is_one_the_cli_accepts(service):
    command = command_of(service)
    assert command[:3] == ["python", "-m", "app"], command
    args = build_parser().parse_args(command[3:])  # SystemExit (a failure) if it is not
    expected = {"migrate": "migrate", "web": "serve", "worker": "worker"}[service]
    assert args.command == expected, command
    if service == "web":
        assert args.no_worker and args.host == "0.0.0.0", "workers scale on their own"


@pytest.mark.parametrize("service", APP_SERVICES)
def test_every_setting_the_compose_file_gives_is_a_real_setting(service):
    known = {f"TPMS_{name.upper()}" for name in Settings.model_fields} | BOTO3_SETTINGS
    given = set(SERVICES[service]["environment"])
    assert given <= known, f"not settings of the app: {sorted(given - known)}"
    resolved = {
        key.removeprefix("TPMS_").lower(): re.sub(r"\$\{(\w+):-([^}]*)\}", r"\2", value)
        for key, value in SERVICES[service]["environment"].items()
        if key.startswith("TPMS_")
    }
    settings = Settings(**resolved)  # the values validate, too
    assert settings.sqlalchemy_url.startswith("postgresql+psycopg://"), settings.sqlalchemy_url
    assert settings.blob_url and settings.blob_url.startswith("s3://"), "originals in MinIO"
    endpoint = SERVICES[service]["environment"]["AWS_ENDPOINT_URL"]
    assert endpoint.startswith("http://minio:"), endpoint


# What boto3 reads itself (the blob store's endpoint and credentials), beside TPMS_*.
BOTO3_SETTINGS = {
    "AWS_ENDPOINT_URL",
    "AWS_ACCESS_KEY_ID",
    "AWS_SECRET_ACCESS_KEY",
    "AWS_DEFAULT_REGION",
}


def test_the_dockerfile_installs_the_backends_and_ships_what_the_app_reads():
    dockerfile = (REPO / "Dockerfile").read_text()
    assert "'.[postgres,redis,s3]'" in dockerfile, "the image needs psycopg, redis and boto3"
    for needed in ("app", "migrations", "static", "alembic.ini"):
        assert re.search(rf"^COPY {re.escape(needed)}\b", dockerfile, re.M), needed
        assert (REPO / needed).exists(), needed
    # numba's cache is built into the image, where the runtime user may write (else numba
    # ignores it): after the code is copied, before USER.
    warm = dockerfile.index("RUN python -m app.pipeline.warmup")
    assert dockerfile.index("COPY app ") < warm < dockerfile.index("USER tpms"), "warm-up order"
    assert "chown -R tpms app/pipeline/__pycache__" in dockerfile[warm:], "cache owned by tpms"
    cmd = re.search(r"^CMD (\[.*\])$", dockerfile, re.M)
    assert cmd, "CMD in exec form (so the app gets SIGTERM itself)"
    assert build_parser().parse_args(yaml.safe_load(cmd.group(1))[3:]).command == "serve"


BOOTSTRAP_TOKEN = "compose-test-" + "0" * 40


def _process_env(service: str, backend: dict[str, str], data_dir: Path) -> dict[str, str]:
    """The compose environment of `service` with its hosts replaced by the test servers."""
    env = dict(SERVICES[service]["environment"]) | backend  # database and queue
    env["TPMS_DATA_DIR"] = str(data_dir)  # the shared volume
    env |= {"TPMS_HEARTBEAT_S": "0.5", "TPMS_STALE_AFTER_S": "3", "PYTHONUNBUFFERED": "1"}
    env["TPMS_BOOTSTRAP_TOKEN"] = BOOTSTRAP_TOKEN  # compose leaves it to the operator
    return os.environ | env


def test_the_compose_topology_runs_as_processes_one_web_and_two_workers(tmp_path, backends):
    backend = backends.env()
    data_dir = tmp_path / "uploads-volume"
    procs: list[subprocess.Popen] = []

    def start(service: str, command: list[str], name: str) -> subprocess.Popen:
        with (tmp_path / f"{name}.log").open("ab") as log:  # the child keeps its own copy
            proc = subprocess.Popen(
                [sys.executable, *command[1:]],
                cwd=REPO,
                env=_process_env(service, backend, data_dir),
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        procs.append(proc)
        return proc

    try:
        migrated = start("migrate", command_of("migrate"), "migrate").wait(timeout=120)
        assert migrated == 0, (tmp_path / "migrate.log").read_text()
        port = free_port()
        web = command_of("web")
        web[web.index("--host") + 1] = "127.0.0.1"  # loopback only, on a free port
        web[web.index("--port") + 1] = str(port)
        start("web", web, "web")
        for i in (1, 2):
            start("worker", command_of("worker"), f"worker-{i}")
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                health = httpx.get(url + "/healthz", timeout=2).json()
                if health["workers"].get("alive", 0) == 2:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "web and two workers did not come up"
            time.sleep(0.2)
        assert health["status"] == "ok" and health["database"]["backend"] == "postgresql"
        auth = {"Authorization": f"Bearer {BOOTSTRAP_TOKEN}"}
        with httpx.Client(base_url=url, timeout=60, headers=auth) as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            ids = []
            for seed in range(60, 68):
                body = parquet_bytes(simulated(seconds=20.0, seed=seed))
                response = api.post(
                    f"/api/vehicles/{vehicle['id']}/drives",
                    files={"file": (f"{seed}.parquet", body)},
                )
                assert response.status_code == 202, response.text
                ids.append(response.json()["id"])
            done = [wait_for(api, drive_id) for drive_id in ids]
            assert [d["status"] for d in done] == ["done"] * len(ids), done
            assert all(d["attempts"] == 1 for d in done), "each drive processed once"
            original = api.get(f"/api/drives/{ids[0]}/file")
            assert original.status_code == 200 and original.content.startswith(b"PAR1")
        for i in (1, 2):
            log = (tmp_path / f"worker-{i}.log").read_text()
            assert re.search(r"drive=\d+: done", log), f"worker {i} processed nothing"
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, 15)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, 9)
                proc.wait()
