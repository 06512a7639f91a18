"""Browse rows: derived columns from stored step records, filters, sorting, slice metrics."""

from __future__ import annotations

import dataclasses

import pytest

from core.errors import ConfigError
from core.eval.browse import EpisodeRow, RowFilter, filter_rows, slice_metrics, slice_sr_interval, sort_rows


def _row(instr_id, success, first_wrong, has_edits=False, min_margin=None, unmatched=0, scan="synth01", ne=None, spl=None):
    instruction = {"2_0": "Go east.", "1_1": "Go up.", "1_0": "Walk north and climb the stairs."}[instr_id]
    ne = (0.0 if success else 4.0) if ne is None else ne
    spl = (1.0 if success else 0.0) if spl is None else spl
    return EpisodeRow(instr_id, "val_seen", scan, success, ne, spl,
                      first_wrong, 2, instruction, has_edits, min_margin=min_margin, unmatched=unmatched)


def test_filters_sorting_and_slice_metrics():
    rows = [
        _row("2_0", True, None, min_margin=0.5),
        _row("1_1", False, 1, has_edits=True, min_margin=0.05, unmatched=1),
        _row("1_0", False, 2),
    ]
    failures = filter_rows(rows, RowFilter(outcome="failure"))
    assert [r.instr_id for r in failures] == ["1_1", "1_0"]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(text="CLIMB"))] == ["1_0"]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(text="2_"))] == ["2_0"]  # the search also reads instr_ids
    assert [r.instr_id for r in filter_rows(rows, RowFilter(edited_only=True))] == ["1_1"]
    assert [r.instr_id for r in sort_rows(rows)] == ["1_0", "1_1", "2_0"]
    by_wrong = sort_rows(rows, "first_wrong_step", descending=True)
    assert [r.instr_id for r in by_wrong] == ["1_0", "1_1", "2_0"]  # None last
    assert [r.instr_id for r in sort_rows(rows, "min_margin")] == ["1_1", "2_0", "1_0"]  # least certain first; no scores last
    assert [r.instr_id for r in sort_rows(rows, "unmatched", descending=True)][0] == "1_1"
    summary = slice_metrics(failures)
    assert summary["count"] == 2 and summary["sr"] == 0.0
    assert slice_metrics([]) == {"count": 0}
    assert slice_sr_interval(failures) is None  # both instructions of path 1: one cluster, no interval
    low, high = slice_sr_interval(rows)  # paths 1 and 2 resampled whole
    assert 0.0 <= low <= slice_metrics(rows)["sr"] <= high <= 1.0 and low < high
    assert RowFilter.from_dict(RowFilter(outcome="failure", text="x").as_dict()) == RowFilter("failure", "x")


def test_scan_filter_and_slice_spl_and_ne():
    rows = [_row("2_0", True, None, scan="house_b", ne=1.0, spl=0.5), _row("1_1", True, None, ne=4.0, spl=0.75),
            _row("1_0", False, 1, ne=7.0)]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(scan="house_b"))] == ["2_0"]
    assert [r.instr_id for r in filter_rows(rows, RowFilter(scan="synth01"))] == ["1_1", "1_0"]
    assert filter_rows(rows, RowFilter(scan="nowhere")) == []
    assert slice_metrics(rows[:2]) == {"count": 2, "sr": 1.0, "spl": pytest.approx(0.625), "ne": pytest.approx(2.5)}
    assert slice_metrics(rows) == {"count": 3, "sr": pytest.approx(2 / 3), "spl": pytest.approx(1.25 / 3), "ne": pytest.approx(4.0)}


def test_bad_filter_and_sort_values_name_the_field():
    with pytest.raises(ConfigError, match="outcome"):
        RowFilter(outcome="maybe")
    with pytest.raises(ConfigError, match="sort"):
        sort_rows([], "colour")
    with pytest.raises(ConfigError, match="slice"):
        RowFilter.from_dict({"outcome": "all", "bogus": 1})


def test_the_search_finds_a_bidi_control_typed_raw_or_as_the_mark_the_studio_shows():
    """An instruction holding U+202E shows as ``⟨U+202E⟩`` in the Browse table: text copied from
    there found nothing, the search read the raw character only; typed raw it still matches."""
    row = dataclasses.replace(_row("1_0", False, 2), instruction="Walk \u202eyaw siht\u202c past the sofa.")
    others = [_row("2_0", True, None), _row("1_1", False, 1)]
    for typed in ("\u202eyaw siht", "⟨U+202E⟩yaw siht⟨U+202C⟩ past", "⟨u+202e⟩YAW", "walk \u202e"):
        assert [r.instr_id for r in filter_rows(others + [row], RowFilter(text=typed))] == ["1_0"], typed


def test_the_search_also_reads_the_captions_the_stored_decisions_offered():
    """A word only an offered caption holds finds its episode, and `caption_hit` names that
    caption; a bidirectional control in a caption is found typed raw or as the mark; a word in no
    caption and no instruction finds nothing."""
    from core.eval.browse import OfferedCaptions

    shown = OfferedCaptions(("a hallway with a rug", "a spiral Staircase by the \u202eroolf\u202c window"))
    row = dataclasses.replace(_row("2_0", True, None), offered=shown)
    others = [_row("1_1", False, 1), _row("1_0", False, 2)]
    rows = others + [row]
    for typed in ("staircase", "STAIRCASE by", "\u202eroolf", "⟨U+202E⟩roolf⟨U+202C⟩ window", "⟨u+202e⟩ROOLF"):
        assert [r.instr_id for r in filter_rows(rows, RowFilter(text=typed))] == ["2_0"], typed
        assert RowFilter(text=typed).caption_hit(row) == shown.shown[1], typed
    assert filter_rows(rows, RowFilter(text="trampoline")) == []
    assert RowFilter(text="go east").caption_hit(row) is None  # the instruction holds it: no caption to name
    assert RowFilter(text="").caption_hit(row) is None and RowFilter(text="rug").caption_hit(others[0]) is None


def test_a_long_caption_s_excerpt_shows_the_match_wherever_it_lies():
    """Found reading the Browse hint: a caption longer than the hint showed its first 60
    characters, so a match near its end was cut off and the row seemed to match nothing."""
    caption = ("a long hallway with wooden floors and white walls that leads on to a spiral staircase "
               "with a brass railing beside a tall \u202eroolf\u202c window")
    for typed in ("staircase", "brass railing", "⟨U+202E⟩roolf", "A LONG hallway", "window"):
        excerpt = RowFilter(text=typed).excerpt(caption, 60)
        assert len(excerpt) <= 60 and typed.lower() in excerpt.lower(), (typed, excerpt)
    middle = RowFilter(text="staircase").excerpt(caption, 60)
    assert middle.startswith("…") and middle.endswith("…")
    assert RowFilter(text="a long").excerpt(caption, 60).startswith("a long hallway")
    assert RowFilter(text="window").excerpt(caption, 60).endswith("⟨U+202C⟩ window")
    assert RowFilter(text="rug").excerpt("a hallway with a rug", 60) == "a hallway with a rug"


def test_the_search_reads_any_run_of_whitespace_as_one_space():
    """An instruction may break its line ("turn left\\r\\nand go"): the words pasted with a space
    found nothing. Any run of whitespace, in the text searched or typed, is one space; an
    offered caption's excerpt still shows where the match lies."""
    from core.eval.browse import OfferedCaptions

    row = dataclasses.replace(_row("1_0", False, 2), instruction="Turn left\r\nand go  up the\tstairs.\n")
    others = [_row("2_0", True, None), _row("1_1", False, 1)]
    for typed in ("turn left and go", "left\nand", "LEFT   AND GO  UP", "up the stairs", " the\r\nstairs. "):
        assert [r.instr_id for r in filter_rows(others + [row], RowFilter(text=typed))] == ["1_0"], typed
    assert filter_rows(others + [row], RowFilter(text="leftand")) == []
    caption = "a long hallway with wooden floors and white walls that leads on to a spiral  staircase with a brass railing"
    shown = dataclasses.replace(_row("2_0", True, None), offered=OfferedCaptions((caption,)))
    hit = RowFilter(text="spiral staircase")
    assert filter_rows([shown], hit) == [shown] and hit.caption_hit(shown) == caption
    assert "spiral  staircase" in hit.excerpt(caption, 40)


def test_a_slice_s_sr_interval_does_not_depend_on_the_table_s_sort_and_equals_score_s():
    """The bootstrap draws paths by position, so the interval of one slice followed the order the
    rows came in: sorted by NE, a 24-episode slice of real val_seen read 0.0–25.0 and sorted by
    instr_id 4.2–25.0. The slice is resampled in instr_id order, as `eval` and `score` do
    (`app.output.metric_intervals`), so a whole run's interval in Browse is theirs."""
    from core.eval.significance import mean_interval, path_of

    outcomes = [True, False, False, True, False, False, False, True, False, False, False, False,
                False, True, True, False, False, False, False, False, True, False, False, False]
    rows = [EpisodeRow(f"{p}_{k}", "val_seen", "synth01", outcomes[3 * i + k], float(i + k), 0.0, None, 2, "Go.")
            for i, p in enumerate((3, 12, 7, 100, 1, 45, 9, 21)) for k in range(3)]
    ids = sorted(r.instr_id for r in rows)
    by_id = {r.instr_id: r for r in rows}
    scored = mean_interval([float(by_id[i].success) for i in ids], [path_of(i) for i in ids])
    shown = {slice_sr_interval(sort_rows(rows, column, descending))
             for column in ("instr_id", "ne", "success", "scan") for descending in (False, True)}
    assert shown == {scored}


def test_a_slice_s_sr_interval_keeps_its_figures_and_equal_inputs_give_equal_intervals():
    """The figures `slice_sr_interval` gave before the studio kept intervals by their inputs
    (`sr_interval_inputs`, `sr_interval_of`; 18 Dec): same seed, same resamples, same numbers;
    a slice sorted otherwise has the same inputs, one with another outcome does not."""
    import random

    from core.eval.browse import sr_interval_inputs, sr_interval_of

    rng = random.Random(5)
    rows = [EpisodeRow(f"{p}_{k}", "val_seen", f"scan{p % 7}", rng.random() < 0.3 + 0.4 * (p % 2), 1.0, 0.0, None, 2, "Go.")
            for p in range(1, 121) for k in range(3)]
    failures = filter_rows(rows, RowFilter(outcome="failure"))
    assert slice_sr_interval(rows) == (0.42777777777777776, 0.5444444444444444)
    assert slice_sr_interval(filter_rows(rows, RowFilter(scan="scan3"))) == (0.39215686274509803, 0.6666666666666666)
    assert slice_sr_interval(failures, True) == (0.0, 0.0)
    assert slice_sr_interval(failures, False) == (0.0, 0.03731563690873607)
    assert sr_interval_inputs(sort_rows(rows, "success", True)) == sr_interval_inputs(rows)
    assert sr_interval_of(sr_interval_inputs(sort_rows(rows, "ne"))) == slice_sr_interval(rows)
    flipped = [rows[0].__class__(**{**rows[0].as_dict(), "success": not rows[0].success,
                                    "offered": rows[0].offered})] + rows[1:]
    assert sr_interval_inputs(flipped) != sr_interval_inputs(rows)
    assert sr_interval_inputs(failures, True) != sr_interval_inputs(failures, False)
