import numpy as np
import pytest
import scipy.signal

from app.pipeline.interpolation import UniformSignal
from app.pipeline.tracking import TrackConfig, resonance_track

FS = 240.0


def continuous_mode(f_hz, seconds, seed, decay_per_s=10.0, floor=0.02):
    """A continuous 2nd-order mode, simulated 10x oversampled and decimated to 240 Hz."""
    rng = np.random.default_rng(seed)
    fine = 10 * FS
    r = np.exp(-decay_per_s / fine)
    th = 2 * np.pi * f_hz / fine
    x = scipy.signal.lfilter(
        [1.0], [1.0, -2 * r * np.cos(th), r * r], rng.standard_normal(int(seconds * fine))
    )
    x = scipy.signal.decimate(x / x.std(), 10, ftype="fir")
    return 80.0 + 0.05 * x + floor * rng.standard_normal(x.size)


@pytest.mark.parametrize("f_hz", [38.0, 44.0, 50.0])
def test_track_is_unbiased_for_a_continuous_mode(f_hz):
    y = continuous_mode(f_hz, 120.0, seed=int(f_hz))
    track = resonance_track([UniformSignal(0.0, FS, y)])
    assert track.t_s.size >= 55, "an estimate per 2 s block"
    err = track.resonance_hz - f_hz
    # 60 overlapping estimates of std ~0.1-0.2 Hz: their mean is good to ~0.05 Hz.
    assert abs(err.mean()) < 0.1, f"bias {err.mean():.3f} Hz at {f_hz} Hz"
    z = err / track.std_hz
    assert 0.6 < np.std(z) < 1.6, f"standard errors miscalibrated: std(z) = {np.std(z):.2f}"


def test_an_estimate_every_block_of_valid_driving_across_segments():
    a = UniformSignal(0.0, FS, continuous_mode(45.0, 30.0, seed=1))
    b = UniformSignal(40.0, FS, continuous_mode(45.0, 21.0, seed=2))  # after a 10 s stop
    track = resonance_track([a, b])
    assert track.t_s.size == 15 + 10
    gaps = np.diff(track.t_s)
    assert gaps.max() == pytest.approx(12.0) and np.median(gaps) == pytest.approx(2.0)
    assert (track.n_blocks >= 3).all() and track.n_blocks.max() == 5


def test_slow_blocks_are_skipped():
    y = continuous_mode(45.0, 20.0, seed=3)
    y[: 5 * 480] -= 60.0  # first 10 s at 20 rad/s
    track = resonance_track([UniformSignal(0.0, FS, y)], min_speed_rad_s=30.0)
    assert track.t_s.min() > 10.0
    assert (track.speed_rad_s > 30.0).all()


def test_the_track_follows_a_step():
    y = np.concatenate([continuous_mode(46.0, 60.0, seed=4), continuous_mode(42.0, 60.0, seed=5)])
    track = resonance_track([UniformSignal(0.0, FS, y)], config=TrackConfig(window_s=10.0))
    before = track.resonance_hz[track.t_s < 50]
    after = track.resonance_hz[track.t_s > 70]
    assert before.mean() - after.mean() == pytest.approx(4.0, abs=0.3)


def test_empty_and_bad_input():
    assert resonance_track([]).t_s.size == 0
    short = UniformSignal(0.0, FS, np.ones(100))
    assert resonance_track([short]).t_s.size == 0, "shorter than a block: no estimate"
    with pytest.raises(ValueError, match="window_s must be >= block_s"):
        TrackConfig(block_s=4.0, window_s=2.0)
    with pytest.raises(ValueError, match="share one sample rate"):
        resonance_track([short, UniformSignal(0.0, 120.0, np.ones(100))])
    with pytest.raises(ValueError, match="block_s is too short"):
        resonance_track([short], config=TrackConfig(block_s=0.1, window_s=1.0))


def test_narrow_lines_are_not_a_resonance():
    # A steady line in the band (a tooth harmonic at constant speed, an engine order) fits as a
    # peak of almost no width; a tire's mode is ~3 Hz wide (decay 10/s). Only the tire counts.
    t = np.arange(int(60 * FS)) / FS
    rng = np.random.default_rng(8)
    line = 80.0 + 0.05 * np.sin(2 * np.pi * 34.2 * t) + 0.02 * rng.standard_normal(t.size)
    track = resonance_track([UniformSignal(0.0, FS, line)])
    assert track.t_s.size == 0 and track.n_lines > 20, (track.t_s.size, track.n_lines)
    tire = resonance_track([UniformSignal(0.0, FS, continuous_mode(45.0, 60.0, seed=9))])
    assert track.n_lines > 0 and tire.n_lines == 0 and tire.t_s.size >= 25
    np.testing.assert_allclose(
        tire.bandwidth_hz, 10.0 / np.pi, rtol=0.5, err_msg="width = decay / pi for a 10/s mode"
    )
    everything = resonance_track(
        [UniformSignal(0.0, FS, line)], config=TrackConfig(min_bandwidth_hz=0.0)
    )
    assert everything.t_s.size > 20, "with the check off the line is (wrongly) a resonance"
    with pytest.raises(ValueError, match="min_bandwidth_hz"):
        TrackConfig(min_bandwidth_hz=-1.0)
