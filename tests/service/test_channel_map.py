"""A vehicle's channel_map: MDF4 channels named as the ECU names them."""

from __future__ import annotations

import json

import pytest

from app.core.errors import BadInputError
from app.vehicles.channels import check_channel_map, likely_channels, resolve
from tests.service.conftest import wait_for
from tests.service.drive_files import mdf_bytes, simulated, v70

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


def test_the_api_refuses_a_bad_map_naming_the_wheel(api):
    made = api.post("/api/vehicles", json=v70(channel_map={"FL": "(unclosed"}))
    assert made.status_code == 422 and "channel_map" in made.text and "FL" in made.text, made.text
    unknown = api.post("/api/vehicles", json=v70(channel_map={"XX": "a"}))
    assert unknown.status_code == 422 and "channel_map" in unknown.text, unknown.text
