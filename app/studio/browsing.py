"""The studio's Browse callbacks: a run's episodes as rows (kept while what they are read from is
unchanged), filtered, sorted and summed up, and the saved slices' metrics.

`BrowseCallbacks` is a part of `app.studio.callbacks.Studio`, which calls `_init_browse` from its
constructor; it reads the studio's ``config``, ``dataset``, ``db`` and ``_run``. Its caches live
on the instance (no module-level state).
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

from app.studio.run_labels import run_label
from app.studio.tables import browse_table
from app.studio.views import describe_filter, interval_text, metrics_table_of_slice, shown_cells
from core.errors import ConfigError
from core.eval.browse import (
    NO_CAPTIONS, EpisodeRow, RowFilter, filter_rows, saved_slice, slice_metrics, sort_rows, sr_interval_inputs,
    sr_interval_of,
)
from storage.browse import DecisionStats, decision_stats, edit_marks, offered_captions, rows_key, run_episodes, view_offerings
from storage.chains import ChainLog, EditCount
from storage.provenance import fingerprints
from storage.runs import list_runs

NO_DECISIONS = DecisionStats(None, 0)  # an episode without stored decisions


class BrowseCallbacks:
    """The Browse tab's callbacks of a `Studio` (see the module docstring)."""

    def _init_browse(self) -> None:
        """The caches of the rows and of what they are built from, on this instance."""
        self._offered = functools.lru_cache(maxsize=16)(self._offered_of_run)
        self._rows = functools.lru_cache(maxsize=8)(self._rows_of_run)
        self._offerings = functools.lru_cache(maxsize=8)(self._offerings_of_run)
        #: slices' SR intervals (a bootstrap: ~20 ms at 1,021 episodes) by what each depends on (sorts, re-renders reuse them)
        self._sr_interval = functools.lru_cache(maxsize=64)(sr_interval_of)
        self._chains = ChainLog()  # the edit log's fold, brought up to date by each rebuild of the rows
        self._edit_count = EditCount()  # the edit log's count and newest id, for the rows key of every Browse call

    def runs(self) -> list[tuple[str, int]]:
        """Dropdown choices (label, run id) of the runs made on the studio's dataset, newest
        first (a database may also hold runs of other datasets: `_run` says where they belong)."""
        own = fingerprints(self.dataset)[0]
        return [(run_label(r), r.id) for r in list_runs(self.db) if r.dataset_fingerprint == own]

    def default_run(self, runs: Sequence[tuple[str, int]] | None = None) -> int | None:
        """The run a fresh page shows: the one the studio was launched on (if the database still
        has it), else the newest of the dataset's runs (``runs``, as `runs` gives them), else None."""
        ids = [run_id for _, run_id in (self.runs() if runs is None else runs)]
        launched = self.config.launch_run
        return launched if launched in ids else (ids[0] if ids else None)

    def episode_rows(self, run_id: int | None) -> list[EpisodeRow]:
        """Every episode of a run as a browse row (instruction text, "has edits", and the smallest
        decision margin, unmatched greedy answers and offered captions of its stored decisions
        added; the captions are read and normalised once per run, `_offered_of_run`)."""
        if run_id is None:
            return []
        split = self._run(run_id).split
        return list(self._rows(int(run_id), split, rows_key(self.db, int(run_id), self._edit_count)))

    def _rows_of_run(self, run_id: int, split: str, key: tuple[int, ...]) -> tuple[EpisodeRow, ...]:
        """`episode_rows` built afresh; cached by (run, split, `storage.browse.rows_key`): what they
        are read from only grows, so while the key is unchanged (a sort, a filter, a keystroke)
        they are what they were; any edit, undo or import changes the key. The edit marks fold
        only the events logged since the last rebuild (`storage.chains.ChainLog`), not the whole
        log again (≈1.3 s on 100,000 edits), and find the episodes offering a corrected view in
        the run's `view_offerings`, read once per run (its decisions never change)."""
        decided_key = key[-2:]  # `storage.browse.rows_key` ends with the run's `decisions_key`
        marks = edit_marks(self.db, run_id, self._chains, self._offerings(int(run_id), decided_key))
        stats = decision_stats(self.db, run_id)
        offered = self._offered(int(run_id), decided_key)
        rows = []
        for summary in run_episodes(self.db, run_id):
            episode, index = self.dataset.episode(split, summary.instr_id)
            decided = stats.get(summary.instr_id, NO_DECISIONS)
            rows.append(EpisodeRow(summary.instr_id, split, summary.scan, summary.success, summary.ne, summary.spl,
                                   summary.first_wrong_step, summary.n_steps, episode.instructions[index],
                                   summary.instr_id in marks.edited, min_margin=decided.min_margin, unmatched=decided.unmatched,
                                   corrected_view=summary.instr_id in marks.corrected, edits_undone=summary.instr_id in marks.undone,
                                   offered=offered.get(summary.instr_id, NO_CAPTIONS)))
        return tuple(rows)

    def _offered_of_run(self, run_id: int, key: tuple[int, int]) -> dict:
        """`storage.browse.offered_captions` of a run; cached by (run, `decisions_key`): a stored
        decision's candidates never change, so a search reads and normalises them once per run,
        not per keystroke (≈0.2 s on a 1,000-episode run), and again only when decisions are added."""
        return offered_captions(self.db, run_id)

    def _offerings_of_run(self, run_id: int, key: tuple[int, int]) -> dict:
        """`storage.browse.view_offerings` of a run; cached by (run, `decisions_key`), as `_offered_of_run`."""
        return view_offerings(self.db, run_id)

    def browse(self, run_id: int | None, outcome: str, text: str, scan: str, edited_only: bool,
               sort: str, descending: bool, rows: Sequence[EpisodeRow] | None = None) -> tuple[list[list[Any]], str, list[str]]:
        """(table rows, metrics of the filtered slice as HTML, scans of the run); ``rows``: the
        run's `episode_rows` when the caller has them already."""
        rows = self.episode_rows(run_id) if rows is None else rows
        row_filter = RowFilter(outcome or "all", text or "", scan or "", bool(edited_only))
        shown = sort_rows(filter_rows(rows, row_filter), sort or "instr_id", bool(descending))
        scans = sorted({r.scan for r in rows})
        summary = metrics_table_of_slice(slice_metrics(shown), len(rows),
                                         self._sr_interval(sr_interval_inputs(shown, row_filter.chooses_outcome)))
        return browse_table(shown, row_filter), summary, scans

    def slice_table(self, run_id: int | None, slices: Sequence[dict[str, Any]],
                    rows: Sequence[EpisodeRow] | None = None) -> list[list[Any]]:
        """One row per saved slice with its metrics on the given run (columns: `app.studio.layout.SLICE_COLUMNS`;
        the SR interval is "" for a slice of fewer than two paths); ``rows`` as for `browse`."""
        rows = self.episode_rows(run_id) if rows is None else rows
        table = []
        for number, saved in enumerate(slices, 1):
            try:
                name, row_filter = saved_slice(saved)
            except ConfigError as error:  # the browser's copy was altered: say so, keep the other slices
                table.append([f"saved slice {number}: unreadable", str(error), "", "", "", "", ""])
                continue
            chosen = filter_rows(rows, row_filter)
            m = slice_metrics(chosen)
            table.append([name, describe_filter(row_filter.as_dict()), int(m["count"]),
                          round(100 * m.get("sr", 0.0), 1),
                          interval_text(self._sr_interval(sr_interval_inputs(chosen, row_filter.chooses_outcome))),
                          round(100 * m.get("spl", 0.0), 1), round(m.get("ne", 0.0), 2)])
        return shown_cells(table)
