"""Every bad-input case of issue 2 at the core level: a `LangNavError` whose message names the
file, the key and the problem (cases in tests/bad_inputs.py; the CLI side is in tests/app)."""

from __future__ import annotations

import math

import pytest

from core.errors import DataError, LangNavError
from tests.bad_inputs import CASES, CONNECTIVITY, SCAN, assert_names


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_raises_a_clear_error(synthetic_world, case):
    case.breaks(synthetic_world)
    with pytest.raises(LangNavError) as caught:
        case.core(synthetic_world)
    assert_names(str(caught.value), case, synthetic_world.root)
    assert "\n" not in str(caught.value)


def test_data_error_carries_its_parts(synthetic_world):
    entries = synthetic_world.load(CONNECTIVITY)
    entries[4]["pose"][7] = math.nan  # JSON NaN: a number, but not a finite one
    synthetic_world.save(CONNECTIVITY, entries)
    with pytest.raises(DataError) as caught:
        synthetic_world.dataset().graph(SCAN)
    error = caught.value
    assert error.file.endswith(CONNECTIVITY) and error.key == "[4].pose"
    assert "finite" in error.problem


def test_intact_world_loads(synthetic_world):
    """The control: the unbroken world raises nothing on the same calls."""
    dataset = synthetic_world.dataset()
    assert len(dataset.episodes("val_seen")) == 2
    assert dataset.captions.caption(SCAN, "a", 0).global_cap == "a view 0"


@pytest.mark.parametrize("distance", [math.nan, math.inf, -0.5])
def test_episode_distance_must_be_a_length(tmp_path, distance):
    """A distance handed over as data (not only read from a file, where NaN and Infinity are not
    JSON) that is NaN, infinite or negative is refused, naming the entry."""
    from core.world.episodes import parse_episodes

    entry = {"path_id": 1, "scan": "s", "path": ["a", "b"], "heading": 0.0, "instructions": ["Go."], "distance": distance}
    with pytest.raises(DataError) as caught:
        parse_episodes(tmp_path / "R2R_x.json", [entry])
    assert caught.value.key == "[0].distance" and "is not a length" in caught.value.problem
