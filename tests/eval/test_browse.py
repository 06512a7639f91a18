"""Browse rows: derived columns from stored step records, filters, sorting, slice metrics."""

from __future__ import annotations

import pytest

from core.errors import ConfigError
from core.eval.browse import (
    RowFilter, episode_row, filter_rows, first_wrong_step, slice_metrics, slice_sr_interval, sort_rows,
)


def _step(step, choice, teacher, **extra):
    return {"step": step, "choice": choice, "teacher_choice": teacher, **extra}


def test_first_wrong_step_is_first_disagreement_with_teacher():
    assert first_wrong_step([_step(1, 0, 0), _step(2, 1, 2), _step(3, None, 1)]) == 2
    assert first_wrong_step([_step(1, 0, 0), _step(2, None, None)]) is None


def test_row_of_failed_and_successful_episodes(synthetic_world):
    dataset = synthetic_world.dataset()
    # 1_0 goes e -> a -> c -> d; stopping at a fails (a->d is 2 edges away, > 3 m)
    failed = episode_row(dataset, "val_seen", "1_0", ["e", "a"],
                         [_step(1, 0, 0, margin=0.4), _step(2, None, 1, margin=0.1,
                                                             greedy_parse={"kind": "unmatched"})])
    assert not failed.success and failed.first_wrong_step == 2 and failed.steps == 2
    assert failed.ne == pytest.approx(dataset.graph("synth01").distance("a", "d"))
    assert failed.min_margin == pytest.approx(0.1) and failed.unmatched == 1
    assert failed.instruction.startswith("Walk north")
    ok = episode_row(dataset, "val_seen", "2_0", ["b", "c"], [_step(1, 1, 1), _step(2, None, None)], has_edits=True)
    assert ok.success and ok.spl == pytest.approx(1.0) and ok.first_wrong_step is None and ok.has_edits


def test_filters_sorting_and_slice_metrics(synthetic_world):
    dataset = synthetic_world.dataset()
    rows = [
        episode_row(dataset, "val_seen", "2_0", ["b", "c"], [_step(1, 1, 1), _step(2, None, None)]),
        episode_row(dataset, "val_seen", "1_1", ["e"], [_step(1, None, 0)], has_edits=True),
        episode_row(dataset, "val_seen", "1_0", ["e", "a"], [_step(1, 0, 0), _step(2, None, 1)]),
    ]
    failures = filter_rows(rows, RowFilter(outcome="failure"))
    assert [r.instr_id for r in failures] == ["1_1", "1_0"]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(text="CLIMB"))] == ["1_0"]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(text="2_"))] == ["2_0"]  # the search also reads instr_ids
    assert [r.instr_id for r in filter_rows(rows, RowFilter(edited_only=True))] == ["1_1"]
    assert [r.instr_id for r in sort_rows(rows)] == ["1_0", "1_1", "2_0"]
    by_wrong = sort_rows(rows, "first_wrong_step", descending=True)
    assert [r.instr_id for r in by_wrong] == ["1_0", "1_1", "2_0"]  # None last
    summary = slice_metrics(failures)
    assert summary["count"] == 2 and summary["sr"] == 0.0
    assert slice_metrics([]) == {"count": 0}
    assert slice_sr_interval(failures) is None  # both instructions of path 1: one cluster, no interval
    low, high = slice_sr_interval(rows)  # paths 1 and 2 resampled whole
    assert 0.0 <= low <= slice_metrics(rows)["sr"] <= high <= 1.0 and low < high
    assert RowFilter.from_dict(RowFilter(outcome="failure", text="x").as_dict()) == RowFilter("failure", "x")


def test_bad_filter_and_sort_values_name_the_field():
    with pytest.raises(ConfigError, match="outcome"):
        RowFilter(outcome="maybe")
    with pytest.raises(ConfigError, match="sort"):
        sort_rows([], "colour")
    with pytest.raises(ConfigError, match="slice"):
        RowFilter.from_dict({"outcome": "all", "bogus": 1})
