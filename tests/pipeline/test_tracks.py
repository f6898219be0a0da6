"""What the judgement reads of a drive (app/pipeline/tracks.py): eq. (5.2), track checks."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.pipeline.tracks import WheelTrack, radius_epsilon
from app.pipeline.vehicle import WHEELS
from tests.pipeline.tracks_helpers import track


def test_radius_epsilon_is_eq_5_2_exactly():
    tracks = {
        w: track(45.0, seconds=20.0, speed_factor=factor)
        for w, factor in zip(WHEELS, (1.002, 1.0, 0.999, 1.0), strict=True)
    }
    t, eps = radius_epsilon(tracks)
    assert t.size == 10
    assert_allclose(eps, 1.002 - 0.999, rtol=1e-9, err_msg="w_FL/w_FR - w_RL/w_RR")
    del tracks["RR"]
    assert radius_epsilon(tracks)[1].size == 0, "needs all four wheels"


def test_a_track_with_arrays_of_different_lengths_is_refused():
    with pytest.raises(ValueError, match="std_hz must have as many entries"):
        WheelTrack(np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="profile_t_s and profile_speed_rad_s differ"):
        WheelTrack(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="bandwidth_hz must be empty or have 3 entries"):
        WheelTrack(*[np.zeros(3)] * 4, bandwidth_hz=np.zeros(2))
    assert WheelTrack(*[np.zeros(3)] * 4, bandwidth_hz=np.zeros(3)).bandwidth_hz.size == 3
