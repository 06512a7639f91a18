"""Results files in leaderboard format (LANGNAV_FORMAT §10): write, read, validate, score.

A results file is a JSON list of ``{"instr_id": "P_K", "trajectory": [[viewpoint, heading,
elevation], ...]}``. We may add ``"steps"`` (per-step decisions); readers ignore other keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from core.errors import DataError, LangNavError, UnknownIdError
from core.eval.metrics import EpisodeMetrics, aggregate, score_path
from core.eval.rollout import EpisodeRollout
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.graph import NavGraph, is_finite_number
from core.textfiles import json_text, read_json


@dataclass(frozen=True)
class ResultEntry:
    """One validated results entry."""

    instr_id: str
    trajectory: tuple[tuple[str, float, float], ...]
    steps: tuple[dict[str, Any], ...] = ()

    @property
    def path(self) -> list[str]:
        return [entry[0] for entry in self.trajectory]


def rollout_entries(rollouts: Iterable[EpisodeRollout], with_steps: bool = True) -> list[dict[str, Any]]:
    """Leaderboard entries of rollouts (plus per-step decisions when ``with_steps``)."""
    entries = []
    for r in rollouts:
        entry: dict[str, Any] = {"instr_id": r.instr_id, "trajectory": r.trajectory}
        if with_steps:
            entry["steps"] = [s.as_dict() for s in r.steps]
        entries.append(entry)
    return entries


def write_results(path: Path, entries: Sequence[dict[str, Any]]) -> None:
    """Write entries as JSON (atomically: a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    try:
        temporary.write_text(json_text(list(entries), path, indent=1) + "\n", encoding="utf-8")
        temporary.replace(path)
    except OSError as exc:
        temporary.unlink(missing_ok=True)  # a full disk leaves no half file beside it
        raise DataError(path, f"cannot write the results file ({exc.strerror or exc})") from None
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def read_results(path: Path, dataset: Dataset, split: str) -> list[ResultEntry]:
    """Read and validate a results file against a split.

    Raises `DataError` naming the file and entry for: a non-list or empty file, a missing or unknown
    instr_id, a duplicate, a malformed trajectory entry, a trajectory that does not start at the
    episode's start, and one that jumps between non-adjacent viewpoints.
    """
    dataset.episodes(split)  # an unknown split is reported as such, not per entry
    data = read_json(Path(path))
    if not isinstance(data, list):
        raise DataError(path, f"expected a list of results, got {type(data).__name__}")
    if not data:
        raise DataError(path, "holds no results (an empty list): nothing to score")
    seen: dict[str, int] = {}
    entries = []
    for i, raw in enumerate(data):
        entry = _entry(path, i, raw, dataset, split)
        if entry.instr_id in seen:
            raise DataError(path, f"duplicate instr_id {entry.instr_id!r} (also at [{seen[entry.instr_id]}])", f"[{i}].instr_id")
        seen[entry.instr_id] = i
        entries.append(entry)
    return entries


def _entry(path: Path, index: int, raw: Any, dataset: Dataset, split: str) -> ResultEntry:
    """Entry ``index`` of a results file, checked against ``split`` (`DataError` naming the key)."""
    where = f"[{index}]"
    if not isinstance(raw, dict):
        raise DataError(path, f"expected an object with instr_id and trajectory, got {type(raw).__name__}", where)
    for key in ("instr_id", "trajectory"):
        if key not in raw:
            raise DataError(path, "missing key (a result is {instr_id, trajectory})", f"{where}.{key}")
    instr_id = str(raw["instr_id"])
    episode = _episode_of(path, where, dataset, split, instr_id)
    points = _trajectory(path, where, raw["trajectory"], dataset, episode, instr_id)
    steps = raw.get("steps", [])
    return ResultEntry(instr_id, tuple(points), tuple(steps) if isinstance(steps, list) else ())


def _episode_of(path: Path, where: str, dataset: Dataset, split: str, instr_id: str) -> Episode:
    """The episode of ``instr_id`` in ``split``; for an id the split lacks, a `DataError` at the
    entry's instr_id that names another split holding it, if one does."""
    try:
        episode, _ = dataset.episode(split, instr_id)
    except UnknownIdError as exc:  # re-raised with the results file's location, and the split it was checked against
        other = [s for s in dataset.splits() if s != split and _has_instruction(dataset, s, instr_id)]
        hint = f" (it is an instruction of split {other[0]})" if other else ""
        raise DataError(path, f"{exc}{hint}", f"{where}.instr_id") from None
    return episode


def _trajectory(path: Path, where: str, trajectory: Any, dataset: Dataset, episode: Episode,
                instr_id: str) -> list[tuple[str, float, float]]:
    """The entry's ``[viewpoint, heading, elevation]`` points: a non-empty list, each a viewpoint
    of the episode's scan, the first its start, each next one the same or joined by an edge."""
    if not isinstance(trajectory, list) or not trajectory:
        raise DataError(path, "expected a non-empty list of [viewpoint, heading, elevation]", f"{where}.trajectory")
    graph = dataset.graph(episode.scan)
    points: list[tuple[str, float, float]] = []
    for j, point in enumerate(trajectory):
        previous = points[-1][0] if points else None
        _check_point(path, f"{where}.trajectory[{j}]", point, previous, graph, episode, instr_id)
        points.append((point[0], float(point[1]), float(point[2])))
    return points


def _is_point(point: Any) -> bool:
    """Whether ``point`` is ``[viewpoint id, heading, elevation]`` with finite numbers."""
    return (isinstance(point, list) and len(point) == 3 and isinstance(point[0], str)
            and all(is_finite_number(v) for v in point[1:]))


def _check_point(path: Path, key: str, point: Any, previous: str | None, graph: NavGraph, episode: Episode,
                 instr_id: str) -> None:
    """One trajectory point is ``[viewpoint, heading, elevation]`` at a viewpoint of the scan: the
    episode's start for the first (``previous`` None), else ``previous`` or one an edge joins to it."""
    if not _is_point(point):
        raise DataError(path, "expected [viewpoint, heading, elevation]", key)
    if point[0] not in graph:
        excluded = " (it is excluded: included: false in its connectivity file)" if graph.is_excluded(point[0]) else ""
        raise DataError(path, f"viewpoint {point[0]!r} is not in scan {episode.scan}{excluded}", key)
    if previous is None and point[0] != episode.start:
        raise DataError(path, f"trajectory starts at {point[0]} but episode {instr_id} starts at {episode.start}", key)
    if previous is not None and point[0] != previous and not graph.is_edge(previous, point[0]):
        raise DataError(path, f"jump from {previous} to non-adjacent {point[0]}", key)


def score_entries(dataset: Dataset, split: str, entries: Iterable[ResultEntry]) -> tuple[dict[str, float], dict[str, EpisodeMetrics]]:
    """Aggregate metrics and per-instruction metrics of validated entries."""
    per_instr = {entry.instr_id: _scored(dataset, split, entry.instr_id, entry.path) for entry in entries}
    return aggregate(per_instr.values()), per_instr


def score_rollouts(dataset: Dataset, split: str, rollouts: Iterable[EpisodeRollout]) -> tuple[dict[str, float], dict[str, EpisodeMetrics]]:
    """Metrics of in-memory rollouts (same numbers as writing and scoring their results file)."""
    per_instr = {r.instr_id: _scored(dataset, split, r.instr_id, r.path) for r in rollouts}
    return aggregate(per_instr.values()), per_instr


def _scored(dataset: Dataset, split: str, instr_id: str, path: Sequence[str]) -> EpisodeMetrics:
    """Metrics of one visited path against its episode's reference (`NoGoalError` naming the
    path_id for an episode without a goal: a test split)."""
    episode, _ = dataset.episode(split, instr_id)
    episode.goal  # noqa: B018 (raises for an episode without one)
    return score_path(dataset.graph(episode.scan), path, episode.path)


def _has_instruction(dataset: Dataset, split: str, instr_id: str) -> bool:
    """Whether ``split`` of ``dataset`` holds ``instr_id`` (a split that cannot be read does not)."""
    try:
        dataset.episode(split, instr_id)
    except LangNavError:
        return False
    return True
