"""The packed-arrays container (app.drives.packed): exact round trips, whatever the values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from app.drives import packed
from app.drives.packed import RAW, SMOOTH, counter


def roundtrip(array, coding):
    back = packed.unpack(packed.pack({"a": (array, coding)}))["a"]
    assert back.dtype == array.dtype, (back.dtype, array.dtype)
    np.testing.assert_array_equal(back.view(np.uint8), array.view(np.uint8), err_msg="bit exact")
    return back


@settings(max_examples=200, deadline=None)
@given(
    hnp.arrays(
        dtype=st.sampled_from([np.float32, np.float64, np.int64, np.int32, np.uint16, np.uint64]),
        shape=st.integers(0, 300),
    ),
    st.sampled_from([RAW, SMOOTH, packed.Coding(order=2), packed.Coding(order=2, periodic=True)]),
)
def test_any_numbers_come_back_bit_for_bit(array, coding):
    roundtrip(array, coding)  # NaNs, infinities, -0.0, extremes included


@settings(max_examples=200, deadline=None)
@given(st.integers(8, 32), st.integers(0, 400), st.integers(0, 2**32))
def test_a_wrapping_counter_comes_back_exactly(bits, n, seed):
    rng = np.random.default_rng(seed)
    steps = rng.integers(0, 2**bits, size=n)  # any step, also over the wrap
    values = (np.cumsum(steps) % 2**bits).astype(np.uint32 if bits > 16 else np.uint16)
    roundtrip(values, counter(bits))


def ring_counter(n: int, teeth: int, seed: int, bits: int = 16) -> np.ndarray:
    """A toothed ring's wrapping counter: tooth spacings with a fixed error pattern, at a
    slowly changing speed, with timer jitter."""
    rng = np.random.default_rng(seed)
    pattern = 1 + rng.normal(0, 0.004, teeth)
    speed = 1 + 0.3 * np.sin(np.arange(n) / 20_000)
    spacing = 2500 * pattern[np.arange(n) % teeth] / speed + rng.normal(0, 1, n)
    return (np.cumsum(np.round(spacing).astype(np.int64)) % 2**bits).astype(np.uint16)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32), st.integers(1100, 6000), st.integers(3, 120))
def test_periodic_coding_comes_back_exactly_whether_or_not_a_period_is_found(seed, n, teeth):
    rng = np.random.default_rng(seed)
    ring = ring_counter(n, teeth, seed)
    noise = rng.integers(0, 2**16, size=n).astype(np.uint16)  # no period to find
    for values in (ring, noise):
        roundtrip(values, counter(16))


def test_a_ring_counter_is_differenced_across_its_revolution():
    values = ring_counter(60_000, teeth=48, seed=3)
    blob = packed.pack({"c": (values, counter(16))})
    plain = packed.pack({"c": (values, packed.Coding(order=2, modulo_bits=16))})
    (entry,) = packed._header(blob)[0]
    assert entry["lags"] == [1, 48, 1], entry["lags"]
    assert len(blob) < 0.85 * len(plain), (len(blob), len(plain))
    roundtrip(values, counter(16))


def test_blobs_written_before_periodic_coding_still_read():
    values = ring_counter(5000, teeth=48, seed=4)
    blob = packed.pack({"c": (values, packed.Coding(order=2, modulo_bits=16))})
    entries, start = packed._header(blob)
    (entry,) = entries
    # The header as it was written then: the number of differences, one head per level.
    entry["order"] = len(entry.pop("lags"))
    entry["heads"] = [head for (head,) in entry["heads"]]
    old = packed.MAGIC + json.dumps(entries).encode() + b"\n" + blob[start:]
    np.testing.assert_array_equal(packed.unpack(old)["c"], values, err_msg="old layout")


def test_counters_and_a_smooth_signal_compress_to_a_fraction_of_their_bytes():
    rng = np.random.default_rng(1)
    steps = np.round(2500 + 40 * np.sin(np.arange(200_000) / 500) + rng.normal(0, 3, 200_000))
    counts = (np.cumsum(steps.astype(np.int64)) % 2**16).astype(np.uint16)
    speed = (60 + np.cumsum(rng.normal(0, 0.01, 200_000))).astype(np.float32)
    blob_counts = packed.pack({"c": (counts, counter(16))})
    blob_speed = packed.pack({"s": (speed, SMOOTH)})
    assert len(blob_counts) < 0.35 * counts.nbytes, len(blob_counts) / counts.nbytes
    assert len(blob_speed) < 0.7 * speed.nbytes, len(blob_speed) / speed.nbytes


def test_one_array_is_read_without_the_others_and_a_missing_one_is_named():
    blob = packed.pack({"x": (np.arange(5.0), SMOOTH), "y": (np.arange(3), RAW)})
    assert packed.names(blob) == ["x", "y"]
    assert list(packed.unpack(blob, ["y"])) == ["y"]
    with pytest.raises(KeyError, match="no array z"):
        packed.unpack(blob, ["z"])
    image = np.arange(12, dtype=np.uint8).reshape(3, 4)
    np.testing.assert_array_equal(
        packed.unpack(packed.pack({"m": (image, SMOOTH)}))["m"], image, err_msg="2-D, as it was"
    )
    with pytest.raises(ValueError, match="not a packed-arrays blob"):
        packed.unpack(b"PK\x03\x04 an npz")
