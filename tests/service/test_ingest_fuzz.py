"""Property-based fuzzing of the upload parsers (issue 9, hostile input): whatever the bytes,
`parse_drive_file` returns events or raises a located `BadInputError` / `TooLargeError`, never
another exception and never slowly; and well-formed drives in every format parse back to
exactly the events that were written."""

from __future__ import annotations

import gc
import io
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.core.errors import BadInputError, TooLargeError
from app.drives import ingest
from app.pipeline.vehicle import WHEELS

# Property-based fuzzing: hundreds of generated files per test.
pytestmark = pytest.mark.slow

FUZZ = settings(
    max_examples=150,
    deadline=None,  # timed below, per example, against the 10 s goal with a margin
    derandomize=True,  # the same examples on every run: CI failures reproduce
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
LIMITS = ingest.IngestLimits(
    max_events_per_wheel=50_000, max_duration_s=3600.0, max_decompressed_bytes=8 << 20
)

MAX_SECONDS = 5.0


# When asammdf's MDF4 constructor fails, its __del__ raises AttributeError (it reads
# `self.header`, never set) and its own anonymous temp file (`TemporaryFile`, already unlinked)
# is closed by the garbage collector: Python reports and ignores both, and both are asammdf's.
# `parse` collects right away so that they surface inside the test that caused them. Any other
# exception, and a leak of our upload's own handle (a ResourceWarning), still fails.
asammdf_noise = [
    pytest.mark.filterwarnings("ignore:Exception ignored in. <function MDF4.__del__"),
    pytest.mark.filterwarnings("ignore:Exception ignored in. <_io.FileIO name='/tmp/tmp"),
]


def parse(tmp_path: Path, data: bytes, bits: int = 16):
    path = tmp_path / "upload"
    path.write_bytes(data)
    started = time.monotonic()
    try:
        return ingest.parse_drive_file(
            path, counter_bits=bits, min_events=8, clock_period_s=4e-7, limits=LIMITS
        )
    except (BadInputError, TooLargeError) as exc:
        assert exc.detail and len(exc.detail) < 600, f"an unbounded message: {exc.detail[:200]}"
        return exc
    finally:
        assert time.monotonic() - started < MAX_SECONDS, "a parse took too long"
        if data.startswith(ingest.MDF_MAGIC):
            gc.collect()


# One wheel's counters: any length from a few events, values inside a 16-bit counter.
wheel_counters = st.lists(st.integers(0, 2**16 - 1), min_size=8, max_size=400).map(
    lambda v: np.asarray(v, dtype=np.int64)
)
drives = st.dictionaries(st.sampled_from(WHEELS), wheel_counters, min_size=1, max_size=4)


def logging_order(drive: dict[str, np.ndarray], seed: int) -> tuple[list[str], np.ndarray]:
    """Wheels interleaved at random, each wheel's rows in its own order."""
    labels = np.concatenate([[w] * len(v) for w, v in drive.items()])
    np.random.default_rng(seed).shuffle(labels)
    cursor = dict.fromkeys(drive, 0)
    values = []
    for w in labels:
        values.append(drive[w][cursor[w]])
        cursor[w] += 1
    return list(labels), np.asarray(values, dtype=np.int64)


def as_csv(names, values, *, spaces: bool, crlf: bool) -> bytes:
    pad = " " if spaces else ""
    end = "\r\n" if crlf else "\n"
    rows = "".join(f"{pad}{n}{pad},{v}{end}" for n, v in zip(names, values, strict=True))
    return f"wheel,counter{end}{rows}".encode()


def as_parquet(names, values, *, dictionary: bool, row_group: int) -> bytes:
    wheel = pa.array(names)
    table = pa.table(
        {
            "wheel": wheel.dictionary_encode() if dictionary else wheel,
            "counter": pa.array(values, pa.int64()),
        }
    )
    buffer = io.BytesIO()
    pq.write_table(table, buffer, row_group_size=row_group)
    return buffer.getvalue()


@FUZZ
@given(drive=drives, seed=st.integers(0, 1000), spaces=st.booleans(), crlf=st.booleans())
def test_any_well_formed_csv_parses_to_exactly_its_events(tmp_path, drive, seed, spaces, crlf):
    names, values = logging_order(drive, seed)
    parsed = parse(tmp_path, as_csv(names, values, spaces=spaces, crlf=crlf))
    assert not isinstance(parsed, Exception), parsed
    assert parsed.kind == "counter" and set(parsed.wheels) == set(drive)
    for wheel, expected in drive.items():
        np.testing.assert_array_equal(parsed.wheels[wheel], expected, err_msg=wheel)


@FUZZ
@given(
    drive=drives,
    seed=st.integers(0, 1000),
    dictionary=st.booleans(),
    row_group=st.integers(1, 500),
)
def test_any_well_formed_parquet_parses_to_exactly_its_events(
    tmp_path, drive, seed, dictionary, row_group
):
    names, values = logging_order(drive, seed)
    parsed = parse(tmp_path, as_parquet(names, values, dictionary=dictionary, row_group=row_group))
    assert not isinstance(parsed, Exception), parsed
    for wheel, expected in drive.items():
        np.testing.assert_array_equal(parsed.wheels[wheel], expected, err_msg=wheel)


@asammdf_noise[0]
@asammdf_noise[1]
@FUZZ
@given(data=st.binary(max_size=4096))
def test_arbitrary_bytes_are_events_or_a_clear_refusal(tmp_path, data):
    parse(tmp_path, data)


@FUZZ
@given(
    text=st.text(
        alphabet=st.sampled_from(list('wheelcountrim_s,FLRR0123456789.-+e \n\r"\t\x00é')),
        max_size=2000,
    )
)
def test_arbitrary_text_is_events_or_a_clear_refusal(tmp_path, text):
    parse(tmp_path, ("wheel,counter\n" + text).encode())
    parse(tmp_path, ("wheel,time_s\n" + text).encode())


def _mutations():
    return st.lists(
        st.tuples(
            st.sampled_from(["flip", "cut", "insert"]),
            st.floats(0, 1),
            st.binary(min_size=1, max_size=8),
        ),
        min_size=1,
        max_size=6,
    )


def mutate(data: bytes, mutations) -> bytes:
    buf = bytearray(data)
    for kind, where, junk in mutations:
        i = int(where * (len(buf) - 1)) if buf else 0
        if kind == "flip" and buf:
            buf[i] ^= junk[0] or 1
        elif kind == "cut":
            del buf[i:]
        else:
            buf[i:i] = junk
    return bytes(buf)


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    rng = np.random.default_rng(3)
    drive = {w: np.cumsum(rng.integers(900, 1100, 300)) % 2**16 for w in ("FL", "RR")}
    names, values = logging_order(drive, 1)
    files = {
        "csv": as_csv(names, values, spaces=False, crlf=False),
        "parquet": as_parquet(names, values, dictionary=True, row_group=100),
    }
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    for wheel, counters in drive.items():
        t = np.arange(counters.size) * 1e-3
        mdf.append([Signal(counters.astype(np.uint16), t, name=wheel)])
    path = tmp_path_factory.mktemp("mdf") / "d.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    files["mdf4"] = path.read_bytes()
    return files


@asammdf_noise[0]
@asammdf_noise[1]
@FUZZ
@given(fmt=st.sampled_from(["csv", "parquet", "mdf4"]), mutations=_mutations())
def test_damaged_files_of_every_format_are_events_or_a_clear_refusal(
    tmp_path, valid_files, fmt, mutations
):
    parse(tmp_path, mutate(valid_files[fmt], mutations))
