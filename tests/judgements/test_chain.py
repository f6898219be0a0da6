"""The stored chain's validity rule and the state's storage form, without a server."""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np
import pytest

from app.drives.repository import DriveRef
from app.judgements.repository import ChainLink
from app.judgements.service import state_from_blob, state_to_blob, valid_prefix
from app.pipeline.detection import DetectionConfig, DetectorState
from tests.pipeline.tracks_helpers import drive, learned_nominal

T0 = datetime(2026, 12, 1, 8)


def refs(*ids_and_generations: tuple[int, int]) -> list[DriveRef]:
    return [
        DriveRef(i, T0 + timedelta(hours=n), "done", True, g)
        for n, (i, g) in enumerate(ids_and_generations)
    ]


def links(*ids_and_generations: tuple[int, int], start: int = 0) -> list[ChainLink]:
    return [ChainLink(100 + n, start + n, i, g) for n, (i, g) in enumerate(ids_and_generations)]


@pytest.mark.parametrize(
    ("chain", "drives", "valid", "what"),
    [
        (links(), refs((1, 1), (2, 1)), 0, "nothing stored yet"),
        (links((1, 1), (2, 1)), refs((1, 1), (2, 1)), 2, "up to date"),
        (links((1, 1)), refs((1, 1), (2, 1)), 1, "a new drive at the end"),
        (links((1, 1), (2, 1)), refs((1, 1), (3, 1), (2, 1)), 1, "a late upload in between"),
        (links((1, 1), (2, 1), (3, 1)), refs((1, 1), (3, 1)), 1, "a delete in the middle"),
        (links((1, 1), (2, 1)), refs((1, 1), (2, 2)), 1, "the last drive reprocessed"),
        (links((1, 1), (2, 1)), refs((2, 1), (1, 1)), 0, "two drives swapped in time"),
        (links((1, 1), (2, 1)), refs((1, 1)), 1, "the last drive queued again"),
        (links((2, 1), start=1), refs((2, 1)), 0, "the first row deleted under the others"),
    ],
)
def test_a_row_is_valid_while_everything_before_it_is_unchanged(chain, drives, valid, what):
    assert valid_prefix(chain, drives) == valid, what


def test_a_stored_state_reads_back_exactly_and_continues_as_the_fold_does():
    nominal = learned_nominal()
    config = DetectionConfig()
    drives = [drive(seed=s, seconds=200.0, shift={"RL": -1.0 * (s == 3)}) for s in (2, 3, 4)]
    state = DetectorState().after(drives[0], nominal, config)
    blob = state_to_blob(state)
    back = state_from_blob(blob)
    for name, array in state.to_arrays().items():
        np.testing.assert_array_equal(back.to_arrays()[name], array, err_msg=name)
    straight = DetectorState()
    for tracks in drives:
        straight = straight.after(tracks, nominal, config)
    resumed = back
    for tracks in drives[1:]:
        resumed = state_from_blob(state_to_blob(resumed.after(tracks, nominal, config)))
    assert resumed.assessment(nominal, config) == straight.assessment(nominal, config), (
        "a chain of stored states ends where one fold does"
    )
    assert len(blob) < 200_000, f"{len(blob)} bytes: small, whatever the history"
