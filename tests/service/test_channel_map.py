"""A vehicle's channel_map: MDF4 channels named as the ECU names them."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.core.errors import BadInputError
from app.drives import ingest
from app.vehicles.channels import check_channel_map, likely_channels, resolve
from tests.service.conftest import wait_for
from tests.service.drive_files import csv_bytes, mdf_bytes, simulated, v70

ECU = {"FL": "WhlCntr_FL", "RR": "WhlCntr_RR"}
NAMES = ["time", "WhlCntr_FL", "WhlCntr_RR", "VehSpd", "WhlCntr_FL_Qual"]


def test_exact_names_win_patterns_must_match_one_and_absent_wheels_are_absent():
    assert resolve(NAMES, {"FL": "WhlCntr_FL", "RR": ".*_RR$", "RL": ".*_RL$"}) == ECU
    with pytest.raises(BadInputError, match=r"channel_map.FL \('WhlCntr_FL.\*'\) matches 2"):
        resolve(NAMES, {"FL": "WhlCntr_FL.*"})
    with pytest.raises(BadInputError, match="FL and FR both map to channel 'WhlCntr_FL'"):
        resolve(NAMES, {"FL": "WhlCntr_FL", "FR": "Whl.*_FL"})


def test_no_match_lists_the_channels_and_suggests_the_map():
    with pytest.raises(BadInputError) as refused:
        resolve(NAMES, None)
    message = refused.value.detail
    assert "its channels: WhlCntr_FL, WhlCntr_RR, VehSpd, WhlCntr_FL_Qual" in message, message
    assert 'set the vehicle\'s channel_map to {"FL": "WhlCntr_FL", "RR": "WhlCntr_RR"}' in message
    assert likely_channels(["ABS.fl", "ABS.FR", "xFL"]) == {"FL": "ABS.fl", "FR": "ABS.FR"}


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ({"XX": "a"}, "channel_map: unknown wheel 'XX'"),
        ({"FL": "("}, r"channel_map.FL: not a regular expression"),
        ({"FL": ""}, "channel_map.FL must be a channel name or a regular expression"),
        ({"FL": "a\x00"}, "channel_map.FL must be a channel name or a regular expression"),
        ([1], "channel_map must be a JSON object"),
    ],
)
def test_bad_maps_are_refused_naming_the_wheel(value, message):
    with pytest.raises(BadInputError, match=message):
        check_channel_map(value)


def test_an_mdf4_with_ecu_names_is_read_through_the_vehicles_map(api, tmp_path):
    data = mdf_bytes(simulated(seconds=20.0, seed=91), tmp_path, names=ECU)
    vehicle = api.post("/api/vehicles", json=v70()).json()
    assert vehicle["channel_map"] == {"FL": "FL", "FR": "FR", "RL": "RL", "RR": "RR"}
    upload = f"/api/vehicles/{vehicle['id']}/drives"
    refused = api.post(upload, files={"file": ("ecu.mf4", data)})
    assert refused.status_code == 422, refused.text
    assert '{"FL": "WhlCntr_FL", "RR": "WhlCntr_RR"}' in refused.json()["detail"]
    patched = api.patch(
        f"/api/vehicles/{vehicle['id']}", json={"channel_map": {"FL": ".*_FL$", "RR": ".*_RR$"}}
    )
    assert patched.status_code == 200 and patched.json()["channel_map"]["FL"] == ".*_FL$"
    accepted = api.post(upload, files={"file": ("ecu.mf4", data)})
    assert accepted.status_code == 202, accepted.text
    drive = wait_for(api, accepted.json()["id"])
    assert drive["status"] == "done" and set(drive["wheels"]) == {"FL", "RR"}, drive
    reset = api.patch(f"/api/vehicles/{vehicle['id']}", json={"channel_map": None}).json()
    assert reset["channel_map"] == {"FL": "FL", "FR": "FR", "RL": "RL", "RR": "RR"}


def test_an_upload_can_bring_its_own_map(api, tmp_path):
    names = {"FL": "ABS_ToothCnt_FL", "RR": "ABS_ToothCnt_RR"}
    data = mdf_bytes(simulated(seconds=20.0, seed=92), tmp_path, names=names)
    vehicle = api.post("/api/vehicles", json=v70()).json()
    upload = f"/api/vehicles/{vehicle['id']}/drives"
    own = json.dumps(names)
    response = api.post(upload, files={"file": ("own.mf4", data)}, data={"channel_map": own})
    assert response.status_code == 202, response.text
    drive = wait_for(api, response.json()["id"])
    assert drive["status"] == "done" and set(drive["wheels"]) == {"FL", "RR"}, drive
    bad = api.post(upload, files={"file": ("own.mf4", data)}, data={"channel_map": '{"FL": "["}'})
    assert bad.status_code == 422 and "channel_map.FL: not a regular expression" in bad.text


def test_a_pattern_that_backtracks_for_ever_takes_no_time_and_blocks_no_one(api, service):
    """Issue 22, defect 1 (ReDoS): with Python's `re`, ``(a+)+`` against a 29-character label
    took 59 s to refuse and held the web process meanwhile, doubling with each character; here
    40. The upload's own map and a vehicle's map an admin set run the same match."""
    rows = "wheel,counter\nFL,1\nFL,100\n" + "a" * 40 + "!,5\nFL,200\n"
    own = api.post("/api/vehicles", json=v70()).json()
    upload = f"/api/vehicles/{own['id']}/drives"
    with service.anonymous() as other:
        # The request gives up long before `re` would have finished (about 2**40 steps).
        refused = api.post(
            upload,
            files={"file": ("redos.csv", rows.encode())},
            data={"channel_map": '{"FR": "(a+)+"}'},
            timeout=30,
        )
        assert refused.status_code == 422, refused.text
        assert other.get("/healthz", timeout=30).status_code == 200
    stored = api.post("/api/vehicles", json=v70(channel_map={"FR": "(a+)+"})).json()
    answer = api.post(
        f"/api/vehicles/{stored['id']}/drives",
        files={"file": ("redos.csv", rows.encode())},
        timeout=30,
    )
    assert answer.status_code == 422, answer.text
    lookaround = api.post("/api/vehicles", json=v70(channel_map={"FL": "(?=FL).*"}))
    assert lookaround.status_code == 422 and "RE2" in lookaround.text, lookaround.text


def test_the_api_refuses_a_bad_map_naming_the_wheel(api):
    made = api.post("/api/vehicles", json=v70(channel_map={"FL": "(unclosed"}))
    assert made.status_code == 422 and "channel_map" in made.text and "FL" in made.text, made.text
    unknown = api.post("/api/vehicles", json=v70(channel_map={"XX": "a"}))
    assert unknown.status_code == 422 and "channel_map" in unknown.text, unknown.text


# CSV and Parquet: the map names a `wheel` column's labels (long), or a counter column per
# wheel (wide, as a logger's or asammdf's export writes one).


def parse(path, channel_map=None):
    return ingest.parse_drive_file(path, counter_bits=16, min_events=192, channel_map=channel_map)


def assert_same_events(got, want, wheels=("FL", "RR")):
    assert got.kind == want.kind and sorted(got.wheels) == sorted(wheels), sorted(got.wheels)
    for wheel in wheels:
        np.testing.assert_array_equal(got.wheels[wheel], want.wheels[wheel], err_msg=wheel)


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    drive = simulated(seconds=15.0, seed=93)
    path = tmp_path_factory.mktemp("plain") / "plain.csv"
    path.write_bytes(csv_bytes(drive))
    return drive, path, parse(path)


def test_long_labels_are_mapped_and_plain_wheel_names_still_work(plain, tmp_path):
    _, plain_path, want = plain
    renamed = tmp_path / "ecu.csv"
    text = plain_path.read_text().replace("FL,", "WhlCntr_FL,").replace("RR,", "WhlCntr_RR,")
    renamed.write_text(text)
    with pytest.raises(BadInputError) as refused:
        parse(renamed)
    assert refused.value.detail == (
        "line 2, column wheel: unknown wheel 'WhlCntr_RR' (expected one of FL, FR, RL, RR); set "
        'the vehicle\'s channel_map to {"FL": "WhlCntr_FL", "RR": "WhlCntr_RR"}'
    ), refused.value.detail
    assert_same_events(parse(renamed, {"FL": ".*_FL$", "RR": "WhlCntr_RR"}), want)
    parquet = tmp_path / "ecu.parquet"
    rows = [line.split(",") for line in text.splitlines()[1:]]
    pq.write_table(
        pa.table({"wheel": [r[0] for r in rows], "counter": [int(r[1]) for r in rows]}), parquet
    )
    assert_same_events(parse(parquet, {"FL": ".*_FL$", "RR": ".*_RR$"}), want)
    # A vehicle mapped for its ECU's names still takes a file labelled FL/RR.
    assert_same_events(parse(plain_path, {"FL": ".*_FL$", "RR": ".*_RR$"}), want)
    both = tmp_path / "both.csv"
    both.write_text(plain_path.read_text() + "WhlCntr_FL,123\n")
    with pytest.raises(BadInputError, match="labels 'FL' and 'WhlCntr_FL' are both wheel FL"):
        parse(both, {"FL": ".*_FL$"})


# asammdf's export (not ours) calls a pandas API that pandas now deprecates.
@pytest.mark.filterwarnings("ignore:The inplace keyword in DataFrame.set_index")
@pytest.mark.parametrize("single_time_base", [True, False])
def test_a_wide_csv_as_asammdf_exports_it_gives_the_logged_counters(
    plain, tmp_path, single_time_base
):
    """One time base: every row holds every wheel's last counter; a file per group: one wheel
    with its own times. Either way the counters must come back exactly."""
    from asammdf import MDF

    drive, _, want = plain
    source = tmp_path / "ecu.mf4"
    source.write_bytes(mdf_bytes(drive, tmp_path, names=ECU))
    with MDF(source) as mdf:
        mdf.export("csv", tmp_path / "export.csv", single_time_base=single_time_base)
    exported = sorted(tmp_path.glob("export*.csv"))
    header = exported[0].read_text().splitlines()[0]
    if single_time_base:
        assert header == "timestamps,WhlCntr_FL,WhlCntr_RR", header
        assert_same_events(parse(exported[0], {"FL": ".*_FL$", "RR": ".*_RR$"}), want)
    else:
        assert [f.read_text().splitlines()[0] for f in exported] == [
            "timestamps,WhlCntr_FL",
            "timestamps,WhlCntr_RR",
        ]
        for path, wheel in zip(exported, ("FL", "RR"), strict=True):
            got = parse(path, {"FL": ".*_FL$", "RR": ".*_RR$"})
            assert_same_events(got, want, wheels=(wheel,))


def test_a_wide_parquet_with_empty_cells_gives_the_logged_counters(plain, tmp_path):
    drive, _, want = plain
    names, counters = drive.logging_order("counter")
    columns = {
        f"WhlCntr_{w}": pa.array(np.where(names == w, counters, 0), mask=names != w)
        for w in ("FL", "RR")
    }
    path = tmp_path / "wide.parquet"
    pq.write_table(pa.table({"t_s": drive.logging_order("time_s")[1]} | columns), path)
    assert_same_events(parse(path, ECU), want)


def test_wide_errors_name_the_line_and_column_and_what_was_found(tmp_path):
    lines = ["t,WhlCntr_FL,WhlCntr_RR"] + [f"{i},{100 + 7 * i}," for i in range(300)]
    bad_value, bad_range = list(lines), list(lines)
    bad_value[42] = "41,,ten"
    bad_range[43] = "42,70000,"
    for rows, message in (
        (bad_value, "line 43, column WhlCntr_RR: 'ten' is not an integer"),
        (bad_range, "line 44, column WhlCntr_FL: 70000 is outside [0, 2**16)"),
    ):
        path = tmp_path / "wide.csv"
        path.write_text("\n".join(rows) + "\n")
        with pytest.raises(BadInputError) as refused:
            parse(path, ECU)
        assert refused.value.detail.startswith(message), refused.value.detail
    path = tmp_path / "unmapped.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BadInputError) as refused:
        parse(path)
    assert refused.value.detail == (
        "CSV header needs a 'wheel' column beside 'counter' or 'time_s', or a counter column "
        "per wheel named as the vehicle's channel_map says (FL: 'FL', FR: 'FR', RL: 'RL', RR: "
        "'RR'); found t, WhlCntr_FL, WhlCntr_RR. Likely wheels: set the vehicle's channel_map "
        'to {"FL": "WhlCntr_FL", "RR": "WhlCntr_RR"}'
    ), refused.value.detail
