"""Every bad-input case of issue 2 at the core level: a `LangNavError` whose message names the
file, the key and the problem (cases in tests/bad_inputs.py; the CLI side is in tests/app)."""

from __future__ import annotations

import math

import pytest

from core.errors import DataError, LangNavError
from tests.bad_inputs import CAPTIONS, CASES, CONNECTIVITY, SCAN, assert_names


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_raises_a_clear_error(synthetic_world, case):
    case.breaks(synthetic_world)
    with pytest.raises(LangNavError) as caught:
        case.core(synthetic_world)
    assert_names(str(caught.value), case, synthetic_world.root)
    assert "\n" not in str(caught.value)


VIEW_CASES = [c for c in CASES if c.file == CAPTIONS and c.key and c.key[0].isalpha()]  # a view's key: "a.12…"


@pytest.mark.parametrize("case", VIEW_CASES, ids=[c.name for c in VIEW_CASES])
def test_a_bad_view_fails_the_fast_check_and_the_full_one(synthetic_world, case):
    """`_well_formed` (the fast path) must refuse every view `_view` refuses, else the fast path
    reads a bad view unchecked: each caption case the file reader lets through fails both."""
    from core.textfiles import read_json
    from core.world.captions import _view, _well_formed  # noqa: PLC2701

    case.breaks(synthetic_world)
    path = synthetic_world.root / CAPTIONS
    try:
        data = read_json(path)
    except DataError:
        return  # refused as a file (NaN, a lone surrogate, NUL) before any view is looked at
    viewpoint, view = case.key.split(".")[:2]
    if view not in data[viewpoint]:
        return  # a missing view: the viewpoint's check, not the view's
    entry = data[viewpoint][view]
    assert _well_formed(entry) is None
    with pytest.raises(DataError) as caught:
        _view(path, f"{viewpoint}.{view}", entry)
    assert caught.value.key == case.key


def test_data_error_carries_its_parts(synthetic_world):
    entries = synthetic_world.load(CONNECTIVITY)
    entries[4]["pose"][7] = math.nan  # written as NaN, which Python's json reads but JSON has not
    synthetic_world.save(CONNECTIVITY, entries)
    with pytest.raises(DataError) as caught:
        synthetic_world.dataset().graph(SCAN)
    error = caught.value
    assert error.file.endswith(CONNECTIVITY) and error.key == "[4].pose[7]"
    assert "NaN is not a JSON number" in error.problem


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


@pytest.mark.parametrize(("text", "key", "name"), [
    ('{"a": [1, NaN]}', "a[1]", "NaN"), ('[{"b": {"c": -Infinity}}]', "[0].b.c", "-Infinity"),
    ("Infinity", None, "Infinity"),
])
def test_json_constants_outside_json_are_refused_naming_the_key(text, key, name):
    from core.textfiles import parse_json

    with pytest.raises(DataError) as caught:
        parse_json("f.json", text)
    assert caught.value.key == key and caught.value.problem.startswith(f"{name} is not a JSON number")
    with pytest.raises(DataError) as caught:  # a JSON-lines file's line number goes first
        parse_json("f.jsonl", text, "line 3")
    assert caught.value.key == ("line 3" if key is None else f"line 3.{key}".replace(".[", "["))


@pytest.mark.parametrize(("text", "key"), [
    ('{"a": [1, 1e400]}', "a[1]"), ('[{"b": {"c": -2.5E+0309}}]', "[0].b.c"), ("1" + "0" * 400 + ".0", None),
])
def test_a_number_too_large_for_a_float_is_refused_naming_the_key(text, key):
    """``json`` reads ``1e400`` as an infinity without a word (no NaN or Infinity constant to
    catch): a distance, NE or pose of it passed every finite-number check but the reader's."""
    from core.textfiles import parse_json

    with pytest.raises(DataError) as caught:
        parse_json("f.json", text)
    assert caught.value.key == key and caught.value.problem.startswith("a number too large for a float")
    assert parse_json("f.json", '{"a": 1e300, "e100": "suite100", "b": 1e-400}') == {"a": 1e300, "e100": "suite100", "b": 0.0}


def test_a_caption_as_long_as_an_edit_may_be_loads(synthetic_world):
    """The file limit is the edit limit (`storage.edits.check_caption`): a caption of 500
    characters loads, so the studio can write it back after an edit of its view."""
    from core.world.captions import MAX_CAPTION_CHARS

    captions = synthetic_world.load(f"captions/{SCAN}.json")
    captions["a"]["0"]["global_cap"] = "é" * MAX_CAPTION_CHARS
    synthetic_world.save(f"captions/{SCAN}.json", captions)
    assert synthetic_world.dataset().captions.caption(SCAN, "a", 0).global_cap == "é" * 500


def test_captions_of_an_excluded_viewpoint_are_allowed(synthetic_world):
    """An excluded viewpoint (``included: false``) is a real panorama a captioner may have
    captioned: its captions are kept, unused, where a viewpoint the scan lacks is an error."""
    captions = synthetic_world.load(f"captions/{SCAN}.json")
    captions["x"] = captions["a"]
    synthetic_world.save(f"captions/{SCAN}.json", captions)
    assert synthetic_world.dataset().captions.caption(SCAN, "x", 3).global_cap == "a view 3"
