import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from app.pipeline._kernels import interval_runs
from app.pipeline.events import (
    BELOW_MINIMUM_SPEED,
    DUPLICATE_EVENT,
    IMPLAUSIBLE_JUMP,
    MISSING_TOOTH_EVENTS,
    Segment,
    SegmentationConfig,
    minimum_speed_rad_s,
    timeline_from_counter,
    timeline_from_times,
)

TEETH = 48
CLOCK_S = 0.4e-6


def counter_for(t_s, bits=16, offset_ticks=12345):
    ticks = np.floor(np.asarray(t_s) / CLOCK_S + offset_ticks).astype(np.int64)
    return (ticks % (1 << bits)).astype(np.uint16 if bits == 16 else np.int64)


def constant_speed_times(omega_rad_s, n_events, t0=0.0):
    return t0 + np.arange(n_events) * (2 * np.pi / TEETH) / omega_rad_s


def test_minimum_speed_matches_example_2_1():
    # Example 2.1: L = 48, C_max = 2^16, T = 400 ns gives 5 rad/s.
    v = minimum_speed_rad_s(teeth=48, clock_period_s=0.4e-6, counter_bits=16)
    assert_allclose(v, 5.0, rtol=0.01, err_msg="eq. (2.24) for Example 2.1")
    # Table 5.2, test vehicle 2: 43 teeth, 1.66 us -> 2 pi / (43 * 2^16 * 1.66 us) = 1.343 rad/s.
    v2 = minimum_speed_rad_s(teeth=43, clock_period_s=1.66e-6, counter_bits=16)
    assert_allclose(v2, 1.343, rtol=1e-3, err_msg="eq. (2.24) for Table 5.2 vehicle 2")


def test_wrapped_counter_unwraps_to_exact_ticks():
    # Exact trivial case: integer tick times, many wraps, no quantization error.
    ticks = np.cumsum(np.full(5000, 3000, dtype=np.int64))  # 3000 ticks per tooth, wraps often
    counter = ticks % 65536
    tl = timeline_from_counter(counter, teeth=TEETH, clock_period_s=CLOCK_S, counter_bits=16)
    assert_allclose(
        tl.t_s, (ticks - ticks[0]) * CLOCK_S, rtol=0, atol=1e-12, err_msg="eq. (2.13) unwrapping"
    )
    assert tl.segments == (Segment(0, 5000, 0),)
    assert tl.dropped == ()
    assert tl.valid_fraction == pytest.approx(1.0)


@pytest.mark.parametrize("bits", [8, 12, 16, 24])
def test_unwrapping_for_any_counter_width(bits):
    t = constant_speed_times(60.0, 3000)
    clock = (2 * np.pi / TEETH / 60.0) / ((1 << bits) * 0.1)  # a tooth takes 10 % of a wrap
    ticks = np.floor(t / clock).astype(np.int64)
    tl = timeline_from_counter(
        ticks % (1 << bits), teeth=TEETH, clock_period_s=clock, counter_bits=bits
    )
    assert_allclose(
        tl.t_s, (ticks - ticks[0]) * clock, atol=1e-12, err_msg=f"{bits}-bit counter unwrapping"
    )
    assert len(tl.segments) == 1


def test_standstill_is_cut_out_as_below_minimum_speed():
    drive = constant_speed_times(80.0, 4000)
    after = constant_speed_times(80.0, 4000, t0=drive[-1] + 7.3)  # 7.3 s stop: ~280 wraps
    counter = counter_for(np.concatenate([drive, after]))
    tl = timeline_from_counter(counter, teeth=TEETH, clock_period_s=CLOCK_S)
    assert [(s.start, s.stop) for s in tl.segments] == [(0, 4000), (4000, 8000)]
    # An instant stop leaves one interval of unknown length. Its wrapped reading is usually
    # below the minimum speed; by chance it can pass for lost teeth, which the tooth-error
    # estimate re-checks (tests/pipeline/test_tooth_errors.py).
    assert len(tl.dropped) == 1
    assert tl.dropped[0].reason in {BELOW_MINIMUM_SPEED, MISSING_TOOTH_EVENTS, IMPLAUSIBLE_JUMP}
    assert tl.dropped[0].first_event == tl.dropped[0].last_event == 4000
    # Within each segment, times are exact up to one clock tick.
    seg2 = tl.t_s[4000:] - tl.t_s[4000]
    assert_allclose(seg2, after - after[0], atol=2 * CLOCK_S, err_msg="times after the stop")
    # Across the stop only a lower bound is known: less than one wrap.
    gap = tl.t_s[4000] - tl.t_s[3999]
    assert gap < 65536 * CLOCK_S, "the ambiguous gap must count at most one wrap"


def test_slow_driving_below_twice_minimum_speed_is_dropped():
    slow = constant_speed_times(7.0, 300)  # 5 rad/s is the minimum; 7 is within a factor 2
    fast = constant_speed_times(60.0, 3000, t0=slow[-1] + 0.05)
    tl = timeline_from_counter(
        counter_for(np.concatenate([slow, fast])), teeth=TEETH, clock_period_s=CLOCK_S
    )
    assert tl.dropped[0].reason == BELOW_MINIMUM_SPEED
    assert tl.segments[-1].stop == 3300
    assert all(s.start >= 299 for s in tl.segments)


def test_missing_tooth_shifts_tooth_numbering():
    t = constant_speed_times(80.0, 6000)
    kept = np.delete(t, [2500])  # one tooth event lost
    tl = timeline_from_counter(counter_for(kept), teeth=TEETH, clock_period_s=CLOCK_S)
    assert [d.reason for d in tl.dropped] == [MISSING_TOOTH_EVENTS]
    assert [(s.start, s.stop, s.tooth_offset) for s in tl.segments] == [
        (0, 2500, 0),
        (2500, 5999, 1),
    ]


def test_duplicate_and_impossible_jump_are_flagged():
    t = constant_speed_times(80.0, 6000)
    counter = counter_for(t).astype(np.int64)
    counter[1000] = counter[999]  # logged twice
    counter[4000] = (counter[4000] + 2500) % 65536  # corrupt reading: +60 %, then -60 %
    tl = timeline_from_counter(counter, teeth=TEETH, clock_period_s=CLOCK_S)
    reasons = {d.reason for d in tl.dropped}
    assert DUPLICATE_EVENT in reasons, tl.dropped
    assert IMPLAUSIBLE_JUMP in reasons, tl.dropped
    # The intervals next to each fault stay valid: only the faulty ones are dropped.
    dropped_events = sum(d.last_event - d.first_event + 1 for d in tl.dropped)
    assert dropped_events <= 4, tl.dropped


def test_too_short_stretch_between_faults_is_dropped():
    t = constant_speed_times(80.0, 3000)
    counter = counter_for(t).astype(np.int64)
    counter[1500:] = (counter[1500:] + 3000) % 65536
    counter[1540:] = (counter[1540:] + 3000) % 65536  # only 40 good events in between
    tl = timeline_from_counter(counter, teeth=TEETH, clock_period_s=CLOCK_S)
    assert "too_short" in {d.reason for d in tl.dropped}
    assert all(s.n_events >= 4 * TEETH for s in tl.segments)


def test_segments_and_dropped_partition_the_intervals():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 20000))
    counter = counter_for(t).astype(np.int64)
    for k in rng.choice(np.arange(10, 19990), 15, replace=False):
        counter[k] = rng.integers(0, 65536)
    tl = timeline_from_counter(counter, teeth=TEETH, clock_period_s=CLOCK_S)
    covered = np.zeros(t.size - 1, dtype=int)  # interval j ends at event j + 1
    for s in tl.segments:
        covered[s.start : s.stop - 1] += 1
    for d in tl.dropped:
        covered[d.first_event - 1 : d.last_event] += 1
    assert_array_equal(covered, 1, err_msg="every interval is in exactly one segment or stretch")
    assert (np.diff(tl.t_s) >= 0).all(), "times never go back"


def test_times_input_gives_the_same_segments_as_counters():
    drive = constant_speed_times(80.0, 4000)
    after = constant_speed_times(80.0, 4000, t0=drive[-1] + 7.3)
    t = np.concatenate([drive, after])
    from_times = timeline_from_times(t, teeth=TEETH)
    from_counter = timeline_from_counter(counter_for(t), teeth=TEETH, clock_period_s=CLOCK_S)
    assert [(s.start, s.stop) for s in from_times.segments] == [
        (s.start, s.stop) for s in from_counter.segments
    ]
    assert [d.reason for d in from_times.dropped] == [BELOW_MINIMUM_SPEED]
    assert_allclose(from_times.t_s[:4000], t[:4000] - t[0], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(counter=np.array([1.0, 2.0, 3.0])), "counter must be an integer array"),
        (dict(counter=np.array([True, False])), "counter must be an integer array"),
        (dict(counter=np.ones((3, 2), dtype=int)), "counter must be 1-D"),
        (dict(counter=np.array([5], dtype=int)), "counter needs at least 2"),
        (dict(counter=np.array([1, 70000, 3])), r"event 1 has 70000"),
        (dict(counter=np.array([1, -3, 3])), r"event 1 has -3"),
        (dict(counter=np.arange(10), teeth=1), "teeth must be >= 2"),
        (dict(counter=np.arange(10), clock_period_s=0.0), "clock_period_s must be a positive"),
        (dict(counter=np.arange(10), clock_period_s=np.nan), "clock_period_s must be a positive"),
        (dict(counter=np.arange(10), counter_bits=1), "counter_bits must be >= 2"),
    ],
)
def test_bad_arguments_name_the_parameter(kwargs, message):
    args = dict(teeth=TEETH, clock_period_s=CLOCK_S, counter_bits=16) | kwargs
    counter = args.pop("counter")
    with pytest.raises(ValueError, match=message):
        timeline_from_counter(counter, **args)


def test_bad_times_and_config():
    with pytest.raises(ValueError, match="time_s must be non-decreasing; event 2"):
        timeline_from_times(np.array([0.0, 1.0, 0.5]), teeth=TEETH)
    with pytest.raises(ValueError, match="time_s must be finite"):
        timeline_from_times(np.array([0.0, np.nan, 0.5]), teeth=TEETH)
    with pytest.raises(ValueError, match="max_relative_change"):
        SegmentationConfig(max_relative_change=1.5)
    with pytest.raises(ValueError, match="max_missing_teeth must be at most 1000, got 1001"):
        SegmentationConfig(max_missing_teeth=1001)


def test_interval_runs_equal_the_runs_found_with_numpy():
    rng = np.random.default_rng(9)
    for trial in range(200):
        n = int(rng.integers(1, 60))
        code = np.where(rng.random(n) < 0.6, 0, rng.integers(1, 5, n)).astype(np.int8)
        missing = np.where(code == 3, rng.integers(1, 4, n), 0).astype(np.int16)
        starts, stops, missing_before, worst = interval_runs(code, missing)
        bad = code > 0
        edges = np.flatnonzero(np.diff(np.concatenate(([-1], bad.astype(int), [-1]))))
        assert_array_equal(starts, edges[:-1], err_msg=f"trial {trial}: starts of {code}")
        assert_array_equal(stops, edges[1:], err_msg=f"trial {trial}: stops of {code}")
        before = np.concatenate(([0], np.cumsum(missing)))[starts]
        assert_array_equal(missing_before, before, err_msg=f"trial {trial}: teeth lost before")
        for r, (a, b) in enumerate(zip(starts, stops, strict=True)):
            run = code[a:b]
            expected = run[run > 0].min() if bad[a] else 0
            assert worst[r] == expected, (trial, code, r)
