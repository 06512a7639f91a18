"""Plotly figures and HTML views: colours of choice/teacher, escaped labels, floors menu."""

from __future__ import annotations

from app.studio.figures import comparison_figure, map_figure, option_labels, probability_figure
from app.studio.views import CandidateCard, candidate_cards, flip_badge, greedy_line
from core.world.topdown import topdown_map
from tests.studio.conftest import HOSTILE


def test_probability_bars_colour_choice_and_teacher_and_escape_labels():
    fig = probability_figure([HOSTILE, "a hallway"], [0.2, 0.5, 0.3], chosen=1, teacher=None)
    bar = fig.data[0]
    assert list(bar.y) == ["#0 &lt;img src=x onerror=alert(1)&gt;", "#1 a hallway", "Stop"]
    assert list(bar.marker.color) == ["#9aa5b1", "#d62728", "#2ca02c"]  # other, model's choice, teacher's Stop
    assert option_labels(["x" * 100])[0].endswith("…")


def test_comparison_has_before_and_after_traces():
    fig = comparison_figure(["a", "b"], [0.1, 0.6, 0.3], [0.7, 0.1, 0.2])
    assert [t.name for t in fig.data] == ["before", "after"]
    assert list(fig.data[1].x) == [0.7, 0.1, 0.2] and fig.layout.barmode == "group"
    marked = comparison_figure(["a", "b"], [0.1, 0.6, 0.3], [0.7, 0.1, 0.2], edited=[1])
    assert list(marked.data[0].y) == ["#0 a", "#1 b (edited)", "Stop"]
    recorded = probability_figure(["a", "b"], [0.1, 0.6, 0.3], chosen=0, teacher=1, edited={0})
    assert list(recorded.data[0].y) == ["#0 a (as recorded; edited since)", "#1 b", "Stop"]


def test_map_has_one_group_per_floor_a_floor_menu_and_the_paths(synthetic_world):
    world_map = topdown_map(synthetic_world.dataset().graph(synthetic_world.SCAN))
    fig = map_figure(world_map, {"reference": ["e", "a", "c", "d"], "predicted": ["e", "a"]}, "e", "d", "a")
    names = [t.name for t in fig.data]
    assert names.count("reference") == 1 and "predicted" in names and {"start", "goal", "current"} <= set(names)
    assert sum(1 for n in names if n and n.startswith("floor ")) == 2
    menu = fig.layout.updatemenus[0]
    assert [b.label for b in menu.buttons][0] == "all floors" and len(menu.buttons) == 3
    upstairs = menu.buttons[2].args[0]["visible"]
    floor_traces = [i for i, t in enumerate(fig.data) if t.legendgroup in ("floor0", "floor1")]
    assert [upstairs[i] for i in floor_traces] == [fig.data[i].legendgroup == "floor1" for i in floor_traces]
    current = fig.data[names.index("current")]
    assert (current.x[0], current.y[0]) == (0.0, 0.0)  # viewpoint a


def test_cards_badge_and_greedy_line_escape_everything():
    html = candidate_cards([CandidateCard(0, "To your back is, ", HOSTILE, original_caption=HOSTILE + "!", chosen=True,
                                          shares_view=True, identical_caption=True, probability=0.5, occlusion_delta=-1.25,
                                          details=f"table - {HOSTILE}\nlamp - a lamp")],
                           stop_chosen=False, stop_teacher=True)
    assert HOSTILE not in html and html.count("&lt;img src=x onerror=alert(1)&gt;") == 3  # caption, old caption, details
    assert "details the model read (2)" in html
    for tag in ("model", "teacher", "shared view", "identical caption", "edited", "p=0.500", "Δlog p -1.25"):
        assert tag in html
    assert "FLIPPED" in flip_badge(True, HOSTILE, "Stop") and HOSTILE not in flip_badge(True, HOSTILE, "Stop")
    assert "(empty)" in greedy_line("\n", "unmatched", None) and HOSTILE not in greedy_line(HOSTILE, "unmatched", False)
    assert "prompt-cut" not in greedy_line("a kitchen", "move", True)
    assert "UNMATCHED (executed as Stop)" in greedy_line("a kitchen", "unmatched", False, mode="greedy")
    scored = greedy_line("a kitchen", "unmatched", False, mode="score")  # the agent moved by its scores
    assert "executed as Stop" not in scored and "not used: this run decides by the scored reading" in scored
    assert "its 42 oldest history tokens were dropped" in greedy_line("a kitchen", "move", True, truncated_tokens=42)


def test_bidirectional_controls_in_untrusted_text_are_shown_not_obeyed():
    """A right-to-left override in a caption or instruction would reverse the studio's own words
    after it (CVE-2021-42574): every view shows it as ⟨U+202E⟩; right-to-left letters stay."""
    from app.studio.errors import toast_text
    from app.studio.views import esc

    spoof = "\u202ea kitchen"
    assert esc(spoof + " (from the edit log)") == "⟨U+202E⟩a kitchen (from the edit log)"
    assert esc("מטבח \u2067x\u2069") == "מטבח ⟨U+2067⟩x⟨U+2069⟩"
    html = candidate_cards([CandidateCard(0, "ahead, ", spoof, chosen=True, probability=0.5)], stop_chosen=False,
                           stop_teacher=False)
    assert "\u202e" not in html and "⟨U+202E⟩a kitchen" in html
    assert "\u202e" not in toast_text(f"caption {spoof!r}: refused")
    assert list(probability_figure([spoof], [0.5, 0.5], chosen=0, teacher=None).data[0].y)[0] == "#0 ⟨U+202E⟩a kitchen"
    from app.studio.tables import browse_table, history_table
    from app.studio.episode import candidate_label
    from core.eval.browse import EpisodeRow
    from storage.edits import EditEvent

    row = EpisodeRow("1_0", "val_seen", "s", False, 4.0, 0.0, 1, 2, spoof, False)
    assert browse_table([row])[0][-1] == "⟨U+202E⟩a kitchen"  # table cells: Gradio escapes markup, not controls
    assert candidate_label(0, "ahead, ", spoof) == "#0 · ahead · ⟨U+202E⟩a kitchen"
    fields = {f: None for f in EditEvent.__dataclass_fields__}
    from datetime import datetime, timezone

    event = EditEvent(**{**fields, "id": 1, "created_at": datetime.now(timezone.utc), "action": "edit", "scope": "probe",
                         "viewpoint": "a", "view": 0, "old_text": spoof, "new_text": "a hall", "author": "ann"})
    assert history_table([event])[0][5] == "⟨U+202E⟩a kitchen"


def test_plot_labels_keep_quotes_readable():
    """Plotly decodes numeric entities but not &quot;: a quote goes in as &#34;, markup stays escaped."""
    fig = probability_figure(['a "quoted" <b>hall</b>'], [0.4, 0.6], chosen=None, teacher=0)
    assert list(fig.data[0].y)[0] == "#0 a &#34;quoted&#34; &lt;b&gt;hall&lt;/b&gt;"


def test_the_sort_menu_names_each_sort_key_by_its_browse_column():
    """The menu offered the keys (``min_margin``, ``first_wrong_step``) where the table says "min
    margin" and "1st wrong": every key is offered once, labelled with a column the table shows."""
    from app.studio.tables import BROWSE_COLUMNS, SORT_CHOICES
    from core.eval.browse import SORT_COLUMNS

    labels, keys = zip(*SORT_CHOICES)
    assert sorted(keys) == sorted(SORT_COLUMNS) and set(labels) <= set(BROWSE_COLUMNS)
    assert dict(SORT_CHOICES)["min margin"] == "min_margin" and dict(SORT_CHOICES)["1st wrong"] == "first_wrong_step"


def test_every_figure_brings_its_own_light_fills_and_dark_text_so_a_dark_page_leaves_it_readable(synthetic_world):
    """Gradio's dark theme does not restyle a Plotly figure: one without its own fills would show
    on the page's dark background, its text and axes in the figure's dark font (or Plotly's)."""
    from app.studio.figures import sweep_figure
    from tests.studio.test_style_contrast import MINIMUM, contrast

    world_map = topdown_map(synthetic_world.dataset().graph(synthetic_world.SCAN))
    figures = {"probability": probability_figure(["a"], [0.4, 0.6], chosen=0, teacher=1),
               "comparison": comparison_figure(["a"], [0.4, 0.6], [0.7, 0.3]),
               "map": map_figure(world_map, {"reference": ["e", "a"]}, "e", "a", "e"),
               "sweep": sweep_figure({"all": {"flip_rate": 0.5}})}
    for name, fig in figures.items():
        layout = fig.layout
        assert (layout.paper_bgcolor, layout.plot_bgcolor) == ("white", "white"), name
        assert contrast(layout.font.color, "#ffffff") >= MINIMUM, name
