"""`python -m app serve` as a child process on a free loopback port, for the benchmarks."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

from app.core.keepalive import CLIENT_LIMITS
from bench.localbackends import free_port
from bench.suite_processes import proc_stat

# Headless Chromium as the benchmarks and end-to-end tests run it. Without the
# background-networking flags it keeps dialling Google on this closed network.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def wait_for_js(page, expression: str, timeout_ms: float = 30_000) -> None:
    """Until `expression` is truthy in `page`. Playwright's wait_for_function evaluates its
    predicate with eval() inside the page, which the app's Content-Security-Policy refuses
    (no 'unsafe-eval'); page.evaluate comes in through the DevTools protocol instead."""
    deadline = time.monotonic() + timeout_ms / 1000
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise TimeoutError(f"still false after {timeout_ms:.0f} ms: {expression}")
        page.wait_for_timeout(50)


@dataclass(frozen=True)
class Served:
    """A running local server: its base URL and an admin token (its TPMS_BOOTSTRAP_TOKEN)."""

    url: str
    token: str

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def client(self, timeout: float = 120) -> httpx.Client:
        return httpx.Client(
            base_url=self.url, timeout=timeout, headers=self.headers, limits=CLIENT_LIMITS
        )


@contextmanager
def local_server(
    data_dir: Path, *, env: dict[str, str] | None = None, workers: int = 0
) -> Iterator[Served]:
    """Serve from `data_dir`. `workers` = 0: the embedded worker; more: a web server without
    one and that many `worker` processes (the scaled-out shape). `env`: more TPMS_* settings
    (e.g. a PostgreSQL database and a Redis queue). The benchmarks measure the app, not the
    rate limit or the uploads a user may stream at once: they are set out of reach unless
    `env` says otherwise."""
    data_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    token = "bench-" + secrets.token_hex(24)
    env = (
        os.environ
        | {
            "TPMS_DATA_DIR": str(data_dir),
            "TPMS_BOOTSTRAP_TOKEN": token,
            "TPMS_RATE_LIMIT_PER_S": "1000000",
            "TPMS_RATE_LIMIT_BURST": "1000000",
            "TPMS_MAX_UPLOADS_PER_USER": "100000",
        }
        | (env or {})
    )
    serve = [sys.executable, "-m", "app", "serve", "--port", str(port)]
    with (data_dir / "server.log").open("ab") as log:
        server = subprocess.Popen(
            serve + (["--no-worker"] if workers else []),
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        extra = [
            subprocess.Popen(
                [sys.executable, "-m", "app", "worker"],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            for _ in range(workers)
        ]
    (data_dir / "server.pid").write_text(str(server.pid))  # for the memory benchmark
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise RuntimeError(f"server did not start; see {data_dir / 'server.log'}")
            time.sleep(0.1)
        yield Served(base, env["TPMS_BOOTSTRAP_TOKEN"])
    finally:
        for proc in [server, *extra]:
            os.killpg(proc.pid, signal.SIGTERM)
        for proc in [server, *extra]:
            proc.wait(timeout=60)


def _cpu_s(root_pid: int) -> float:
    """CPU seconds used so far by `root_pid` and every process below it (the web process, its
    embedded worker and the worker's job processes)."""
    stats = {
        int(path.parent.name): stat
        for path in Path("/proc").glob("[0-9]*/stat")
        if (stat := proc_stat(path.parent.name)) is not None
    }
    below = {root_pid}
    grew = True
    while grew:
        grew = False
        for pid, (parent, _, _) in stats.items():
            if parent in below and pid not in below:
                below.add(pid)
                grew = True
    return sum(stats[pid][1] for pid in below if pid in stats)


def wait_idle(server_pid: int, *, quiet_s: float = 3.0, timeout_s: float = 600.0) -> None:
    """Until the server and its worker have finished what a benchmark's set-up set off
    (judging, the change scans, moving originals to their columns): a page timed meanwhile
    measures the contention for the two cores, not the page. Idle: under 2 % of a core over
    `quiet_s`. `server_pid`: the data directory's `server.pid` (`local_server` writes it)."""
    deadline = time.monotonic() + timeout_s
    before = _cpu_s(server_pid)
    while time.monotonic() < deadline:
        time.sleep(quiet_s)
        now = _cpu_s(server_pid)
        if now - before < 0.02 * quiet_s:
            return
        before = now
