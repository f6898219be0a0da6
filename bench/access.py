"""What telling who is asking costs a request: each credential against the same request.

    python -m bench.access [--requests 400] [--output docs/access-benchmark.md]

On a real server (SQLite, loopback), the same small read (`GET /api/vehicles/{id}`) is sent with
each kind of credential, interleaved so the machine's noise falls on all alike:

* the bootstrap token: compared in memory, no database read (the baseline);
* a user's API token: its hash looked up with its owner (one indexed join), and `last_used_at`
  written at most once a minute;
* a browser session cookie: the same, on the session table.

Medians (and 90th percentiles) per request, and each as a ratio of the baseline. Then one login
(argon2id verify + a session row), which is made slow on purpose.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import httpx

from app.pipeline._report import emit
from bench.localserver import local_server


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.access", description=__doc__)
    parser.add_argument("--requests", type=int, default=400)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    with (
        tempfile.TemporaryDirectory(prefix="tpms-access-") as tmp,
        local_server(Path(tmp)) as served,
    ):
        with served.client() as admin:
            vehicle = admin.post(
                "/api/vehicles", json={"name": "bench", "teeth": 48, "clock_period_s": 4e-7}
            ).json()
            password = "bench-password-1"
            user = admin.post(
                "/api/users", json={"name": "bench", "role": "viewer", "password": password}
            ).json()
            token = admin.post("/api/tokens", json={"name": "bench", "user_id": user["id"]}).json()
        url = f"/api/vehicles/{vehicle['id']}"
        clients = {
            "bootstrap token (baseline)": served.client(),
            "user API token": httpx.Client(
                base_url=served.url, headers={"Authorization": f"Bearer {token['token']}"}
            ),
            "session cookie": httpx.Client(base_url=served.url),
        }
        logins = []
        for _ in range(5):
            start = time.perf_counter()
            signed_in = clients["session cookie"].post(
                "/api/auth/login", json={"name": "bench", "password": password}
            )
            logins.append(time.perf_counter() - start)
            assert signed_in.status_code == 200, signed_in.text
        times: dict[str, list[float]] = {name: [] for name in clients}
        for _ in range(20):  # warm-up: connections, caches
            for client in clients.values():
                client.get(url).raise_for_status()
        for _ in range(args.requests):
            for name, client in clients.items():
                start = time.perf_counter()
                client.get(url).raise_for_status()
                times[name].append(time.perf_counter() - start)
        for client in clients.values():
            client.close()
    base = statistics.median(times["bootstrap token (baseline)"])
    lines = [
        "# Access control: cost per request",
        "",
        f"`python -m bench.access --requests {args.requests}`: `GET /api/vehicles/{{id}}` on a",
        "local server (SQLite, one web process, loopback), the credentials interleaved.",
        "",
        "| credential | median | p90 | median / baseline |",
        "|---|---|---|---|",
    ]
    for name, samples in times.items():
        ordered = sorted(samples)
        p90 = ordered[int(0.9 * (len(ordered) - 1))]
        median = statistics.median(samples)
        lines.append(
            f"| {name} | {median * 1e3:.2f} ms | {p90 * 1e3:.2f} ms | {median / base:.2f} |"
        )
    lines += [
        "",
        f"A login (argon2id verify, 64 MiB, 3 passes; then a session row): median "
        f"{statistics.median(logins) * 1e3:.0f} ms of 5, slow on purpose.",
        "",
    ]
    emit("\n".join(lines), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
