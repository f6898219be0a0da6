"""The security and fault probe of issue 22, rerun: each attack against a real server on
127.0.0.1, and what it got.

    python -m bench.probe [--output docs/probe.md]

Each row is one attack as the probe sent it, the answer it got before the fix (from the
issue), and the answer now, measured here. Attacks that need the machine itself (a full disk,
a PostgreSQL outage, concurrent admins) have tests instead: docs/reliability.md names them.
"""

from __future__ import annotations

import argparse
import http.client
import json
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime
from pathlib import Path
from urllib.parse import urlsplit

import httpx

from app.pipeline._report import emit
from bench.localserver import Served, local_server


def vehicle(api: httpx.Client) -> dict:
    """A new vehicle of its own for one probe."""
    made = api.post(
        "/api/vehicles",
        json={"name": f"probe {time.monotonic_ns()}", "teeth": 48, "clock_period_s": 4e-7},
    )
    made.raise_for_status()
    return made.json()


Probe = Callable[[Served], str]


def redos(served: Served) -> str:
    """An upload whose own channel map is a backtracking pattern, against a 40-character
    label (`re` needs ~2**40 steps); and /healthz from another client meanwhile."""
    rows = "wheel,counter\nFL,1\nFL,100\n" + "a" * 40 + "!,5\nFL,200\n"
    with served.client(timeout=60) as api:
        target = vehicle(api)
        started = time.perf_counter()
        answer = api.post(
            f"/api/vehicles/{target['id']}/drives",
            files={"file": ("redos.csv", rows.encode())},
            data={"channel_map": json.dumps({"FR": "(a+)+"})},
        )
        took_s = time.perf_counter() - started
        health_s = _timed(lambda: httpx.get(served.url + "/healthz", timeout=60))
    return f"{answer.status_code} after {took_s:.2f} s; /healthz meanwhile {health_s:.2f} s"


def parallel_logins(served: Served) -> str:
    """60 logins at once for one account, 59 wrong and 1 right (limit: 5 per account)."""
    name, password = _user(served, "viewer")
    tries = ["guess-guess"] * 59 + [password]
    start = threading.Barrier(len(tries))

    def attempt(given: str) -> int:
        with httpx.Client(base_url=served.url, timeout=60) as client:
            start.wait()
            return client.post(
                "/api/auth/login", json={"name": name, "password": given}
            ).status_code

    with ThreadPoolExecutor(len(tries)) as pool:
        counted = Counter(pool.map(attempt, tries))
    return ", ".join(f"{n} x {code}" for code, n in sorted(counted.items()))


def open_redirect(served: Served) -> str:
    """`/login?next=` with a tab, a newline and a backslash before //evil.example."""
    answers = []
    for sent in ("%2F%09%2Fevil.example%2F", "%2F%0A%2Fevil.example%2F", "%2F%0D%5Cevil.example"):
        response = httpx.get(f"{served.url}/login?next={sent}", timeout=30)
        answers.append(f"{response.status_code} -> {response.headers.get('location', '(page)')}")
    return "; ".join(answers)


def tokens_per_user(served: Served) -> str:
    """A viewer's tokens: how many it may hold, and whether they share one allowance."""
    _, _ = _user(served, "viewer")
    with served.client() as api:
        users = api.get("/api/users", params={"limit": 1000}).json()
        viewer = next(u for u in users if u["role"] == "viewer")
        made = 0
        while made < 200:
            response = api.post("/api/tokens", json={"name": f"t{made}", "user_id": viewer["id"]})
            if response.status_code != 201:
                return f"{made} tokens, then {response.status_code}: {response.json()['detail']}"
            made += 1
    return f"{made} tokens, no limit"


def nul_file_name(served: Served) -> str:
    boundary = "probe"
    body = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a\x00b.csv"\r\n'
        "Content-Type: text/csv\r\n\r\nwheel,counter\nFL,1\n"
        f"\r\n--{boundary}--\r\n"
    ).encode()
    with served.client() as api:
        target = vehicle(api)
        response = api.post(
            f"/api/vehicles/{target['id']}/drives",
            content=body,
            headers={"content-type": f"multipart/form-data; boundary={boundary}"},
        )
    return f"{response.status_code}: {response.json()['detail']}"


def early_refusal(served: Served) -> str:
    """A 5.4 MB upload to a vehicle that does not exist, with urllib and http.client."""
    boundary = "probe"
    rows = b"".join(b"FL,%d\n" % (i % 65536) for i in range(600_000))
    body = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n'
        "Content-Type: text/csv\r\n\r\nwheel,counter\n".encode()
        + rows
        + f"\r\n--{boundary}--\r\n".encode()
    )
    headers = served.headers | {"Content-Type": f"multipart/form-data; boundary={boundary}"}
    path = "/api/vehicles/999999/drives"
    try:
        urllib.request.urlopen(
            urllib.request.Request(served.url + path, data=body, headers=headers), timeout=60
        )
        seen = "accepted?"
    except urllib.error.HTTPError as exc:
        seen = f"urllib {exc.code}"
    except OSError as exc:
        seen = f"urllib {exc}"
    parts = urlsplit(served.url)
    connection = http.client.HTTPConnection(parts.hostname or "127.0.0.1", parts.port, timeout=60)
    try:
        connection.request("POST", path, body=body, headers=headers)
        seen += f", http.client {connection.getresponse().status}"
    except OSError as exc:
        seen += f", http.client {exc}"
    finally:
        connection.close()
    return seen


def audit_wildcard(served: Served) -> str:
    with served.client() as api:
        total = api.get("/api/audit", params={"limit": 1}).headers["x-total-count"]
        matched = api.get("/api/audit", params={"action": "%", "limit": 1})
    return f"?action=% matches {matched.headers['x-total-count']} of {total} events"


PROBES: list[tuple[str, str, Probe]] = [
    ("1 ReDoS: channel_map (a+)+ on an upload", "422 after 59 s; /healthz 58 s", redos),
    ("2 60 parallel logins, 1 right", "43 x 401, 16 x 429, 1 x 200", parallel_logins),
    ("3 /login?next= with tab/newline/backslash", "sent to evil.example", open_redirect),
    ("4 tokens a viewer may create", "100 tokens, each its own allowance", tokens_per_user),
    ("11 NUL in the upload's file name", "500 (PostgreSQL)", nul_file_name),
    ("12 5.4 MB upload to a missing vehicle", "urllib: connection reset", early_refusal),
    ("14 audit filter ?action=%", "every event", audit_wildcard),
]


def _timed(call: Callable[[], object]) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


def _user(served: Served, role: str) -> tuple[str, str]:
    name, password = f"probe-{role}", "probe-password-1"
    with served.client() as api:
        api.post("/api/users", json={"name": name, "role": role, "password": password})
    return name, password


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.probe", description=__doc__)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="tpms-probe-") as tmp:
        # The real rate limit and login throttle (local_server lifts the rate limit).
        env = {"TPMS_WEB_PROCESSES": "2", "TPMS_RATE_LIMIT_PER_S": "20"}
        env["TPMS_RATE_LIMIT_BURST"] = "200"
        with local_server(Path(tmp) / "data", env=env) as served:
            for what, before, probe in PROBES:
                rows.append((what, before, probe(served)))
    lines = [
        "# The issue 22 probe, rerun",
        "",
        f"`python -m bench.probe` on this machine, {datetime.now():%Y-%m-%d}: a server on "
        "127.0.0.1 with two web processes and the default limits. 'Before' is what the probe "
        "found (issue 22); 'now' is measured in this run.",
        "",
        "| defect: attack | before | now |",
        "|---|---|---|",
        *(f"| {what} | {before} | {now} |" for what, before, now in rows),
        "",
    ]
    emit("\n".join(lines), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
