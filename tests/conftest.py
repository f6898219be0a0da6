"""Fixtures every test package may use: the backends a service runs on; and the tiers.

Tiers (markers, `make test-fast` runs what has none of them):

* ``e2e``: a real browser against a real server (everything under tests/e2e);
* ``service``: starts real server or worker processes (a test that uses the `service` or
  `fresh_service` fixture is marked by itself; modules that start them otherwise say so);
* ``postgres``: needs the PostgreSQL and Redis servers (the `postgres+redis` backend, or the
  `backends` fixture), marked by itself;
* ``slow``: in-process, but seconds each (a subprocess of its own, a benchmark, a fuzzer).

The service tests run once per backend: SQLite files (one machine), and PostgreSQL + Redis
(scaled out), each a real server started for the session (`bench.localbackends`). A test that is
about SQLite itself says so with ``@pytest.mark.parametrize("backend", ["sqlite"],
indirect=True)``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.core import migrate
from app.core.config import Settings
from app.core.db import Database
from bench.localbackends import Backends

SQLITE = "sqlite"
POSTGRES_REDIS = "postgres+redis"


TIERS = ("e2e", "service", "postgres", "slow")
SERVICE_FIXTURES = {"service", "fresh_service"}
TESTS = Path(__file__).resolve().parent


# The modules that take longest (minutes, under pytest-xdist; ranked by a TPMS_SUITE_CPU run's
# wall time per module), run first: `make test` hands whole modules to its workers in this
# order (--no-loadscope-reorder), and one of these started last would run alone at the end
# while the other workers idle.
LONGEST_FIRST = (
    "service/test_worker.py",
    "service/test_scale_out.py",
    "service/test_commands.py",
    "service/test_openapi_conformance.py",
    "service/test_limits.py",
    "service/test_user_commands.py",
    "pipeline/test_commands.py",
    "service/test_calibrations_api.py",
    "service/test_access.py",
    "e2e/test_real_users.py",
    "e2e/test_dashboard.py",
    "e2e/test_pages_say.py",
    "service/test_reprocessing.py",
    "service/test_drives_api.py",
    "service/test_upload_command.py",
    "service/test_bad_input.py",
    "service/test_originals.py",
    "service/test_fleet_api.py",
    "e2e/test_calibration_flow.py",
    "service/test_audit.py",
    "service/test_logging.py",
    "pipeline/test_kernel_cache.py",
)


def _run_order(item: pytest.Item) -> tuple[int, int]:
    """Every SQLite test before every PostgreSQL one, as pytest orders them itself (the session's
    server for one backend stops before the other's starts, once); within each, the longest
    modules first."""
    params = getattr(getattr(item, "callspec", None), "params", {})
    backend = 1 if params.get("backend") == POSTGRES_REDIS else 0
    path = Path(str(item.fspath)).resolve()
    for rank, module in enumerate(LONGEST_FIRST):
        if path == TESTS / module:
            return backend, rank
    return backend, len(LONGEST_FIRST) + (0 if item.get_closest_marker("service") else 1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.fspath)).resolve()
        fixtures = set(getattr(item, "fixturenames", ()))
        params = getattr(getattr(item, "callspec", None), "params", {})
        if TESTS / "e2e" in path.parents:
            item.add_marker(pytest.mark.e2e)
            item.add_marker(pytest.mark.service)
        if (fixtures - set(params)) & SERVICE_FIXTURES:
            item.add_marker(pytest.mark.service)
        if params.get("backend") == POSTGRES_REDIS or "backends" in fixtures:
            item.add_marker(pytest.mark.postgres)
    items.sort(key=_run_order)  # stable: within a rank, the order pytest collected


@pytest.fixture(scope="session")
def backends() -> Iterator[Backends]:
    missing = [m for m in ("psycopg", "redis") if importlib.util.find_spec(m) is None]
    missing += [p for p in ("redis-server", "runuser") if shutil.which(p) is None]
    if not list(Path("/usr/lib/postgresql").glob("*/bin/initdb")):
        missing.append("initdb")
    if missing:
        why = (
            f"the postgres+redis tests need {', '.join(missing)}: `pip install -e "
            "'.[dev,postgres,redis]'` and `make backends` (Debian's postgresql, redis-server)"
        )
        # `make test` sets it: there a missing backend is a failure, never a quiet skip.
        if os.environ.get("TPMS_REQUIRE_BACKENDS") == "1":
            pytest.fail(why)
        pytest.skip(why)
    servers = Backends.start()
    yield servers
    servers.stop()


@pytest.fixture(scope="session", params=[SQLITE, POSTGRES_REDIS])
def backend(request) -> str:
    return request.param


@pytest.fixture
def backend_env(backend, request) -> dict[str, str]:
    """TPMS_* settings that put a new service on `backend`: a database and a queue of its own."""
    if backend == SQLITE:
        return {}
    return request.getfixturevalue("backends").env()


@pytest.fixture
def db(tmp_path, backend_env) -> Iterator[Database]:
    """A database of the test's own on `backend` (a SQLite file in its tmp_path, or a fresh
    PostgreSQL database), migrated to the newest schema: for tests of services and
    repositories without a server."""
    settings = Settings(data_dir=tmp_path, database_url=backend_env.get("TPMS_DATABASE_URL"))
    migrate.upgrade(settings)
    database = Database.from_settings(settings)
    yield database
    database.dispose()


# The simulated drives the run has made (tests/service/drive_files.scenario_parquet): one
# directory for the whole run, made by the process that starts it (pytest-xdist's workers inherit
# its environment) and removed by that process at the end.
DRIVE_CACHE_ENV = "TPMS_TEST_DRIVE_CACHE"
_drive_cache_made: Path | None = None


def pytest_configure(config: pytest.Config) -> None:
    global _drive_cache_made
    if not os.environ.get(DRIVE_CACHE_ENV):
        _drive_cache_made = Path(tempfile.mkdtemp(prefix="tpms-test-drives-"))
        os.environ[DRIVE_CACHE_ENV] = str(_drive_cache_made)


def pytest_unconfigure(config: pytest.Config) -> None:
    if _drive_cache_made is not None:
        shutil.rmtree(_drive_cache_made, ignore_errors=True)
        os.environ.pop(DRIVE_CACHE_ENV, None)


# `TPMS_SUITE_CPU=<file>`: one JSON line per test with the CPU seconds it cost, its own and its
# reaped child processes' (servers, workers, CLIs), for bench/suite_cpu.py's ranking. The suite's
# cost is CPU on a 2-core machine, not wall time, which other tests stretch.
_CPU_LOG = os.environ.get("TPMS_SUITE_CPU")


def _cpu_s() -> float:
    own, children = (
        resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not _CPU_LOG:
        yield
        return
    cpu0, wall0 = _cpu_s(), time.monotonic()
    yield
    line = {
        "test": item.nodeid,
        "cpu_s": _cpu_s() - cpu0,
        "wall_s": time.monotonic() - wall0,
        "worker": os.environ.get("PYTEST_XDIST_WORKER", "-"),
        "ended_at": time.time(),
    }
    with open(_CPU_LOG, "a") as log:
        log.write(json.dumps(line) + "\n")
