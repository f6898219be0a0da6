"""The CSV codec for originals (app.drives.csvpack): what it packs comes back byte for byte,
and what it cannot render exactly it refuses, so that the caller keeps it as zstd."""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.drives import csvpack
from tests.service.drive_files import csv_bytes, parquet_bytes, simulated


def packed(tmp_path, data: bytes, **options) -> bytes | None:
    """The packed blob of `data`, or None when the codec refuses it."""
    source = tmp_path / "in.csv"
    source.write_bytes(data)
    out = io.BytesIO()
    return out.getvalue() if csvpack.pack_file(source, out, **options) else None


def unpacked(blob: bytes) -> bytes:
    return b"".join(csvpack.unpack(io.BytesIO(blob)))


def roundtrip(tmp_path, data: bytes, **options) -> bytes:
    blob = packed(tmp_path, data, **options)
    assert blob is not None, f"refused {data[:200]!r}"
    assert unpacked(blob) == data, "byte for byte"
    reader = io.BytesIO(blob)
    assert reader.read(len(csvpack.MAGIC)) == csvpack.MAGIC
    with csvpack.reader(reader) as stream:
        assert stream.read() == data, "the same through the streaming reader"
    return blob


def test_a_logger_csv_comes_back_byte_for_byte_in_a_fraction_of_zstds_size(tmp_path):
    data = csv_bytes(simulated(seconds=60.0, seed=5))
    blob = roundtrip(tmp_path, data)
    zstd = pa.Codec("zstd", compression_level=3).compress(data, asbytes=True)
    # Names as a byte sequence and counters packed (docs/storage.md has the drive-hour).
    assert len(blob) < 0.3 * len(zstd), (len(blob), len(zstd), len(data))


def test_many_blocks_crlf_no_final_newline_negatives_and_empty_cells(tmp_path):
    rng = np.random.default_rng(7)
    rows = [
        f"{w},{c}"
        for w, c in zip(rng.choice(["FL", "FR"], 3000), rng.integers(0, 65536, 3000), strict=True)
    ]
    roundtrip(tmp_path, ("wheel,counter\n" + "\n".join(rows) + "\n").encode(), block_bytes=4096)
    roundtrip(tmp_path, ("wheel,counter\r\n" + "\r\n".join(rows) + "\r\n").encode())
    roundtrip(tmp_path, ("wheel,counter\n" + "\n".join(rows)).encode(), block_bytes=4096)
    roundtrip(tmp_path, b"\xef\xbb\xbfwheel,counter\nFL,-12\nRR,0\nFL,-9223372036854775808\n")
    # The wide layout: a counter column per wheel, empty where that wheel had no event.
    roundtrip(tmp_path, b"FL,FR,RL,RR\n1,,3,\n,2,,4\n5,6,7,8\n")
    roundtrip(tmp_path, b"counter\n1\n2\n3\n")


@pytest.mark.parametrize(
    "data",
    [
        b"wheel,time_s\nFL,0.0010\nFR,0.0020\n",  # floats do not render back as written
        b"wheel,counter\nFL,007\n",  # a leading zero
        b"wheel,counter\nFL,+7\n",
        b'wheel,counter\n"FL",7\n',  # kept: quotes stay part of the name
        b"wheel,counter\nFL, 7\n",  # a space
        b"wheel,counter\nFL,7\n\nFR,8\n",  # a blank line
        b"wheel,counter\nFL,7\r\nFR,8\n",  # mixed line endings
        b"wheel,counter\nFL,7\nFR,8\n\n",  # a blank line at the end
        b"wheel,counter,note\nFL,7,a\n" + b"".join(b"FL,7,n%d\n" % i for i in range(300)),
        b"no header line",
        b"wheel,counter\n",  # a header alone
    ],
)
def test_what_does_not_render_back_exactly_is_refused_or_comes_back_exactly(tmp_path, data):
    blob = packed(tmp_path, data)
    assert blob is None or unpacked(blob) == data, "never a different file"


def test_floats_binary_and_many_names_are_refused(tmp_path):
    assert packed(tmp_path, b"wheel,time_s\nFL,0.0010\nFR,0.0020\n") is None
    assert packed(tmp_path, b"wheel,counter\nFL,007\n") is None
    assert packed(tmp_path, parquet_bytes(simulated(seconds=2.0, seed=6))) is None
    many = b"id,counter\n" + b"".join(b"n%d,%d\n" % (i, i) for i in range(300))
    assert packed(tmp_path, many) is None, "more names than a wheel column has"


labels = st.sampled_from(["FL", "FR", "RL", "RR", "wheel 5", "", "Ä"])
cells = st.one_of(st.none(), st.integers(-(2**63), 2**63 - 1), st.integers(0, 2**16))


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.sampled_from(["label", "int"]), min_size=1, max_size=4),
    st.lists(st.tuples(labels, cells, cells, cells), max_size=80),
    st.sampled_from(["\n", "\r\n"]),
    st.booleans(),
)
def test_any_table_of_names_and_integers_comes_back_or_is_refused(
    tmp_path_factory, kinds, rows, ending, final_ending
):
    def cell(kind, row, i):
        if kind == "label":
            return row[0]
        value = row[1 + i % 3]
        return "" if value is None else str(value)

    header = ",".join(f"c{i}" for i in range(len(kinds)))
    lines = [header] + [",".join(cell(k, r, i) for i, k in enumerate(kinds)) for r in rows]
    data = (ending.join(lines) + (ending if final_ending else "")).encode()
    tmp_path = tmp_path_factory.mktemp("t")
    blob = packed(tmp_path, data, block_bytes=256)
    assert blob is None or unpacked(blob) == data, data
