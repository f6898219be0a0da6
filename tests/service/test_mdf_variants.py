"""MDF as the lab's loggers write it, every variant built by asammdf itself: MDF 4.x and 3.x,
a channel group per wheel or one for all, compressed data blocks, and tooth events whose only
time is the ECU's clock in the group's master."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.errors import BadInputError
from app.drives import ingest
from tests.service.conftest import wait_for
from tests.service.drive_files import mdf_bytes, mdf_time_master_bytes, simulated, v70

WHEELS4 = ("FL", "FR", "RL", "RR")


@pytest.fixture(scope="module")
def drive():
    return simulated(seconds=12.0, seed=71, wheels=WHEELS4)


def parse(tmp_path, data: bytes, name: str = "drive.bin", **kwargs):
    path = tmp_path / name  # the name says nothing: the content does
    path.write_bytes(data)
    return ingest.parse_drive_file(path, counter_bits=16, min_events=192, **kwargs)


def assert_counters_of(parsed, drive):
    assert parsed.kind == "counter", parsed.kind
    assert set(parsed.wheels) == set(drive.wheels), sorted(parsed.wheels)
    for wheel, simulated_wheel in drive.wheels.items():
        np.testing.assert_array_equal(
            parsed.wheels[wheel],
            simulated_wheel.counter.astype(np.int64),
            err_msg=f"wheel {wheel}: not the logged counters, in order",
        )


@pytest.mark.parametrize(
    ("version", "one_group", "compression", "file_format"),
    [
        ("4.10", False, 0, "mdf4"),
        ("4.10", True, 0, "mdf4"),  # invalidation bits mark the wheels that did not fire
        ("4.10", False, 1, "mdf4"),  # deflate
        ("4.10", True, 2, "mdf4"),  # transposed deflate
        ("3.30", False, 0, "mdf3"),
        ("3.30", True, 0, "mdf3"),  # no invalidation bits: the idle wheels hold their value
    ],
)
def test_every_layout_gives_the_logged_counters(
    tmp_path, drive, version, one_group, compression, file_format
):
    data = mdf_bytes(drive, tmp_path, version=version, one_group=one_group, compression=compression)
    # Compressed data sits in DZ blocks (counters and float times are near-random bits, so
    # deflate gains little here: the blocks, not the size, show it).
    assert (b"##DZ" in data) == bool(compression), "data blocks compressed as asked"
    parsed = parse(tmp_path, data)
    assert parsed.file_format == file_format
    assert_counters_of(parsed, drive)


def test_a_file_its_logger_did_not_finalise_is_read(tmp_path, drive):
    # What a logger leaves when the power goes mid-drive: the ID block still says "UnFinMF ".
    data = bytearray(mdf_bytes(drive, tmp_path))
    data[:8] = b"UnFinMF "
    parsed = parse(tmp_path, bytes(data))
    assert parsed.file_format == "mdf4"
    assert_counters_of(parsed, drive)


@pytest.mark.parametrize("version", ["4.10", "3.30"])
def test_without_counters_the_ecu_time_master_gives_the_event_times(tmp_path, drive, version):
    data = mdf_time_master_bytes(drive, tmp_path, version=version)
    # The physical channel beside the master (a tooth period in s): its events' times are the
    # master's. Or the map names the master itself.
    for channel_map in ({w: f"ToothPeriod_{w}" for w in WHEELS4}, {"FL": "ECU_time_FL"}):
        parsed = parse(tmp_path, data, channel_map=channel_map)
        assert parsed.kind == "time_s" and set(parsed.wheels) == set(channel_map)
        for wheel in channel_map:
            np.testing.assert_allclose(
                parsed.wheels[wheel],
                drive.wheels[wheel].event_t_s,
                rtol=0,
                atol=1e-12,
                err_msg=f"wheel {wheel}: the master's times, not the channel's values",
            )


def test_counters_and_event_times_do_not_mix(tmp_path, drive):
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    fl, fr = drive.wheels["FL"], drive.wheels["FR"]
    mdf.append([Signal(fl.counter.astype(np.uint16), fl.event_t_s, name="FL")])
    mdf.append([Signal(np.ones(fr.counter.size, np.float32), fr.event_t_s, name="FR")])
    path = mdf.save(tmp_path / "mixed.mf4", overwrite=True)
    mdf.close()
    with pytest.raises(BadInputError, match="wheels FL have counters but FR only event times"):
        parse(tmp_path, path.read_bytes())


def test_a_master_that_is_not_time_is_refused_naming_it(tmp_path, drive):
    from asammdf import MDF, Signal

    fl = drive.wheels["FL"]
    angle = np.cumsum(np.full(fl.counter.size, 7.5))  # degrees: sync type 2 is angle
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.ones(fl.counter.size), angle, name="FL", master_metadata=("phi", 2))])
    path = mdf.save(tmp_path / "angle.mf4", overwrite=True)
    mdf.close()
    with pytest.raises(BadInputError, match="channel FL: its group's master 'phi' is not time"):
        parse(tmp_path, path.read_bytes())


def test_mdf3_dat_and_ecu_time_uploads_are_processed(api, tmp_path):
    drive = simulated(seconds=20.0, seed=72)
    vehicle = api.post("/api/vehicles", json=v70()).json()
    upload = f"/api/vehicles/{vehicle['id']}/drives"
    dat = mdf_bytes(drive, tmp_path, version="3.30", one_group=True)
    ecu = mdf_time_master_bytes(drive, tmp_path)
    ecu_map = '{"FL": "ToothPeriod_FL", "RR": "ToothPeriod_RR"}'
    ids = []
    for name, data, form in (("run1.dat", dat, {}), ("ecu.mf4", ecu, {"channel_map": ecu_map})):
        response = api.post(upload, files={"file": (name, data)}, data=form)
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
    results = [wait_for(api, drive_id) for drive_id in ids]
    assert [r["file_format"] for r in results] == ["mdf3", "mdf4"]
    for result in results:
        assert result["status"] == "done" and set(result["wheels"]) == {"FL", "RR"}, result
    # Counters or the ECU's times: the same drive, so the same resonance, well inside the
    # track's own scatter (the 20-s drive's RR is at 70 % pressure).
    tracks = [api.get(f"/api/drives/{i}/resonance").json()["wheels"] for i in ids]
    for wheel in ("FL", "RR"):
        medians = [float(np.median(track[wheel]["f_hz"])) for track in tracks]
        assert abs(medians[0] - medians[1]) < 0.3, (wheel, medians)


def test_the_loggers_markers_become_notes_on_the_drives_timeline(tmp_path, drive):
    """MDF 4 event blocks (INCA writes one per key press, with a comment) are on the file's
    clock; the drive's time starts at its first tooth event."""
    first_s = min(float(w.event_t_s[0]) for w in drive.wheels.values())
    marks = [
        (first_s + 3.5, None, "RL deflated &amp; noted"),
        (first_s + 5.0, first_s + 7.0, "gravel"),
    ]
    parsed = parse(tmp_path, mdf_bytes(drive, tmp_path, events=marks))
    got = [(round(n.t_s, 3), n.end_s and round(n.end_s, 3), n.text) for n in parsed.notes]
    assert got == [(3.5, None, "RL deflated & noted"), (5.0, 7.0, "gravel")], got
    before = parse(tmp_path, mdf_bytes(drive, tmp_path, events=[(first_s - 30.0, None, "x")]))
    assert before.notes == (), "a marker long before the drive is not placed"
    assert parse(tmp_path, mdf_bytes(drive, tmp_path, version="3.30")).notes == ()


def test_an_uploaded_mdf4s_markers_are_listed_with_the_drive(api, tmp_path):
    sim = simulated(seconds=12.0, seed=73)
    first_s = min(float(w.event_t_s[0]) for w in sim.wheels.values())
    data = mdf_bytes(sim, tmp_path, events=[(first_s + 4.0, None, "valve opened")])
    vehicle = api.post("/api/vehicles", json=v70()).json()
    made = api.post(f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("ev.mf4", data)})
    assert made.status_code == 202, made.text
    assert wait_for(api, made.json()["id"])["status"] == "done"
    notes = api.get(f"/api/drives/{made.json()['id']}/markers").json()
    assert [(n["kind"], round(n["t_s"], 3), n["text"]) for n in notes] == [
        ("logger", 4.0, "valve opened")
    ], notes
