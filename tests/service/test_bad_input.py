"""Every bad upload gets a clear 4xx naming what is wrong, and leaves nothing behind."""

import http.client
import io
import os
import socket
import time
import urllib.error
import urllib.request
from urllib.parse import urlsplit

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.core.db import MAX_ID
from tests.service.conftest import left_behind, make_service, stored_files, wait_for
from tests.service.drive_files import csv_bytes, simulated, v70

# Hostile requests to a real server.
pytestmark = pytest.mark.service


@pytest.fixture(scope="module")
def good_csv():
    return csv_bytes(simulated(seconds=10.0, seed=5))


def parquet(table: dict) -> bytes:
    buffer = io.BytesIO()
    pq.write_table(pa.table(table), buffer)
    return buffer.getvalue()


def lines(*rows: str) -> bytes:
    return ("\n".join(rows) + "\n").encode()


def many(prefix: str, n: int = 400, start: int = 0) -> list[str]:
    return [f"{prefix},{start + 3000 * i % 65536}" for i in range(n)]


BAD = {
    "empty": (b"", 422, "file is empty"),
    "binary": (b"\x89PNG\r\n\x1a\n\x00\x00\x00", 422, "not CSV, Parquet or MDF"),
    "zip": (b"PK\x03\x04\x14\x00" + bytes(40), 422, "file is a zip archive: a drive is one file"),
    "no wheel column": (lines("axle,counter", "FL,1"), 422, "needs a 'wheel' column"),
    "no value column": (lines("wheel,speed", "FL,1"), 422, "exactly one of 'counter' or 'time_s'"),
    "header only": (lines("wheel,counter"), 422, "header but no events"),
    "unknown wheel": (
        lines("wheel,counter", *many("FL", 10), "XX,5"),
        422,
        "line 12, column wheel: unknown wheel 'XX'",
    ),
    "not an integer": (
        lines("wheel,counter", "FL,1", "FL,2.5"),
        422,
        "line 3, column counter: '2.5' is not an integer",
    ),
    "text counter": (
        lines("wheel,counter", "FL,1", "FR,abc"),
        422,
        "line 3, column counter: 'abc' is not an integer",
    ),
    "missing field": (
        lines("wheel,counter", "FL,1", "FR"),
        422,
        "line 3: expected 2 fields, got 1",
    ),
    "out of range": (
        lines("wheel,counter", *many("FL", 300), "FL,70000"),
        422,
        "line 302, column counter: 70000 is outside [0, 2**16)",
    ),
    "negative": (
        lines("wheel,counter", "FL,-4", *many("FL", 300)),
        422,
        "line 2, column counter: -4 is outside",
    ),
    "too few events": (
        lines("wheel,counter", *many("FL", 50)),
        422,
        "wheel FL has 50 events; at least 192 are needed",
    ),
    "time goes back": (
        lines("wheel,time_s", *[f"FL,{0.001 * i}" for i in range(300)], "FL,0.1"),
        422,
        "wheel FL, event 300: time_s goes back in time",
    ),
    "parquet float counter": (
        parquet({"wheel": ["FL"] * 300, "counter": np.arange(300.0)}),
        422,
        "Parquet column counter must be an integer type",
    ),
    "parquet unknown wheel": (
        parquet({"wheel": ["FL"] * 299 + ["front"], "counter": np.arange(300)}),
        422,
        "row 300, column wheel: unknown wheel 'front'",
    ),
    "corrupt parquet": (b"PAR1" + b"\x00" * 100, 422, "not a readable Parquet file"),
    "corrupt mdf": (b"MDF     4.10    " + b"\x00" * 200, 422, "not a readable MDF file"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_upload_is_rejected_cleanly(api, service, case):
    data, status, message = BAD[case]
    vehicle = api.post("/api/vehicles", json=v70()).json()
    before = stored_files(service)
    response = api.post(f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("f.csv", data)})
    assert response.status_code == status, response.text
    assert message in response.json()["detail"], response.json()["detail"]
    assert api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json() == []
    assert left_behind(service, before) == [], "nothing left behind"


@pytest.mark.parametrize(
    ("pressures", "message"),
    [
        ("{not json", "pressures_kpa is not valid JSON"),
        ('{"XX": 200}', "unknown wheel 'XX'"),
        ('{"FL": -3}', "pressures_kpa.FL.before must be a number"),
        ("[1, 2]", "must be a JSON object"),
    ],
)
def test_bad_pressures(api, service, good_csv, pressures, message):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    before = stored_files(service)
    response = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        files={"file": ("f.csv", good_csv)},
        data={"pressures_kpa": pressures},
    )
    assert response.status_code == 422 and message in response.json()["detail"], response.text
    assert left_behind(service, before) == [], "nothing left behind"


def test_unknown_vehicle_and_missing_file(api, good_csv):
    response = api.post("/api/vehicles/999999/drives", files={"file": ("f.csv", good_csv)})
    assert (
        response.status_code == 404 and response.json()["detail"] == "vehicle 999999 does not exist"
    )
    vehicle = api.post("/api/vehicles", json=v70()).json()
    response = api.post(f"/api/vehicles/{vehicle['id']}/drives", data={"label": "no file"})
    assert response.status_code == 422 and "file" in response.json()["detail"]


def post_file_part(api, vehicle_id: int, disposition: str, data: bytes):
    """An upload whose one part has this Content-Disposition, written by hand (an HTTP client
    would not send a NUL or leave the file name out)."""
    boundary = "tpms-boundary"
    body = (
        f"--{boundary}\r\nContent-Disposition: {disposition}\r\n"
        "Content-Type: text/csv\r\n\r\n".encode()
        + data
        + f"\r\n--{boundary}--\r\n".encode()
    )
    return api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        content=body,
        headers={"content-type": f"multipart/form-data; boundary={boundary}"},
    )


@pytest.mark.parametrize(
    "disposition", ['form-data; name="file"; filename=""', 'form-data; name="file"']
)
def test_a_file_part_without_a_file_name_is_the_file(api, good_csv, disposition):
    """Issue 22, defect 14: an empty file name made the part a text field ("form field 'file'
    is longer than 65536 bytes")."""
    vehicle = api.post("/api/vehicles", json=v70()).json()
    response = post_file_part(api, vehicle["id"], disposition, good_csv)
    assert response.status_code == 202, response.text
    assert api.get(f"/api/drives/{response.json()['id']}").json()["original_filename"] == "upload"


def test_a_nul_in_the_file_name_is_422_and_stores_nothing(api, service, good_csv):
    """Issue 22, defect 11: PostgreSQL cannot store a NUL, and the upload answered 500."""
    vehicle = api.post("/api/vehicles", json=v70()).json()
    before = stored_files(service)
    disposition = 'form-data; name="file"; filename="a\x00b.csv"'
    response = post_file_part(api, vehicle["id"], disposition, good_csv)
    assert response.status_code == 422, response.text
    assert response.json()["detail"] == "the file name contains a NUL character"
    assert left_behind(service, before) == [], "nothing left behind"


def test_counter_beyond_this_vehicles_bits(api):
    vehicle = api.post("/api/vehicles", json=v70(**{"counter_bits": 12})).json()
    data = lines("wheel,counter", *many("FL", 300))
    response = api.post(f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("f.csv", data)})
    assert response.status_code == 422
    assert "outside [0, 2**12) for this vehicle's 12-bit counter" in response.json()["detail"]


def test_file_over_the_size_limit_is_413(tmp_path):
    svc = make_service(tmp_path / "small", TPMS_MAX_UPLOAD_MB="1")
    try:
        svc.start_server(worker=False)
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            big = lines("wheel,counter", *many("FL", 120_000))
            assert len(big) > 1024 * 1024
            response = api.post(
                f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("big.csv", big)}
            )
            assert response.status_code == 413, response.text
            assert "larger than the limit of 1 MB" in response.json()["detail"]
            assert stored_files(svc) == []
    finally:
        svc.stop()


def test_drive_that_fails_in_the_worker_ends_failed_with_the_reason(api):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    # Valid to parse (integers in range, enough events) but every interval repeats the counter.
    data = lines("wheel,counter", *["FL,1234"] * 400)
    response = api.post(f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("f.csv", data)})
    assert response.status_code == 202
    body = wait_for(api, response.json()["id"])
    assert body["status"] == "failed"
    assert "FL: counter has no valid stretch of driving" in body["error"]
    assert "duplicate_event" in body["error"]
    assert api.get(f"/api/drives/{body['id']}/resonance").status_code == 409


def test_upload_temp_files_left_by_a_killed_process_are_removed_at_start(fresh_service):
    uploads = fresh_service.data_dir / "uploads"
    uploads.mkdir(parents=True)
    abandoned, live = uploads / "incoming-killed", uploads / "incoming-receiving"
    abandoned.write_bytes(b"x" * 1000)
    live.write_bytes(b"y")
    an_hour_ago = time.time() - 3600
    os.utime(abandoned, (an_hour_ago, an_hour_ago))
    fresh_service.start_server(worker=False)
    assert not abandoned.exists(), "left by a kill -9 mid-upload"
    assert live.exists(), "may belong to another web process's upload in progress"
    assert (
        "removed 1 abandoned upload temp file(s)"
        in (fresh_service.data_dir / "server.log").read_text()
    )


@pytest.mark.parametrize("field", ["name", "teeth", "clock_period_s", "counter_bits"])
def test_a_null_for_a_required_vehicle_field_is_a_422_naming_it(api, field):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    r = api.patch(f"/api/vehicles/{vehicle['id']}", json={field: None})
    assert r.status_code == 422 and f"{field} cannot be null" in r.json()["detail"], r.text
    assert api.get(f"/api/vehicles/{vehicle['id']}").json()[field] == vehicle[field], "unchanged"


def test_a_refusal_names_each_field_for_a_form_without_pydantics_prefix(api):
    """Issue 25: "Value error, teeth must be a JSON number" read as the API's words; a form
    needs the field to name it its own way ("Clock period (µs)")."""
    r = api.post("/api/vehicles", json=v70(teeth="48"))
    assert r.status_code == 422, r.text
    assert r.json() == {
        "detail": "teeth must be a JSON number",
        "errors": [{"field": "teeth", "message": "teeth must be a JSON number"}],
    }, r.text
    r = api.post("/api/vehicles", json=v70(clock_period_s=0.4, counter_bits=4))
    body = r.json()
    fields = {e["field"]: e["message"] for e in body["errors"]}
    assert set(fields) == {"clock_period_s", "counter_bits"} and "0.001" in fields["clock_period_s"]
    assert body["detail"] == "; ".join(f"{f}: {m}" for f, m in fields.items()), body


@pytest.mark.parametrize(
    "method, path",
    [
        ("GET", "/api/vehicles/{big}"),
        ("PATCH", "/api/vehicles/{big}"),
        ("DELETE", "/api/vehicles/{big}"),
        ("GET", "/api/drives/{big}"),
        ("GET", "/api/drives/{big}/resonance"),
        ("DELETE", "/api/drives/{big}"),
        ("GET", "/api/drives?vehicle_id={big}"),
        ("GET", "/api/calibrations/{big}"),
        ("GET", "/api/vehicles/{big}/status"),
        ("POST", "/api/vehicles/{big}/calibrations"),
    ],
)
@pytest.mark.parametrize("big", [2**63, MAX_ID + 1], ids=["64 bits", "PostgreSQL integer"])
def test_ids_beyond_the_largest_id_are_a_422_naming_the_parameter(api, method, path, big):
    """2**63 overflowed the driver (500), and on PostgreSQL anything past its 32-bit `integer`
    ids was an error in the query (500, found by schemathesis): both are a 422 at the edge."""
    r = api.request(method, path.format(big=big), json={"drive_ids": [1]})
    assert r.status_code == 422 and str(MAX_ID) in r.json()["detail"], (path, r.text)


@pytest.mark.parametrize("big", [2**63, MAX_ID + 1])
def test_a_calibration_of_a_drive_id_beyond_the_largest_id_is_a_422(api, big):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    r = api.post(f"/api/vehicles/{vehicle['id']}/calibrations", json={"drive_ids": [big]})
    assert r.status_code == 422 and "drive_ids.0" in r.json()["detail"], r.text


@pytest.mark.parametrize("depth", [900, 995, 5000])
def test_deeply_nested_pressures_are_refused_in_an_upload_and_an_edit(api, depth):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    deep = "[" * depth + "]" * depth
    r = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        files={"file": ("deep.csv", csv_bytes(simulated(seconds=5.0, seed=90)))},
        data={"pressures_kpa": deep},
    )
    assert r.status_code == 422 and "pressures_kpa" in r.json()["detail"], r.text
    assert api.get("/api/drives", params={"vehicle_id": vehicle["id"]}).json() == [], "no row"
    body = '{"pressures_kpa": ' + deep.replace("[", '{"a":').replace("]", "}") + "}"
    edit = api.patch("/api/drives/1", content=body, headers={"content-type": "application/json"})
    assert 400 <= edit.status_code < 500, edit.text


def big_upload(boundary: str) -> bytes:
    """A 5.4 MB CSV upload's multipart body."""
    rows = b"".join(b"FL,%d\n" % (i % 65536) for i in range(600_000))
    return (
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n'
        "Content-Type: text/csv\r\n\r\n".encode()
        + b"wheel,counter\n"
        + rows
        + f"\r\n--{boundary}--\r\n".encode()
    )


def test_an_early_refusal_of_a_big_upload_reaches_every_kind_of_client(service):
    """Issue 22, defect 12: a 5.4 MB upload to a vehicle that does not exist reached urllib as
    "connection reset by peer": the 404 was sent before the body was read, and the socket
    closed with the body unread."""
    boundary = "tpms-boundary"
    body = big_upload(boundary)
    assert len(body) > 5_000_000
    parts = urlsplit(service.url)
    path = "/api/vehicles/999999/drives"
    headers = {
        "Authorization": f"Bearer {service.admin_token}",
        "Content-Type": f"multipart/form-data; boundary={boundary}",
    }
    request = urllib.request.Request(service.url + path, data=body, headers=headers)
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(request, timeout=60)
    assert refused.value.code == 404, refused.value
    assert b"vehicle 999999 does not exist" in refused.value.read()

    connection = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60)
    connection.request("POST", path, body=body, headers=headers)
    answer = connection.getresponse()
    assert answer.status == 404 and b"does not exist" in answer.read()
    connection.close()

    with socket.create_connection((parts.hostname, parts.port), timeout=60) as raw:
        head = f"POST {path} HTTP/1.1\r\nHost: {parts.netloc}\r\nContent-Length: {len(body)}\r\n"
        head += "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"
        raw.sendall(head.encode() + body)
        received = b""
        while b"\r\n\r\n" not in received:
            received += raw.recv(65536)
    assert received.startswith(b"HTTP/1.1 404"), received[:200]
