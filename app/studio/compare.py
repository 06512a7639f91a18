"""The Compare tab: two stored runs of one split side by side, episodes sorted by the difference.

This is ``langnav compare`` in the studio (run A, e.g. the original model, against run B, e.g.
the model after ``langnav loop``): `storage.browse.compare_stored_runs` does the work, exactly
as the CLI calls it; this module only formats its `RunComparison`. `Compare` holds the callback
(direct-callable in tests); `build_compare_tab` lays the tab out and wires it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gradio as gr

from app.output import change_text
from app.studio.run_labels import run_label
from app.studio.errors import shown_as_gr_error, warn_or_raise
from app.studio.views import esc, note_html
from core.counterfactual.comparison import COMPARED, RunComparison
from core.errors import LangNavError, UnknownIdError
from core.eval.significance import SCOPE_NOTE
from storage.browse import compare_stored_runs
from storage.run_differences import RunDifference, differences_text, how_runs_differ
from storage.runs import RunSummary, list_runs

COMPARE_COLUMNS = ("instr_id", "A", "B", "Δ", "SR A", "SR B", "SPL A", "SPL B", "NE A (m)", "NE B (m)")
#: at most this many episodes are listed (the summary counts all of them)
SHOWN_ROWS = 500


@dataclass(frozen=True)
class CompareView:
    """What the tab shows for one comparison: the runs, their split, the comparison and how the
    runs were made differently (`storage.run_differences.how_runs_differ`)."""

    run_a: int
    run_b: int
    split: str
    comparison: RunComparison
    differences: tuple[RunDifference, ...] = ()

    def summary_html(self) -> str:
        data = self.comparison.as_dict(0)
        metric = self.comparison.metric
        c = self.comparison
        means = "".join(f"<li>{m.upper()} {esc(change_text(m, c.means_a[m], c.means_b[m], c.differences[m], '→'))}</li>"
                        for m in COMPARED)
        unshared = (f"; {data['only_a']} episode(s) only in A, {data['only_b']} only in B"
                    if data["only_a"] or data["only_b"] else "")
        made = differences_text(list(self.differences), "→")
        return (f"<p>run {self.run_a} (A) vs run {self.run_b} (B) on <code>{esc(self.split)}</code>: "
                f"{data['shared']} shared episode(s){unshared}</p>"
                + (f"<p class='compare-made'>{esc(made[0].upper() + made[1:])}</p>" if made else "") +
                f"<p>B − A per metric, with its paired 95 % confidence interval and two-sided p-value:</p>"
                f"<ul class='compare-means'>{means}</ul>"
                f"<p><b>{data['improved']}</b> improved, <b>{data['worsened']}</b> worsened by {esc(metric.upper())}</p>"
                f"<p class='compare-scope'><small>{esc(SCOPE_NOTE.capitalize())}.</small></p>")

    def table(self) -> list[list[Any]]:
        """Changed episodes first (largest |Δ metric|), at most `SHOWN_ROWS`."""
        metric = self.comparison.metric
        return [[r.instr_id, round(r.a[metric], 3), round(r.b[metric], 3), round(r.delta(metric), 3),
                 int(r.a["sr"]), int(r.b["sr"]), round(r.a["spl"], 3), round(r.b["spl"], 3),
                 round(r.a["ne"], 2), round(r.b["ne"], 2)] for r in self.comparison.rows[:SHOWN_ROWS]]


def default_pair(runs: list[RunSummary]) -> tuple[int | None, int | None]:
    """The runs the tab proposes, from ``runs`` newest first: B = the newest run, A = the newest
    earlier run of the same split and dataset (same fingerprint: the pair `compare_stored_runs`
    accepts; e.g. the run a ``langnav loop`` started from); A is None when there is none."""
    if not runs:
        return None, None
    newest = runs[0]
    for run in runs[1:]:
        if run.split == newest.split and run.dataset_fingerprint == newest.dataset_fingerprint:
            return run.id, newest.id
    return None, newest.id


class Compare:
    """The Compare tab's callback over a `Studio`'s database."""

    def __init__(self, studio: Any):
        self.db = studio.db

    def choices(self) -> tuple[list[tuple[str, int]], int | None, int | None]:
        """The run dropdowns' choices (label, id; newest first) and the proposed (A, B), from one query."""
        runs = list_runs(self.db)
        return [(run_label(r), r.id) for r in runs], *default_pair(runs)

    def compare(self, run_a: int | None, run_b: int | None, metric: str | None) -> CompareView:
        """Runs A and B compared by ``metric`` (default SR); user errors as `LangNavError`s."""
        if run_a in (None, "") or run_b in (None, ""):
            raise UnknownIdError("choose two runs to compare (A and B)")
        comparison, split = compare_stored_runs(self.db, int(run_a), int(run_b), metric or "sr")
        return CompareView(int(run_a), int(run_b), split, comparison,
                           tuple(how_runs_differ(self.db, int(run_a), int(run_b))))


def build_compare_tab(studio: Any) -> dict[str, Any]:
    """Lay out and wire the Compare tab; returns its components plus ``refresh_on(demo)`` (the
    run lists re-read on page load, e.g. after ``langnav loop`` stored run B)."""
    compare = Compare(studio)
    runs, run_a, run_b = compare.choices()
    c: dict[str, Any] = {}
    with gr.Row():
        c["run_a"] = gr.Dropdown(runs, value=run_a, label="run A", scale=3, elem_id="compare-a")
        c["run_b"] = gr.Dropdown(runs, value=run_b, label="run B", scale=3, elem_id="compare-b")
        c["metric"] = gr.Dropdown(list(COMPARED), value="sr", label="sort by the difference of", scale=1,
                                  elem_id="compare-metric")
    c["start"] = gr.Button("compare", variant="primary", elem_id="run-compare")
    c["summary"] = gr.HTML(elem_id="compare-summary")
    c["table"] = gr.Dataframe(headers=list(COMPARE_COLUMNS), interactive=False, wrap=True, max_height=500,
                              label=f"episodes, largest difference first (at most {SHOWN_ROWS})", elem_id="compare-rows")

    def do_compare(run_a, run_b, metric, request: gr.Request):
        try:
            view = compare.compare(run_a, run_b, metric)
        except LangNavError as exc:  # runs of two splits, a run with itself…: the old result does not stand under them
            warn_or_raise(exc, request)
            return note_html(f"no comparison: {exc}"), []
        return view.summary_html(), view.table()

    c["start"].click(do_compare, [c["run_a"], c["run_b"], c["metric"]], [c["summary"], c["table"]], api_name="compare")

    @shown_as_gr_error
    def do_refresh(run_a, run_b):
        runs_now, default_a, default_b = compare.choices()
        ids = [value for _, value in runs_now]
        keep = lambda chosen, fallback: chosen if chosen in ids else fallback  # noqa: E731
        return (gr.update(choices=runs_now, value=keep(run_a, default_a)),
                gr.update(choices=runs_now, value=keep(run_b, default_b)))

    c["refresh_on"] = lambda demo: demo.load(do_refresh, [c["run_a"], c["run_b"]], [c["run_a"], c["run_b"]],
                                             api_visibility="private")
    c["compare"] = compare
    return c
