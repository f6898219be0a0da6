"""The browser's copies of the server's names (static/js/util.js) equal the server's."""

import json
import re
from pathlib import Path

from app.drives.models import DriveStatus
from app.pipeline.detection import Status
from app.pipeline.vehicle import WHEELS

UTIL_JS = (Path(__file__).resolve().parents[1] / "static" / "js" / "util.js").read_text()


def test_wheel_names_are_the_servers():
    found = re.search(r"export const WHEELS = (\[[^\]]*\]);", UTIL_JS)
    assert found, "util.js exports WHEELS"
    assert tuple(json.loads(found.group(1))) == WHEELS


def test_drive_statuses_are_the_servers():
    assert frozen_object("STATUS") == {s.name: s.value for s in DriveStatus}


def frozen_object(name: str) -> dict[str, str]:
    found = re.search(rf"export const {name} = Object\.freeze\(\{{([^}}]*)\}}\);", UTIL_JS)
    assert found, f"util.js exports {name}"
    return dict(re.findall(r"(\w+): \"(\w+)\"", found.group(1)))


def test_verdicts_are_the_servers():
    assert frozen_object("VERDICT") == {s.value: s.value for s in Status}


def test_no_page_spells_a_status_out():
    scripts = (Path(__file__).resolve().parents[1] / "static" / "js").glob("*.js")
    quoted = re.compile(r"status [!=]== \"")
    offenders = [p.name for p in scripts if quoted.search(p.read_text())]
    assert not offenders, f"compare against STATUS.<name> instead: {offenders}"
