"""Compressed CSV (gzip, bzip2, zstd): read as a stream, held to the decompressed-size limit."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.errors import BadInputError, TooLargeError
from app.drives import ingest
from tests.service.conftest import wait_for
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated, v70

CODECS = [("gzip", "csv.gz"), ("bz2", "csv.bz2"), ("zstd", "csv.zst")]


def parse(path, **limits):
    return ingest.parse_drive_file(
        path, counter_bits=16, min_events=192, limits=ingest.IngestLimits(**limits)
    )


@pytest.fixture(scope="module")
def drive_csv() -> bytes:
    return csv_bytes(simulated(seconds=30.0, seed=61, wheels=("FL", "FR", "RL", "RR")))


@pytest.mark.parametrize(("codec", "file_format"), CODECS)
def test_a_compressed_csv_gives_the_events_of_the_plain_one(
    tmp_path, drive_csv, codec, file_format
):
    plain, packed = tmp_path / "plain.csv", tmp_path / "drive.bin"  # the name says nothing
    plain.write_bytes(drive_csv)
    packed.write_bytes(compressed(drive_csv, codec))
    assert packed.stat().st_size < plain.stat().st_size / 2, "it really is compressed"
    want, got = parse(plain), parse(packed)
    assert got.file_format == file_format and got.kind == want.kind == "counter"
    assert set(got.wheels) == set(want.wheels) == {"FL", "FR", "RL", "RR"}
    for wheel in want.wheels:
        np.testing.assert_array_equal(got.wheels[wheel], want.wheels[wheel], err_msg=wheel)


@pytest.mark.parametrize(("codec", "file_format"), CODECS)
def test_a_file_that_unpacks_beyond_the_limit_is_refused_naming_it(tmp_path, codec, file_format):
    # 8 MB of identical rows packs to a few kB: the limit, not the upload size, must stop it.
    rows = b"wheel,counter\n" + b"FL,12345\n" * 900_000
    path = tmp_path / "bomb"
    path.write_bytes(compressed(rows, codec))
    assert path.stat().st_size < 200_000
    with pytest.raises(TooLargeError, match=r"unpacks to more than the limit of 2 MB "):
        parse(path, max_decompressed_bytes=2 << 20)
    assert parse(path, max_decompressed_bytes=16 << 20).wheels["FL"].size == 900_000


def test_errors_name_the_line_of_the_decompressed_text(tmp_path, drive_csv):
    lines = drive_csv.split(b"\n")
    lines[1000] = b"RR,twelve"
    path = tmp_path / "bad.csv.gz"
    path.write_bytes(compressed(b"\n".join(lines), "gzip"))
    with pytest.raises(BadInputError, match=r"^line 1001, column counter: 'twelve' is not an"):
        parse(path)


@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        (b"XX,100", r"^line 501, column wheel: unknown wheel 'XX'"),
        (b"FL,70000", r"^line 501, column counter: 70000 is outside \[0, 2\*\*16\)"),
    ],
)
def test_checks_on_the_parsed_values_name_the_line_too(tmp_path, drive_csv, bad_line, message):
    # Defect: these checks said "row 500" for a compressed CSV (they knew only plain "csv").
    lines = drive_csv.split(b"\n")
    lines[500] = bad_line
    path = tmp_path / "bad.csv.zst"
    path.write_bytes(compressed(b"\n".join(lines), "zstd"))
    with pytest.raises(BadInputError, match=message):
        parse(path)


def test_a_truncated_or_wrong_payload_is_a_clear_refusal(tmp_path, drive_csv):
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(compressed(drive_csv, "gzip")[:4000])
    with pytest.raises(BadInputError, match="not a readable gzip file"):
        parse(cut)
    packed_parquet = tmp_path / "drive.parquet.gz"
    packed_parquet.write_bytes(compressed(parquet_bytes(simulated(seconds=10.0, seed=62)), "gzip"))
    with pytest.raises(BadInputError, match="compressed Parquet file: upload the Parquet file"):
        parse(packed_parquet)
    packed_binary = tmp_path / "noise.zst"
    packed_binary.write_bytes(compressed(bytes(range(256)) * 64, "zstd"))
    with pytest.raises(BadInputError, match="compressed but holds no CSV"):
        parse(packed_binary)


def test_a_gzipped_csv_upload_is_processed(api, drive_csv):
    vehicle = api.post("/api/vehicles", json=v70()).json()
    response = api.post(
        f"/api/vehicles/{vehicle['id']}/drives",
        files={"file": ("drive.csv.gz", compressed(drive_csv, "gzip"))},
    )
    assert response.status_code == 202, response.text
    drive = wait_for(api, response.json()["id"])
    assert drive["status"] == "done" and drive["file_format"] == "csv.gz", drive
    assert set(drive["wheels"]) == {"FL", "FR", "RL", "RR"}, drive
