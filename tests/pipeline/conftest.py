import pytest

from tests.pipeline.tracks_helpers import learned_nominal


@pytest.fixture(scope="module")
def nominal():
    return learned_nominal()
