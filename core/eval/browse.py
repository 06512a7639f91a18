"""Episode browsing: one row per evaluated instruction, filters, sorting and slice metrics.

An `EpisodeRow` holds what the studio's Browse table shows of one stored episode (its metrics
as the run stored them; the smallest decision margin and the unmatched greedy answers from its
stored decisions, `storage.browse.decision_stats`; the captions they offered,
`storage.browse.offered_captions`); filtering, sorting and slice metrics are defined here once,
so the studio and any script agree. Torch-free and storage-free.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Iterable, Mapping, Sequence

from core.errors import ConfigError
from core.textfiles import reveal_controls
from core.world.episodes import split_instr_id

OUTCOMES = ("all", "success", "failure")
SORT_COLUMNS = ("instr_id", "success", "ne", "spl", "first_wrong_step", "steps", "scan", "min_margin", "unmatched", "has_edits")


def searchable(text: str) -> str:
    """``text`` as the browse search compares it: lower case, each bidirectional control as the
    ``⟨U+202E⟩`` mark the studio displays (`core.textfiles.reveal_controls`), so text copied from
    the screen finds what the data holds raw, and the raw character finds it too; every run of
    whitespace one space, none at either end, so "turn left and go" finds an instruction that
    breaks its line there ("turn left\\r\\nand go") or holds two spaces."""
    return " ".join(reveal_controls(text).lower().split())


def _match_span(shown: str, needle: str) -> tuple[int, int]:
    """(start, length) of the first place displayed text ``shown`` holds the `searchable`
    ``needle`` (its spaces matching any run of whitespace, letters in any case); (0, 0) if none."""
    pattern = r"\s+".join(re.escape(word) for word in needle.split(" "))
    found = re.search(pattern, shown, re.IGNORECASE) if needle else None
    return (found.start(), found.end() - found.start()) if found else (0, 0)


@dataclass(frozen=True)
class OfferedCaptions:
    """The distinct captions an episode's stored decisions offered (their candidates' captions, as
    the run read them: a run under other captions, e.g. ``eval --true-captions``, stored those), in
    the order first offered, with their `searchable` forms computed once, when this is made: the
    search compares each keystroke's text with these, never normalising a caption again."""

    shown: tuple[str, ...] = ()
    searched: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "searched", tuple(searchable(text) for text in self.shown))

    def find(self, needle: str) -> str | None:
        """The first caption holding ``needle`` (already `searchable`), or None."""
        return next((self.shown[i] for i, text in enumerate(self.searched) if needle in text), None)


NO_CAPTIONS = OfferedCaptions()  # an episode without stored decisions


@dataclass(frozen=True)
class EpisodeRow:
    """One instruction of a run, as the browse table shows it."""

    instr_id: str
    split: str
    scan: str
    success: bool
    ne: float
    spl: float
    first_wrong_step: int | None
    steps: int
    instruction: str
    has_edits: bool = False  # caption edits made on this episode's decisions are in effect
    edits_undone: bool = False  # edits were made here, and every one is undone now
    min_margin: float | None = None  # smallest probability margin of the choice over the runner-up (None: no scores)
    unmatched: int = 0  # greedy answers that matched no offered caption (executed as stops)
    corrected_view: bool = False  # it offers a view corrected elsewhere (the correction is in effect)
    offered: OfferedCaptions = NO_CAPTIONS  # the captions its stored decisions offered (the text search reads them)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class RowFilter:
    """Which rows to show: outcome, a case-insensitive text search, a scan, edits only.

    The search finds the text in an episode's instruction, its instr_id, or a caption its stored
    decisions offered (`EpisodeRow.offered`; `caption_hit` names the caption when only a caption
    matched). It compares text as the studio shows it (`searchable`): a bidirectional control
    matches whether it is typed raw or as the ``⟨U+202E⟩`` mark a table cell displays for it.

    A `RowFilter` with a name is a saved slice; it round-trips through ``as_dict``/``from_dict``.
    """

    outcome: str = "all"
    text: str = ""
    scan: str = ""
    edited_only: bool = False

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ConfigError("outcome", self.outcome, f"one of {', '.join(OUTCOMES)}")
        for name in ("text", "scan"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(name, getattr(self, name), "text")
        if not isinstance(self.edited_only, bool):
            raise ConfigError("edited_only", self.edited_only, "true or false")

    @property
    def chooses_outcome(self) -> bool:
        """Whether the filter keeps only successes or only failures (its slice's SR is then fixed
        by the choice: `slice_sr_interval`'s ``chosen_by_outcome``)."""
        return self.outcome != "all"

    def matches(self, row: EpisodeRow) -> bool:
        if self.outcome == "success" and not row.success:
            return False
        if self.outcome == "failure" and row.success:
            return False
        needle = self._needle()
        if needle and not self._in_text(row, needle) and row.offered.find(needle) is None:
            return False
        if self.scan and row.scan != self.scan:
            return False
        return not self.edited_only or row.has_edits or row.corrected_view

    def caption_hit(self, row: EpisodeRow) -> str | None:
        """The offered caption the search text was found in when the row's instruction and
        instr_id do not hold it (what the table names as why the row matched); None otherwise."""
        needle = self._needle()
        return None if not needle or self._in_text(row, needle) else row.offered.find(needle)

    def _needle(self) -> str:
        return searchable(self.text.strip()) if self.text else ""

    def excerpt(self, caption: str, width: int) -> str:
        """``caption`` as displayed (`reveal_controls`) cut to at most ``width`` characters around
        the first place it holds the search text, ``…`` where it was cut: a match past the start
        of a long caption is shown, not cut off."""
        shown, needle = reveal_controls(caption), self._needle()
        if len(shown) <= width:
            return shown
        at, length = _match_span(shown, needle)
        room = width - 2  # an ellipsis at each end at most
        start = max(0, min(at - max(room - length, 0) // 2, len(shown) - room))
        end = min(len(shown), start + room)
        return ("…" if start else "") + shown[start:end].strip() + ("…" if end < len(shown) else "")

    @staticmethod
    def _in_text(row: EpisodeRow, needle: str) -> bool:
        return needle in searchable(row.instruction) or needle in searchable(row.instr_id)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RowFilter":
        """The filter ``as_dict`` wrote; a `ConfigError` for anything else (a saved slice comes
        back from the browser, so it is untrusted: unknown keys, wrong types)."""
        if not isinstance(data, Mapping):
            raise ConfigError("slice", data, "a mapping of filter settings")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError("slice", sorted(unknown), f"only the keys {sorted(known)}")
        return cls(**dict(data))


def saved_slice(entry: Any) -> tuple[str, RowFilter]:
    """(name, filter) of a saved slice, ``{"name": text, "filter": RowFilter.as_dict()}``; a
    `ConfigError` for anything else (saved slices come back from the browser: untrusted)."""
    if not isinstance(entry, Mapping) or not isinstance(entry.get("name"), str) or not entry["name"].strip():
        raise ConfigError("saved slice", type(entry).__name__, 'an object {"name": text, "filter": {...}} with a name')
    if "filter" not in entry:
        raise ConfigError("saved slice", entry["name"][:40], "a filter")
    return entry["name"], RowFilter.from_dict(entry["filter"])


def filter_rows(rows: Iterable[EpisodeRow], row_filter: RowFilter) -> list[EpisodeRow]:
    """The rows that match a filter, in input order."""
    return [row for row in rows if row_filter.matches(row)]


def sort_rows(rows: Iterable[EpisodeRow], column: str = "instr_id", descending: bool = False) -> list[EpisodeRow]:
    """Rows sorted by a column; rows whose value is None go last either way."""
    if column not in SORT_COLUMNS:
        raise ConfigError("sort", column, f"one of {', '.join(SORT_COLUMNS)}")
    items = list(rows)
    present = [r for r in items if getattr(r, column) is not None]
    missing = [r for r in items if getattr(r, column) is None]
    key = _instr_key if column == "instr_id" else (lambda r: getattr(r, column))
    return sorted(present, key=key, reverse=descending) + missing


def _instr_key(row: EpisodeRow) -> tuple[float, int, str]:
    parts = split_instr_id(row.instr_id)
    return (parts[0], parts[1], "") if parts else (math.inf, 0, row.instr_id)


def slice_metrics(rows: Sequence[EpisodeRow]) -> dict[str, float]:
    """Count, SR, SPL and mean NE of a set of rows (count 0 and no means when empty)."""
    summary: dict[str, float] = {"count": len(rows)}
    if rows:
        summary["sr"] = sum(r.success for r in rows) / len(rows)
        summary["spl"] = sum(r.spl for r in rows) / len(rows)
        summary["ne"] = sum(r.ne for r in rows) / len(rows)
    return summary


def slice_sr_interval(rows: Sequence[EpisodeRow], chosen_by_outcome: bool = False) -> tuple[float, float] | None:
    """The 95 % interval of a slice's SR, resampled by path (`core.eval.significance.mean_interval`):
    how far the same agent's SR on such a slice could lie on another draw of paths. None when
    the slice spans fewer than two paths. The rows are resampled in instr_id order whatever order
    they come in (the table's sort), as `eval` and `score` resample theirs, so a slice shows one
    interval however it is sorted, and a whole run the one `score` prints. An SR of 0 or 1 on
    every path gets the exact interval over paths, unless the slice was ``chosen_by_outcome``
    (only failures, only successes), whose SR the choice fixes: then 0–0 (or 1–1)."""
    return sr_interval_of(sr_interval_inputs(rows, chosen_by_outcome))


#: what `slice_sr_interval` depends on: ((instr_id, success) in instr_id order, chosen_by_outcome)
IntervalInputs = tuple[tuple[tuple[str, bool], ...], bool]


def sr_interval_inputs(rows: Sequence[EpisodeRow], chosen_by_outcome: bool = False) -> IntervalInputs:
    """Everything `slice_sr_interval` of ``rows`` depends on, hashable: two slices with equal
    inputs have the same interval (the studio keeps intervals by them: `sr_interval_of`)."""
    ordered = sorted(rows, key=lambda r: r.instr_id)
    return tuple((r.instr_id, r.success) for r in ordered), chosen_by_outcome


def sr_interval_of(inputs: IntervalInputs) -> tuple[float, float] | None:
    """`slice_sr_interval` of the rows ``inputs`` (`sr_interval_inputs`) were taken from."""
    from core.eval.significance import mean_interval, path_of

    outcomes, chosen_by_outcome = inputs
    return mean_interval([float(success) for _, success in outcomes], [path_of(instr_id) for instr_id, _ in outcomes],
                         rate=not chosen_by_outcome)
