"""The studio's tables as plain cell values (Gradio escapes cell text; `shown_cells` makes
bidirectional controls visible): the Browse episode table and the edit-history table, with their
column names and widths (`app.studio.layout` builds the Dataframes from them)."""

from __future__ import annotations

from typing import Any, Sequence

from app.studio.views import shown_cells
from core.eval.browse import EpisodeRow, RowFilter
from storage.edits import EditEvent

BROWSE_COLUMNS = ("instr_id", "outcome", "NE m", "SPL", "1st wrong", "steps", "min margin", "unmatched", "scan", "split",
                  "edits", "instruction")
BROWSE_WIDTHS = ("90px", "85px", "70px", "60px", "85px", "65px", "95px", "90px", "130px", "95px", "60px", "800px")
#: the sort menu's choices, (the Browse column's name, its `core.eval.browse.SORT_COLUMNS` key), in that order
SORT_CHOICES = (("instr_id", "instr_id"), ("outcome", "success"), ("NE m", "ne"), ("SPL", "spl"), ("1st wrong", "first_wrong_step"),
                ("steps", "steps"), ("scan", "scan"), ("min margin", "min_margin"), ("unmatched", "unmatched"),
                ("edits", "has_edits"))
HISTORY_COLUMNS = ("edit", "time (UTC)", "action", "scope", "view", "old caption", "new caption", "author", "made at")
HISTORY_WIDTHS = ("55px", "150px", "65px", "85px", "200px", "300px", "300px", "90px", "110px")


def browse_table(rows: Sequence[EpisodeRow], row_filter: RowFilter | None = None) -> list[list[Any]]:
    """Rows of the browse table (plain values; Gradio escapes cell text). A row the filter's text
    search found in an offered caption only says so in its instruction cell (`instruction_cell`)."""
    return shown_cells([[r.instr_id, "success" if r.success else "failure", round(r.ne, 2), round(r.spl, 3),
                         r.first_wrong_step if r.first_wrong_step is not None else "", r.steps,
                         round(r.min_margin, 3) if r.min_margin is not None else "", r.unmatched, r.scan, r.split,
                         edits_cell(r), instruction_cell(r, row_filter)] for r in rows])


CAPTION_HINT = 60  # characters of the matching caption the instruction cell shows


def instruction_cell(row: EpisodeRow, row_filter: RowFilter | None = None) -> str:
    """The instruction, led by ``caption: "…" — `` naming the offered caption the search text was
    found in when only a caption held it (at most `CAPTION_HINT` characters of it, around the
    match: `RowFilter.excerpt`)."""
    hit = row_filter.caption_hit(row) if row_filter is not None else None
    if hit is None:
        return row.instruction
    return f'caption: "{row_filter.excerpt(hit, CAPTION_HINT)}" — {row.instruction}'


def edits_cell(row: EpisodeRow) -> str:
    """The browse table's "edits" cell: ``yes`` (edited here, in effect), ``view`` (a view
    corrected elsewhere), ``undone`` (edited here, every edit undone since), or ""."""
    return "yes" if row.has_edits else "view" if row.corrected_view else "undone" if row.edits_undone else ""


def history_table(events: Sequence[EditEvent], made_at: Sequence[str] | None = None) -> list[list[Any]]:
    """Rows of the edit-history table; ``made_at``: where each event was made (`EpisodeEdit.made_at`)."""
    places = made_at if made_at is not None else [""] * len(events)
    return shown_cells([[e.id, e.created_at.strftime("%Y-%m-%d %H:%M:%S"), e.action, e.scope, f"{e.viewpoint} view {e.view}",
                         e.old_text, e.new_text, e.author, place] for e, place in zip(events, places)])
