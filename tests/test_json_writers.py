"""Every JSON writer of a file the project reads back writes what its reader accepts: a round
trip through writer and reader, and a writer handed NaN or an infinity (which `json.dumps`
writes by default and every reader refuses, `core.textfiles.parse_json`) fails naming the key,
leaving no file. The export's records, manifest and caption files round-trip in
tests/storage/test_import.py; a records line's ``*_json`` texts holding NaN are refused there."""

from __future__ import annotations

import json
import math

import pytest

from app.output import emit
from core.errors import DataError
from core.eval.results import write_results
from core.procgen.world import _write_json
from core.textfiles import json_text, parse_json, read_json
from core.training.demonstrations import DemoRecord, read_demos, write_demos
from core.training.recipe import write_manifest

RESULTS = [{"instr_id": "1_0", "trajectory": [["a", 0.5, 0.0], ["b", 6.2, -0.5]],
            "steps": [{"choice": 0, "margin": 0.25, "scores": [{"probability": 0.6}, {"probability": 0.4}]}]}]


def _with(value):
    """RESULTS with ``value`` as the first step's margin."""
    entries = json.loads(json.dumps(RESULTS))
    entries[0]["steps"][0]["margin"] = value
    return entries


def test_results_round_trip_and_a_nan_margin_is_refused_leaving_no_file(tmp_path):
    path = tmp_path / "results.json"
    write_results(path, RESULTS)
    assert read_json(path) == RESULTS
    for value, name in ((math.nan, "NaN"), (math.inf, "Infinity"), (-math.inf, "-Infinity")):
        path.unlink(missing_ok=True)
        with pytest.raises(DataError) as caught:
            write_results(path, _with(value))
        assert caught.value.file == str(path) and caught.value.key == "[0].steps[0].margin"
        assert caught.value.problem.startswith(f"{name} is not a JSON number: not written")
        assert list(tmp_path.iterdir()) == []  # neither the file nor its temporary


def test_demonstrations_round_trip(tmp_path):
    """A demonstration holds text and integers only: no writer of one can meet a NaN."""
    records = [DemoRecord("1_0", 1, "prompt\n", "a hallway", "s", "train"), DemoRecord("1_0", 2, "p2 ⟨é⟩", "Stop", "s", "train")]
    assert write_demos(tmp_path / "demos.jsonl", records) == 2
    assert read_demos(tmp_path / "demos.jsonl") == records


def test_world_files_round_trip_and_a_nan_pose_is_refused(tmp_path):
    entries = [{"image_id": "a", "pose": [1.0] * 16, "height": 1.5}]
    _write_json(tmp_path / "s_connectivity.json", entries)
    assert read_json(tmp_path / "s_connectivity.json") == entries
    entries[0]["pose"][7] = math.nan
    with pytest.raises(DataError, match=r"bad_connectivity.json: \[0\].pose\[7\]: NaN is not a JSON number"):
        _write_json(tmp_path / "bad_connectivity.json", entries)
    assert not (tmp_path / "bad_connectivity.json").exists()


def test_a_training_manifest_round_trips_and_a_nan_loss_is_refused(tmp_path):
    manifest = {"metrics": {"final_loss": 0.5, "val_loss": 0.75}, "data": {"objects": False}}
    write_manifest(tmp_path, manifest)
    assert read_json(tmp_path / "manifest.json") == manifest
    (tmp_path / "manifest.json").unlink()
    manifest["metrics"]["val_loss"] = math.nan
    with pytest.raises(DataError, match=r"manifest.json: metrics.val_loss: NaN is not a JSON number"):
        write_manifest(tmp_path, manifest)
    assert not (tmp_path / "manifest.json").exists()


def test_json_output_is_json_and_a_nan_in_it_is_an_error_printing_nothing(capsys):
    emit({"summary": {"fixable": 2, "share": 0.5}}, True, "text")
    assert parse_json("stdout", capsys.readouterr().out) == {"summary": {"fixable": 2, "share": 0.5}}
    with pytest.raises(DataError, match=r"^--json output: summary.share: NaN is not a JSON number"):
        emit({"summary": {"fixable": 2, "share": math.nan}}, True, "text")
    assert capsys.readouterr().out == ""


def test_json_text_names_the_whole_value_when_it_is_the_non_finite_one():
    with pytest.raises(DataError) as caught:
        json_text(-math.inf, "x.json")
    assert caught.value.key is None and caught.value.problem.startswith("-Infinity is not a JSON number")
