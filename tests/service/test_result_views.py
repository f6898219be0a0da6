"""The result views the API serves, computed from a processed wheel (pure functions)."""

import base64

import numpy as np
import pytest
from numpy.testing import assert_allclose

from app.drives import results, spectrogram
from app.drives.results import StoredWheel
from app.pipeline import process_wheel
from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive


@pytest.fixture(scope="module")
def stored():
    legs = [Leg(60, 50), Leg(60, 90), Leg(15, 0), Leg(90, 70)]  # a stop: two segments
    drive = simulate_drive(DriveScenario(legs=legs, wheels={"FL": WheelSetup()}), seed=4)
    small, uniform = results.pack(process_wheel(drive.wheels["FL"].counter, teeth=48))
    return StoredWheel(small, uniform)


def columns(stored, **window):
    return spectrogram.columns(stored.uniform.segments(), stored.uniform.fs_hz, **window)


def computed(stored, *, t0_s, t1_s, max_columns, encoding="json"):
    t, f, power_db = columns(stored, t0_s=t0_s, t1_s=t1_s, max_columns=max_columns)
    return spectrogram.body(t, f, power_db=power_db, encoding=encoding)


def stored_view(stored, encoding="json"):
    view = stored.spectrogram_view
    quantized = (float(view.spectrogram_db_min[0]), view.spectrogram_db_q)
    return spectrogram.body(
        view.spectrogram_t_s, view.spectrogram_f_hz, quantized=quantized, encoding=encoding
    )


def test_the_blobs_hold_every_part_and_nothing_else(stored):
    parts = [stored.track, stored.speed, stored.tooth_errors, stored.spectra, stored.uniform]
    assert stored.spectrogram_view is not None
    assert stored.track.resonance_hz.size > 10 and stored.uniform.fs_hz == 240.0
    for pack in (results.to_packed_blob, results.to_blob):  # now, and as stored before
        assert results.read_part(pack(*parts[:2]), results.ToothErrors) is None, (
            "a part a blob does not hold is absent, not half read"
        )
        back = results.read_part(pack(*parts[:2]), results.ResonanceTrack)
        assert back is not None and np.array_equal(back.resonance_hz, stored.track.resonance_hz)
    assert (
        stored.tooth_errors.tooth_errors_rad.size
        == 48
        == stored.tooth_errors.tooth_error_std_rad.size
    )


def test_a_zoom_transforms_only_its_range_and_gives_the_same_columns(stored):
    t_all, f_all, db_all = columns(stored, t0_s=None, t1_s=None, max_columns=10_000)
    t, f, db = columns(stored, t0_s=100.0, t1_s=180.0, max_columns=10_000)
    inside = (t_all >= 100.0) & (t_all <= 180.0)
    assert_allclose(t, t_all[inside], err_msg="the same window centres, across the stop")
    assert_allclose(db, db_all[inside], atol=1e-6, err_msg="the same power, computed alone")
    assert_allclose(f, f_all)
    starts = stored.uniform.uniform_t0_s
    assert t_all.min() < starts[1] < t_all.max(), "columns on both sides of the stop"
    after = t_all[t_all > starts[1]]
    assert after.min() - starts[1] < 3.0, "the second segment's columns start at its own time"


def test_the_stored_default_view_is_the_computed_one(stored):
    view = stored_view(stored)
    fresh = computed(stored, t0_s=None, t1_s=None, max_columns=spectrogram.DEFAULT_COLUMNS)
    assert view["t_s"] == pytest.approx(fresh["t_s"], abs=1e-3)
    assert np.abs(np.array(view["power_db"]) - np.array(fresh["power_db"])).max() <= 0.31, (
        "0.5 dB steps: within a quarter step plus rounding"
    )


@pytest.mark.parametrize("window", [(None, None), (100.0, 180.0)], ids=["stored", "zoomed"])
def test_the_byte_encoding_decodes_to_the_same_power(stored, window):
    t0, t1 = window
    if t0 is None:
        plain, packed = stored_view(stored), stored_view(stored, encoding="u8")
    else:
        window_ = {"t0_s": t0, "t1_s": t1, "max_columns": spectrogram.DEFAULT_COLUMNS}
        plain, packed = computed(stored, **window_), computed(stored, **window_, encoding="u8")
    assert "power_db" not in packed and packed["power_db_step"] == spectrogram.DB_STEP
    steps = np.frombuffer(base64.b64decode(packed["power_db_u8"]), dtype=np.uint8)
    decoded = packed["power_db_offset"] + packed["power_db_step"] * steps.reshape(
        len(packed["t_s"]), len(packed["f_hz"])
    )
    assert_allclose(packed["t_s"], plain["t_s"], err_msg="same columns")
    # Half a step of quantization (stored: already quantized) plus the 0.1 dB rounding of JSON.
    assert_allclose(
        decoded, plain["power_db"], atol=spectrogram.DB_STEP / 2 + 0.05, err_msg="row-major bytes"
    )


def test_the_raw_spectrum_holds_the_tooth_harmonics_the_corrected_one_removed(stored):
    # Guards against the two being swapped: the raw speed (2.15) carries the tooth-error
    # harmonics at multiples of the revolution rate; the corrected one (2.59) does not.
    f = stored.spectra.spectrum_freqs_hz
    raw = 10 * np.log10(stored.spectra.spectrum_raw_psd)
    corrected = 10 * np.log10(stored.spectra.spectrum_corrected_psd)
    assert (raw - corrected)[(f > 55) & (f < 115)].max() > 15, "harmonics stand out in raw"
    assert np.median(raw - corrected) > 0
