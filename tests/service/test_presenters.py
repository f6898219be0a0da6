"""The drive presenters on known inputs (no server: they are pure functions)."""

import numpy as np
from numpy.testing import assert_allclose

from app.drives import presenters
from app.drives.results import Spectra, StoredWheel, to_blob


def test_decimate_averages_groups_and_drops_what_is_not_finite():
    t = np.arange(10.0)
    f = np.array([1.0, 3.0, np.nan, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0, 17.0])
    out, thinned = presenters.decimate(t, {"f": f}, t0_s=None, t1_s=None, max_points=4)
    # 9 finite samples, groups of ceil(9 / 4) = 3; times to 0.1 ms, values to 5 decimals.
    assert thinned
    assert_allclose(out["t_s"], np.round([(0 + 1 + 3) / 3, (4 + 5 + 6) / 3, (7 + 8 + 9) / 3], 4))
    assert_allclose(out["f"], np.round([(1 + 3 + 5) / 3, (7 + 9 + 11) / 3, (13 + 15 + 17) / 3], 5))
    window, thinned = presenters.decimate(t, {"f": f}, t0_s=3.0, t1_s=5.0, max_points=10)
    assert not thinned and window["t_s"].tolist() == [3.0, 4.0, 5.0]


def test_periodogram_in_db_with_a_floor():
    spectra = Spectra(
        spectrum_freqs_hz=np.array([0.0, 1.23456]),
        spectrum_corrected_psd=np.array([0.0, 0.001]),
        spectrum_raw_psd=np.array([1.0, 100.0]),
    )
    out = presenters.periodogram_series({"FL": StoredWheel(to_blob(spectra))})["FL"]
    assert out == {"f_hz": [0.0, 1.235], "raw_db": [0.0, 20.0], "corrected_db": [-300.0, -30.0]}


def test_csv_has_a_row_per_wheel_and_sample_and_every_column():
    wheels = {
        "FL": {"t_s": np.array([0.5, 1.5]), "f_hz": np.array([45.0, 44.5])},
        "RR": {"t_s": np.array([0.5]), "f_hz": np.array([43.25])},
    }
    response = presenters.series_response(wheels, "csv", "drive-1-resonance", decimated=False)
    # Named as the export names the column (issue 25: the CSV said f_hz, the export resonance_hz).
    assert (
        response.body.decode() == "wheel,t_s,resonance_hz\nFL,0.5,45.0\nFL,1.5,44.5\nRR,0.5,43.25\n"
    )
    assert response.headers["content-disposition"] == 'attachment; filename="drive-1-resonance.csv"'
    assert (
        presenters.full_resolution("csv", 100) > 10**15
        and presenters.full_resolution("json", 100) == 100
    )


def test_decimate_never_averages_across_a_gap():
    """Issue 25, defect 1: a stop's gap (no sample from 160.75 to 163.35 s) was averaged into
    points inside it, drawn as a crawl at 12 km/h."""
    t = np.concatenate([np.arange(0.0, 160.8, 0.1), np.arange(163.35, 200.0, 0.1)])
    speed = np.where(t < 162, 12.0 + 0 * t, 30.0)
    out, thinned = presenters.decimate(t, {"v": speed}, t0_s=None, t1_s=None, max_points=300)
    assert thinned and out["t_s"].size <= 300, out["t_s"].size
    inside = (out["t_s"] > 160.75) & (out["t_s"] < 163.35)
    assert not inside.any(), f"points inside the gap: {out['t_s'][inside]}"
    assert_allclose(
        np.unique(out["v"]), [12.0, 30.0], err_msg="no group mixes both sides of the gap"
    )
    step = float(np.median(np.diff(out["t_s"])))
    assert np.diff(out["t_s"]).max() > presenters.GAP_STEPS * step, (
        "the thinned series still shows the gap as one (the page breaks its lines there)"
    )
