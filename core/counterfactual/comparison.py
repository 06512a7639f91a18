"""Two runs side by side: per-episode metric differences sorted by size (Zeno's "compare").

Input per run: ``{instr_id: {metric: value}}`` (SR as 0/1). Only episodes in both runs are
compared; the others are counted. Every metric's mean difference comes with a paired confidence
interval and p-value over paths (`core.eval.significance`): is the change more than the
episodes' noise?
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from core.errors import ConfigError, LangNavError
from core.eval.significance import PairedDifference, paired_difference, path_of

COMPARED = ("sr", "spl", "ne", "ndtw")


@dataclass(frozen=True)
class EpisodeDifference:
    instr_id: str
    a: dict[str, float]
    b: dict[str, float]

    def delta(self, metric: str) -> float:
        return self.b[metric] - self.a[metric]

    def as_dict(self) -> dict[str, Any]:
        return {"instr_id": self.instr_id, "a": self.a, "b": self.b,
                "delta": {m: self.delta(m) for m in self.a if m in self.b}}


@dataclass(frozen=True)
class RunComparison:
    """Means of both runs on their shared episodes, the per-episode differences, and per metric
    the paired significance of B − A."""

    metric: str
    means_a: dict[str, float]
    means_b: dict[str, float]
    rows: tuple[EpisodeDifference, ...]  # sorted: largest |Δ metric| first, then instr_id
    only_a: int
    only_b: int
    differences: dict[str, PairedDifference]

    @property
    def changed(self) -> list[EpisodeDifference]:
        return [r for r in self.rows if r.delta(self.metric) != 0]

    def as_dict(self, limit: int | None = None) -> dict[str, Any]:
        return {"metric": self.metric, "shared": len(self.rows), "only_a": self.only_a, "only_b": self.only_b,
                "means_a": self.means_a, "means_b": self.means_b,
                "delta": {m: self.means_b[m] - self.means_a[m] for m in self.means_a},
                "significance": {m: d.as_dict() for m, d in self.differences.items()},
                "improved": sum(r.delta(self.metric) > 0 for r in self.rows) if self.metric != "ne" else
                sum(r.delta(self.metric) < 0 for r in self.rows),
                "worsened": sum(r.delta(self.metric) < 0 for r in self.rows) if self.metric != "ne" else
                sum(r.delta(self.metric) > 0 for r in self.rows),
                "rows": [r.as_dict() for r in self.rows[:limit]]}


def compare_runs(a: Mapping[str, Mapping[str, float]], b: Mapping[str, Mapping[str, float]], metric: str = "sr") -> RunComparison:
    """Compare two runs' per-episode metrics on their shared episodes, sorted by |Δ metric|."""
    if metric not in COMPARED:
        raise ConfigError("--metric", metric, f"one of {', '.join(COMPARED)}")
    shared = sorted(set(a) & set(b))
    if not shared:
        raise LangNavError("the two runs share no episode (different splits or datasets?)")
    rows = [EpisodeDifference(i, {m: float(a[i][m]) for m in COMPARED}, {m: float(b[i][m]) for m in COMPARED}) for i in shared]
    means = lambda side: {m: sum(getattr(r, side)[m] for r in rows) / len(rows) for m in COMPARED}  # noqa: E731
    paths = [path_of(r.instr_id) for r in rows]  # in instr_id order: the intervals do not depend on --metric
    differences = {m: paired_difference(m, [r.a[m] for r in rows], [r.b[m] for r in rows], paths) for m in COMPARED}
    rows.sort(key=lambda r: (-abs(r.delta(metric)), r.instr_id))
    return RunComparison(metric, means("a"), means("b"), tuple(rows), len(set(a) - set(b)), len(set(b) - set(a)),
                         differences)
