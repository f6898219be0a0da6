"""The browser's copies of the server's names (static/js/util.js) equal the server's."""

import json
import re
from pathlib import Path

from app.calibrations import changes
from app.campaigns.models import NAME_MAX_CHARS
from app.campaigns.schemas import DESCRIPTION_MAX_CHARS
from app.drives.models import LABEL_MAX_CHARS, DriveStatus
from app.pipeline.detection import Status
from app.pipeline.judgement import Basis
from app.pipeline.outcomes import OutcomeClass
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


def test_verdict_bases_are_the_servers():
    assert frozen_object("BASIS") == {b.value: b.value for b in Basis}


def test_outcome_classes_are_the_servers():
    assert frozen_object("OUTCOME") == {c.value: c.value for c in OutcomeClass}


def test_the_label_limit_is_the_servers():
    found = re.search(r"export const LABEL_MAX_CHARS = (\d+);", UTIL_JS)
    assert found and int(found.group(1)) == LABEL_MAX_CHARS
    scripts = (Path(__file__).resolve().parents[1] / "static" / "js").glob("*.js")
    spelled = [
        p.name for p in scripts if re.search(rf"maxlength: {LABEL_MAX_CHARS}\b", p.read_text())
    ]
    assert not spelled, f"use LABEL_MAX_CHARS in {spelled}"


def test_no_page_spells_a_status_out():
    scripts = (Path(__file__).resolve().parents[1] / "static" / "js").glob("*.js")
    quoted = re.compile(r"status [!=]== \"")
    offenders = [p.name for p in scripts if quoted.search(p.read_text())]
    assert not offenders, f"compare against STATUS.<name> instead: {offenders}"


def test_the_campaign_limits_are_the_servers():
    for name, value in (
        ("CAMPAIGN_NAME_MAX_CHARS", NAME_MAX_CHARS),
        ("CAMPAIGN_DESCRIPTION_MAX_CHARS", DESCRIPTION_MAX_CHARS),
    ):
        found = re.search(rf"export const {name} = (\d+);", UTIL_JS)
        assert found and int(found.group(1)) == value, name


def test_change_statuses_are_the_servers():
    server = (changes.PROPOSED, changes.APPLIED, changes.DISMISSED)
    assert frozen_object("CHANGE_STATUS") == {s: s for s in server}


TIMEMARKS_JS = (Path(__file__).resolve().parents[1] / "static" / "js" / "timemarks.js").read_text()


def js_number(source: str, name: str) -> float:
    found = re.search(rf"export const {name} = ([\d.]+);", source)
    assert found, f"timemarks.js exports {name}"
    return float(found.group(1))


def test_the_time_plots_rules_are_the_servers():
    """The pages break lines at the server's gaps and explain an empty track with the
    pipeline's own limits."""
    from app.drives.presenters import GAP_STEPS
    from app.pipeline.events import BELOW_MINIMUM_SPEED
    from app.pipeline.tracking import TrackConfig
    from app.pipeline.wheel import WheelConfig

    assert js_number(TIMEMARKS_JS, "GAP_STEPS") == GAP_STEPS
    assert js_number(TIMEMARKS_JS, "MIN_EVENT_RATE_HZ") == WheelConfig().min_event_rate_hz
    assert js_number(TIMEMARKS_JS, "BLOCK_S") == TrackConfig().block_s
    assert f'BELOW_MINIMUM_SPEED = "{BELOW_MINIMUM_SPEED}"' in TIMEMARKS_JS


def test_the_vehicle_forms_bounds_are_the_servers_in_the_forms_units():
    """Issue 25: a form refuses what the server would, in its own units, instead of sending it
    and showing "clock_period_s: Input should be less than or equal to 0.001" under a field
    labelled "Clock period (µs)"."""
    from app.vehicles import schemas

    found = re.search(r"export const VEHICLE_LIMITS = Object\.freeze\(\{([^}]*)\}\);", UTIL_JS)
    assert found, "util.js exports VEHICLE_LIMITS"
    limits = {
        k: (float(a), float(b))
        for k, a, b in re.findall(r"(\w+): \[([\d.]+), ([\d.]+)\]", found.group(1))
    }
    assert limits["teeth"] == (schemas.MIN_TEETH, schemas.MAX_TEETH)
    assert limits["counter_bits"] == (schemas.MIN_COUNTER_BITS, schemas.MAX_COUNTER_BITS)
    clock = (schemas.MIN_CLOCK_PERIOD_S * 1e6, schemas.MAX_CLOCK_PERIOD_S * 1e6)
    assert all(abs(a - b) < 1e-12 for a, b in zip(limits["clock_us"], clock, strict=True))
    assert limits["radius_mm"] == tuple(
        1000 * b for b in bounds(schemas.VehicleUpdate, "rolling_radius_m")
    ), "the form's lower bound is exclusive too (its min is one mm above)"
    assert limits["nominal_kpa"] == bounds(schemas.VehicleUpdate, "nominal_pressure_kpa")
    labels = re.search(r"export const VEHICLE_LABELS = Object\.freeze\(\{([^}]*)\}\);", UTIL_JS)
    assert labels, "util.js exports VEHICLE_LABELS"
    named = set(re.findall(r"(\w+): \"", labels.group(1)))
    assert named <= set(schemas.VehicleUpdate.model_fields), named
    assert {"teeth", "clock_period_s", "counter_bits", "rolling_radius_m"} <= named


def bounds(model, name: str) -> tuple[float, float]:
    """(lower, upper) of a pydantic field's gt/ge and le/lt."""
    import annotated_types as at

    lower = upper = float("nan")
    for m in model.model_fields[name].metadata:
        if isinstance(m, at.Gt | at.Ge):
            lower = float(m.gt if isinstance(m, at.Gt) else m.ge)
        if isinstance(m, at.Lt | at.Le):
            upper = float(m.lt if isinstance(m, at.Lt) else m.le)
    return lower, upper
