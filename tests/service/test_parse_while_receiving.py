"""An upload is parsed while it is still being written (`GrowingFile`): the result and the
errors are exactly those of parsing the complete file, and a broken-off upload ends the parse."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from app.core.config import Settings
from app.core.errors import BadInputError
from app.drives import ingest
from app.drives.storage import IncomingFile, UploadAbandonedError
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated


def gzipped_csv_bytes(drive):
    return compressed(csv_bytes(drive), "gzip")


def parse(path, arriving=None):
    return ingest.parse_drive_file(path, counter_bits=16, min_events=192, arriving=arriving)


def write_in_pieces(incoming: IncomingFile, data: bytes, seed: int) -> threading.Thread:
    """Write `data` in random pieces (1 byte to 300 KB), cutting lines anywhere."""
    rng = np.random.default_rng(seed)
    cuts = np.unique(np.concatenate(([0, len(data)], rng.integers(1, len(data), 40))))

    def run() -> None:
        for a, b in itertools.pairwise(cuts):
            incoming.write(data[a:b])
        incoming.finish()

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def parse_arriving(tmp_path, data: bytes, seed: int = 0):
    incoming = IncomingFile(Settings(data_dir=tmp_path / "data"))
    result: dict = {}

    def run() -> None:
        try:
            result["parsed"] = parse(incoming.path, incoming.growing)
        except Exception as exc:
            result["error"] = exc

    reader = threading.Thread(target=run, daemon=True)
    reader.start()  # before a byte is written
    write_in_pieces(incoming, data, seed).join()
    reader.join(60)
    assert not reader.is_alive(), "the parse never ended"
    return result


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize(
    "make", [csv_bytes, gzipped_csv_bytes, parquet_bytes], ids=["csv", "csv.gz", "parquet"]
)
def test_a_file_parsed_while_it_arrives_equals_the_complete_file_parsed(tmp_path, make, seed):
    data = make(simulated(seconds=20.0, seed=seed, wheels=("FL", "FR", "RL", "RR")))
    whole = tmp_path / "whole"
    whole.write_bytes(data)
    expected = parse(whole)
    got = parse_arriving(tmp_path, data, seed)
    assert "error" not in got, got
    parsed = got["parsed"]
    assert (parsed.file_format, parsed.kind) == (expected.file_format, expected.kind)
    assert parsed.wheels.keys() == expected.wheels.keys()
    for wheel, values in expected.wheels.items():
        np.testing.assert_array_equal(parsed.wheels[wheel], values, err_msg=f"wheel {wheel}")


def test_an_error_near_the_end_is_located_as_in_the_complete_file(tmp_path):
    data = csv_bytes(simulated(seconds=20.0, seed=4))
    lines = data.split(b"\n")
    lines[-5] = b"RR,12x45"  # on a line that arrives last
    data = b"\n".join(lines)
    whole = tmp_path / "whole.csv"
    whole.write_bytes(data)
    with pytest.raises(BadInputError) as expected:
        parse(whole)
    got = parse_arriving(tmp_path, data)
    assert isinstance(got.get("error"), BadInputError), got
    assert str(got["error"]) == str(expected.value)
    assert f"line {len(lines) - 4}" in str(expected.value), expected.value


def waiting_reader(tmp_path) -> tuple[IncomingFile, dict, threading.Thread]:
    """An upload with 6 bytes so far, and a reader asking for 100 that must still be waiting."""
    incoming = IncomingFile(Settings(data_dir=tmp_path / "data"))
    incoming.write(b"wheel,")
    outcome: dict = {}

    def read() -> None:
        with incoming.growing.open() as fh:
            try:
                outcome["read"] = fh.read(100)
            except UploadAbandonedError as exc:
                outcome["abandoned"] = exc

    # A daemon: a reader wrongly left waiting must fail its test, not hang the whole run.
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(0.3)
    assert reader.is_alive() and outcome == {}, f"returned before the bytes came: {outcome}"
    return incoming, outcome, reader


def test_a_read_waits_until_its_bytes_arrive(tmp_path):
    incoming, outcome, reader = waiting_reader(tmp_path)
    incoming.write(b"counter\nFL,1\n")
    incoming.finish()
    reader.join(10)
    assert outcome == {"read": b"wheel,counter\nFL,1\n"}, outcome


def test_a_broken_off_upload_ends_a_waiting_read(tmp_path):
    incoming, outcome, reader = waiting_reader(tmp_path)
    incoming.discard()
    reader.join(10)
    assert not reader.is_alive() and list(outcome) == ["abandoned"], outcome
    assert not incoming.path.exists(), "the discarded upload's file is gone"
