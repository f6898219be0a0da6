"""Uploads stream straight into the data directory (issue 9, defects 6 and 9): the size limit
holds on the declared length before the body is read and on the bytes while they arrive,
nothing is spooled to the system temp folder, and errors do not echo the input or the server's
paths. A start time with a zone is stored in UTC."""

from __future__ import annotations

import select
import socket
import time

import pytest

from app.core.lingering import DRAIN_BYTES
from tests.service.conftest import make_service, stored_files, wait_for
from tests.service.drive_files import csv_bytes, simulated, v70
from tests.service.test_bad_input import parquet

# Raw sockets against a real server.
pytestmark = pytest.mark.service

BOUNDARY = "tpmsboundary"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A service with a 1 MB upload limit and its own system temp folder, to look into."""
    root = tmp_path_factory.mktemp("small-uploads")
    (root / "tmp").mkdir()
    svc = make_service(root / "data", TPMS_MAX_UPLOAD_MB="1", TMPDIR=str(root / "tmp"))
    svc.start_server(worker=False)
    svc.system_tmp = root / "tmp"
    yield svc
    svc.stop()


def multipart_head(name: str = "big.csv") -> bytes:
    return (
        f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="{name}"\r\n'
        "Content-Type: text/csv\r\n\r\nwheel,counter\r\n"
    ).encode()


def read_response(sock: socket.socket) -> tuple[int, bytes]:
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    length = next(
        int(line.split(b":")[1])
        for line in head.lower().split(b"\r\n")
        if line.startswith(b"content-length:")
    )
    while len(body) < length:
        chunk = sock.recv(65536)
        if not chunk:
            break
        body += chunk
    return int(head.split(b" ", 2)[1]), head + b"\r\n\r\n" + body


def test_a_declared_length_over_the_limit_is_refused_before_the_body_is_read(small):
    with small.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
    with socket.create_connection(("127.0.0.1", small.port), timeout=10) as sock:
        sock.sendall(
            (
                f"POST /api/vehicles/{vehicle['id']}/drives HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {small.admin_token}\r\n"
                f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n"
                f"Content-Length: {300 * 2**20}\r\n\r\n"
            ).encode()
            + multipart_head()
        )
        started = time.monotonic()
        status, response = read_response(sock)  # no more than the head was ever sent
    assert status == 413, response
    assert b"larger than the limit of 1 MB" in response
    assert time.monotonic() - started < 5
    assert stored_files(small) == [] and list(small.system_tmp.iterdir()) == []


# How fast `stream_rows` sends: a fast link (80 Mbit/s), not loopback's gigabytes a second, so
# that what the client has sent when the answer comes measures the server, not the race
# between a parse thread and a memory copy.
STREAM_BYTES_PER_S = 10 * 2**20


def stream_rows(svc, vehicle_id: int, row: bytes, max_bytes: int) -> tuple[int, bytes, int]:
    """POST a chunked CSV upload of `row` repeated, at `STREAM_BYTES_PER_S`, until the server
    answers (or `max_bytes` have been sent): (status, response, bytes of rows sent)."""
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # A small send buffer: what `sent` counts beyond what the server took stays small.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 256 * 2**10)
        sock.settimeout(30)
        sock.connect(("127.0.0.1", svc.port))
        head = multipart_head()
        sock.sendall(
            (
                f"POST /api/vehicles/{vehicle_id}/drives HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {svc.admin_token}\r\n"
                f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n"
                "Transfer-Encoding: chunked\r\n\r\n"
            ).encode()
            + f"{len(head):x}\r\n".encode()
            + head
            + b"\r\n"
        )
        # Each chunk goes whole (a send cut off part-way would break the chunked framing) as
        # long as the server reads, until its answer is there to read. (Before: a send that
        # stalled 10 ms ended the upload, and a busy server that had not yet decided then
        # waited for bytes that never came.)
        chunk = f"{len(row):x}\r\n".encode() + row + b"\r\n"
        started = time.monotonic()
        while sent < max_bytes:
            answered, writable, _ = select.select([sock], [sock], [], 30)
            if answered or not writable:
                break
            try:
                sock.sendall(chunk)
            except (BrokenPipeError, ConnectionResetError, TimeoutError):
                break
            sent += len(row)
            time.sleep(max(0.0, started + sent / STREAM_BYTES_PER_S - time.monotonic()))
        status, response = read_response(sock)
    return status, response, sent


def test_a_body_without_a_length_is_refused_as_soon_as_it_passes_the_limit(small):
    with small.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
    row = b"FL,12345\r\n" * 6554  # 64 KiB a chunk
    status, response, sent = stream_rows(small, vehicle["id"], row, 300 * 2**20)
    assert status == 413, response
    # The limit, the unread body drained before a refusal (so that a client still sending
    # sees the answer, app.core.lingering), and what the loopback socket buffers hold (~7 MB).
    assert sent < 2 * 2**20 + DRAIN_BYTES + 14 * 2**20, f"{sent / 2**20:.0f} MB sent first"
    assert stored_files(small) == [] and list(small.system_tmp.iterdir()) == []


def test_a_csv_over_the_event_limit_is_refused_while_it_streams_in(tmp_path):
    """The CSV is parsed as it arrives: the events-per-wheel limit ends the upload at the first
    parsed block (16 MB), not after the whole body (before: all 200 MB were taken, then 413)."""
    svc = make_service(tmp_path / "data", TPMS_MAX_EVENTS_PER_WHEEL="50000")
    svc.start_server(worker=False)
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
        row = b"FL,12345\r\n" * 6554
        status, response, sent = stream_rows(svc, vehicle["id"], row, 200 * 2**20)
        assert status == 413 and b"TPMS_MAX_EVENTS_PER_WHEEL" in response, response
        # Before: all of it. Now the first block (16 MB) and its parse, the drain and buffers.
        assert sent < 100 * 2**20, f"{sent / 2**20:.0f} MB sent before the refusal"
        assert stored_files(svc) == []
    finally:
        svc.stop()


def test_errors_do_not_echo_a_huge_header_or_the_servers_paths(small):
    with small.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        header = ",".join(f"column_{i}_" + "x" * 50 for i in range(8000))  # ~0.5 MB
        response = api.post(
            f"/api/vehicles/{vehicle['id']}/drives",
            files={"file": ("wide.csv", (header + "\nFL,1\n").encode())},
        )
        assert response.status_code == 422, response.text
        assert len(response.text) < 1000, f"{len(response.text)} characters of echo"
        assert "needs a 'wheel' column" in response.json()["detail"]
        corrupt = api.post(
            f"/api/vehicles/{vehicle['id']}/drives",
            files={"file": ("bad.parquet", b"PAR1" + b"\x00" * 100 + b"PAR1")},
        )
        assert corrupt.status_code == 422, corrupt.text
        detail = corrupt.json()["detail"]
        assert "not a readable Parquet file" in detail
        assert "incoming-" not in detail and str(small.data_dir) not in detail, detail
        assert stored_files(small) == []


def test_a_start_time_with_a_zone_is_stored_in_utc(api):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    response = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        files={"file": ("z.csv", csv_bytes(simulated(seconds=10.0, seed=71)))},
        data={"started_at": "2026-12-05T07:30:00+05:00", "label": "  zoned  "},
    )
    assert response.status_code == 202, response.text
    drive = wait_for(api, response.json()["id"])
    assert drive["started_at"] == "2026-12-05T02:30:00Z", "07:30 at +05:00 is 02:30 UTC"
    assert drive["label"] == "zoned"
    patched = api.patch(
        f"/api/drives/{drive['id']}", json={"started_at": "2026-12-05T07:30:00-01:00"}
    ).json()
    assert patched["started_at"] == "2026-12-05T08:30:00Z"
    naive = api.patch(f"/api/drives/{drive['id']}", json={"started_at": "2026-12-05T07:30:00"})
    assert naive.json()["started_at"] == "2026-12-05T07:30:00Z", "no zone: taken as UTC"


@pytest.mark.parametrize(
    ("data", "files", "message"),
    [
        ({"started_at": "yesterday"}, True, "started_at: not a date-time"),
        ({"label": "x" * 501}, True, "label: at most 500 characters"),
        ({"colour": "red"}, True, "unknown form field 'colour'"),
        ({}, False, "file: a file part is required"),
    ],
)
def test_bad_form_fields_are_named(api, data, files, message):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    kwargs = {"files": {"file": ("f.csv", b"wheel,counter\nFL,1\n")}} if files else {}
    if not files:  # multipart, with only a text part
        kwargs["files"] = {"label": (None, b"no file")}
    response = api.post(f"/api/vehicles/{vehicle['id']}/drives", data=data, **kwargs)
    assert response.status_code == 422, response.text
    assert message in response.json()["detail"], response.json()["detail"]


def test_a_parquet_upload_that_is_not_multipart_is_a_clear_422(api):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    body = parquet({"wheel": ["FL"] * 300, "counter": list(range(300))})
    response = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        content=body,
        headers={"content-type": "application/octet-stream"},
    )
    assert response.status_code == 422
    assert "multipart/form-data with a 'file' part" in response.json()["detail"]


FIRST_UPLOAD = """
import sys
from pathlib import Path
import app.main  # what a web process has imported once it serves
from app.drives import ingest

before = set(sys.modules)
for path in sys.argv[1:]:
    ingest.parse_drive_file(Path(path), counter_bits=16, min_events=192)
print(" ".join(sorted(set(sys.modules) - before)))
"""


def test_the_first_upload_after_a_start_imports_nothing(tmp_path):
    """An import on the first upload is paid by whoever uploads first after every restart
    (pyarrow imported pandas there: 0.3 s). MDF4 is left out on purpose: asammdf is imported
    by the first MDF upload only, so that CSV-only deployments never load it."""
    import subprocess
    import sys

    from tests.service.drive_files import csv_bytes, parquet_bytes, simulated

    drive = simulated(seconds=5.0)
    (tmp_path / "d.csv").write_bytes(csv_bytes(drive))
    (tmp_path / "d.parquet").write_bytes(parquet_bytes(drive))
    out = subprocess.run(
        [sys.executable, "-c", FIRST_UPLOAD, str(tmp_path / "d.csv"), str(tmp_path / "d.parquet")],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert out.stdout.strip() == "", f"imported during the first upload: {out.stdout[:500]}"


def test_stalled_uploads_are_let_go_and_a_user_streams_only_so_many_at_once(tmp_path):
    """Issue 22, defect 7: each slow upload held a thread and 3 descriptors, without end (1,000
    made 1,019 threads). Now an upload that stops sending is answered 408 after
    TPMS_UPLOAD_STALL_S, a user's uploads beyond TPMS_MAX_UPLOADS_PER_USER are 429, and a
    connection whose headers do not arrive in TPMS_HEADER_TIMEOUT_S is 408 and closed."""
    svc = make_service(
        tmp_path / "data",
        TPMS_UPLOAD_STALL_S="2",
        TPMS_MAX_UPLOADS_PER_USER="3",
        TPMS_HEADER_TIMEOUT_S="2",
    )
    svc.start_server(worker=False)
    try:
        engineer = svc.token("engineer")
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
        path = f"/api/vehicles/{vehicle['id']}/drives"
        boundary = "stall"
        head = (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="s.csv"\r\n'
            "Content-Type: text/csv\r\n\r\nwheel,counter\nFL,1\n"
        ).encode()
        host, port = svc.url.removeprefix("http://").split(":")
        stalled = []
        for _ in range(3):
            raw = socket.create_connection((host, int(port)), timeout=30)
            raw.sendall(
                (
                    f"POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Length: 1000000\r\n"
                    f"Authorization: Bearer {engineer}\r\n"
                    f"Content-Type: multipart/form-data; boundary={boundary}\r\n\r\n"
                ).encode()
                + head
            )
            stalled.append(raw)
        time.sleep(0.5)  # all three are streaming
        data = csv_bytes(simulated(seconds=5.0, seed=701))
        with svc.client(engineer) as api:
            fourth = api.post(path, files={"file": ("d.csv", data)})
        assert fourth.status_code == 429 and "3 uploads" in fourth.json()["detail"], fourth.text
        for raw in stalled:
            answer = b""
            while b"stalled" not in answer and (more := raw.recv(65536)):
                answer += more
            assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
            assert b"the upload stalled" in answer
            raw.close()
        with svc.client(engineer) as api:
            assert api.post(path, files={"file": ("d.csv", data)}).status_code == 202
        assert [f for f in stored_files(svc) if "incoming-" in f] == [], "no temp file left"
        assert_slow_headers_are_let_go(svc)
    finally:
        svc.stop()


def assert_slow_headers_are_let_go(svc) -> None:
    """With a header deadline of 2 s: a silent connection and one trickling a header byte every
    0.3 s (each byte reset uvicorn's only timer) are 408 and closed in about 2 s; a request
    whose headers take 1 s, and a kept-alive connection's second request, are served."""
    host, port = svc.url.removeprefix("http://").split(":")

    def closed_after_s(send_slowly: bool) -> tuple[float, bytes]:
        started = time.monotonic()
        raw = socket.create_connection((host, int(port)), timeout=10)
        raw.settimeout(0.3)
        answer = b""
        try:
            if send_slowly:
                raw.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            while time.monotonic() - started < 10:
                if send_slowly:
                    raw.sendall(b"X")  # "X-a: b" one byte at a time, never ended
                try:
                    more = raw.recv(65536)
                except TimeoutError:
                    continue
                if not more:
                    return time.monotonic() - started, answer
                answer += more
        except (BrokenPipeError, ConnectionResetError):
            return time.monotonic() - started, answer
        finally:
            raw.close()
        return time.monotonic() - started, answer

    for slowly in (False, True):
        took_s, answer = closed_after_s(slowly)
        what = "trickling headers" if slowly else "silent"
        assert took_s < 6, f"a {what} connection was held {took_s:.1f} s (deadline 2 s)"
        assert answer.startswith(b"HTTP/1.1 408") or slowly, f"{what}: {answer[:100]!r}"
    raw = socket.create_connection((host, int(port)), timeout=10)
    try:
        for part in (b"GET /healthz HTTP/1.1\r\n", b"Host: x\r\n", b"\r\n"):
            raw.sendall(part)
            time.sleep(0.5)
        status, _ = read_response(raw)
        assert status == 200, "headers within the deadline are served"
        time.sleep(0.3)  # within the deadline, which runs again from the response's end
        raw.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        status, _ = read_response(raw)
        assert status == 200, "a kept-alive connection's next request is served"
    finally:
        raw.close()
