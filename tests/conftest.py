"""Fixtures every test package may use: the backends a service runs on.

The service tests run once per backend: SQLite files (one machine), and PostgreSQL + Redis
(scaled out), each a real server started for the session (`tests.backends`). A test that is
about SQLite itself says so with ``@pytest.mark.parametrize("backend", ["sqlite"],
indirect=True)``.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from bench.localbackends import Backends

SQLITE = "sqlite"
POSTGRES_REDIS = "postgres+redis"


@pytest.fixture(scope="session")
def backends() -> Iterator[Backends]:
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
