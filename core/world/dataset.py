"""A dataset directory in the R2R layout (LANGNAV_FORMAT §1): graphs, episodes, captions.

Everything is loaded lazily and cached; every file is validated when first read, and episodes
are checked against their scan's graph (known scan, path inside the graph, consecutive path
viewpoints adjacent).
"""

from __future__ import annotations

from pathlib import Path

from core.errors import LONG_VALUE_CHARS, DataError, UnknownIdError, shown_value
from core.world.captions import CaptionStore
from core.world.episodes import Episode, parse_episodes, parse_instr_id
from core.textfiles import read_json, text_lines
from core.world.graph import NavGraph, load_connectivity

SPLITS = ("train", "val_seen", "val_unseen", "test")


class Dataset:
    """Read access to ``DATA/{connectivity,annotations,captions}``; see LANGNAV_FORMAT §1."""

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser()
        if self.root.is_file():
            raise DataError(self.root, "a file, not a dataset directory (pass the folder that holds connectivity/, "
                                       "annotations/ and captions/)")
        if not self.root.is_dir():
            raise DataError(self.root, "dataset directory not found")
        for folder in ("connectivity", "annotations", "captions"):
            if not (self.root / folder).is_dir():
                raise DataError(self.root / folder, "missing folder (expected the R2R layout: connectivity/, annotations/, captions/)")
        self.captions = CaptionStore(self.root / "captions", self.graph)
        self._graphs: dict[str, NavGraph] = {}
        self._episodes: dict[str, list[Episode]] = {}
        self._by_path_id: dict[str, dict[int, Episode]] = {}

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r})"

    def scans(self) -> list[str]:
        """Scan ids: the scans with a navigation graph (``connectivity/{scan}_connectivity.json``), as
        for episodes; in the order of ``connectivity/scans.txt`` when present (a scan it lists without
        a graph file left out, as R2R's full 90-scan list beside some of the graphs), then the graphs
        it does not list, sorted."""
        folder = self.root / "connectivity"
        graphs = {p.name.removesuffix("_connectivity.json") for p in folder.glob("*_connectivity.json")}
        listing = folder / "scans.txt"
        listed = [line.strip() for _, line in text_lines(listing)] if listing.is_file() else []
        ordered = list(dict.fromkeys(scan for scan in listed if scan in graphs))
        return ordered + sorted(graphs - set(ordered))

    def splits(self) -> list[str]:
        """Splits that have an annotation file, in the conventional order."""
        found = {p.stem.removeprefix("R2R_") for p in (self.root / "annotations").glob("R2R_*.json")}
        return [s for s in SPLITS if s in found] + sorted(found - set(SPLITS))

    def graph(self, scan: str) -> NavGraph:
        """The navigation graph of a scan (validated on first load)."""
        if scan not in self._graphs:
            path = self._graph_path(scan)
            if _is_dir(path):  # named as a missing graph, the researcher looked for a file that is there
                raise DataError(path, "is a directory, not a connectivity file (a JSON list of the scan's viewpoints)")
            if not _is_file(path):  # a long scan's file is named by its folder: the name is cut in the message
                raise DataError(path if len(scan) <= LONG_VALUE_CHARS else path.parent,
                                f"no navigation graph for scan {shown_value(scan)}")
            self._graphs[scan] = load_connectivity(path, scan)
        return self._graphs[scan]

    def _graph_path(self, scan: str) -> Path:
        return self.root / "connectivity" / f"{scan}_connectivity.json"

    def episodes(self, split: str) -> list[Episode]:
        """All episodes of a split, validated against the graphs; a file holding none (``[]``) is
        a `DataError` naming it, as for every other command and caller."""
        if split not in self._episodes:
            path = self.root / "annotations" / f"R2R_{split}.json"
            known = ", ".join(self.splits()) or "none"
            if "/" in split or "\\" in split:
                raise UnknownIdError(f"unknown split {shown_value(split)} in {self.root}: a split is a name such as val_seen (its "
                                     f"file is annotations/R2R_{{split}}.json), not a path; available: {known}")
            if _is_dir(path):  # splits() lists it by name: "unknown split ... available: <this split>" contradicted itself
                raise DataError(path, "a directory, not an annotation file (a split is the JSON list R2R_{split}.json)")
            if not _is_file(path):
                missing = path.name if len(split) <= LONG_VALUE_CHARS else "such annotation file"
                raise UnknownIdError(f"unknown split {shown_value(split)} in {self.root} (no {missing}; available: {known})")
            episodes = parse_episodes(path, read_json(path))
            if not episodes:  # eval scored "instructions 0", demos wrote an empty file, and a split of nothing "had goals"
                raise DataError(path, "no episodes: an annotation file lists at least one path (LANGNAV_FORMAT §10); "
                                      "remove the file if the split has none")
            for i, episode in enumerate(episodes):
                self._check_episode(path, i, episode)
            _check_goals_all_or_none(path, episodes)
            self._episodes[split] = episodes
            self._by_path_id[split] = {e.path_id: e for e in episodes}
        return self._episodes[split]

    def has_goals(self, split: str) -> bool:
        """Whether the split's episodes have goals (False for R2R's test split, whose paths hold
        only the start: it can be rolled out for a submission, not scored or taught)."""
        return all(e.has_goal for e in self.episodes(split))

    def instructions(self, split: str) -> list[tuple[Episode, int]]:
        """Every (episode, instruction index) of a split, in file order."""
        return [(e, k) for e in self.episodes(split) for k in range(len(e.instructions))]

    def episode(self, split: str, instr_id: str) -> tuple[Episode, int]:
        """The episode and instruction index addressed by ``instr_id`` ("P_K")."""
        path_id, index = parse_instr_id(instr_id)
        self.episodes(split)
        episode = self._by_path_id[split].get(path_id)
        if episode is None or index >= len(episode.instructions):  # the file named only then: Browse asks per row
            self._unknown_instr_id(split, instr_id, path_id, index, episode)
        return episode, index

    def _unknown_instr_id(self, split: str, instr_id: str, path_id: int, index: int, episode: Episode | None) -> None:
        """The `UnknownIdError` of an ``instr_id`` the split does not hold (no such path, or too few instructions)."""
        file = self.root / "annotations" / f"R2R_{split}.json"
        if episode is None:
            raise UnknownIdError(f"unknown instr_id {instr_id!r}: {file} has no path_id {path_id} "
                                 f"({_paths_held(sorted(self._by_path_id[split]))})")
        if index >= len(episode.instructions):
            raise UnknownIdError(
                f"unknown instr_id {instr_id!r}: path_id {path_id} in {file} has only "
                f"{len(episode.instructions)} instructions (0..{len(episode.instructions) - 1})"
            )

    def _check_episode(self, path: Path, index: int, episode: Episode) -> None:
        where = f"[{index}]"
        if "/" in episode.scan or "\\" in episode.scan or episode.scan in ("", ".", ".."):
            raise DataError(path, f"{episode.scan!r} is not a scan id (a name such as 7y3sRwLe3Va, its files "
                                  "connectivity/{scan}_connectivity.json and captions/{scan}.json; not a path)", f"{where}.scan")
        if not self._graph_path(episode.scan).is_file() and not _is_dir(self._graph_path(episode.scan)):
            missing = self._graph_path(episode.scan).relative_to(self.root)
            raise DataError(path, f"scan {episode.scan!r} has no navigation graph (no {missing})", f"{where}.scan")
        graph = self.graph(episode.scan)  # a malformed graph file (or a folder so named) reports its own file and key
        for j, viewpoint in enumerate(episode.path):
            if viewpoint not in graph:
                excluded = (f": it is excluded (included: false in {self._graph_path(episode.scan).relative_to(self.root)})"
                            if graph.is_excluded(viewpoint) else "")
                raise DataError(path, f"viewpoint {viewpoint!r} is not in the graph of scan {episode.scan}{excluded}",
                                f"{where}.path[{j}]")
            if j and not graph.is_edge(episode.path[j - 1], viewpoint):
                raise DataError(path, f"{episode.path[j - 1]} -> {viewpoint} is not an edge of scan {episode.scan}", f"{where}.path[{j}]")


def _check_goals_all_or_none(path: Path, episodes: list[Episode]) -> None:
    """A split has goals for every episode or for none (a lone one-viewpoint path among full
    ones is a truncated entry, not a test episode)."""
    with_goal = [e.has_goal for e in episodes]
    if any(with_goal) and not all(with_goal):
        index = with_goal.index(False)
        raise DataError(path, "the path holds only the start viewpoint while other entries of this file have goals "
                        "(a split has goals for all its episodes, or for none like R2R's test split)", f"[{index}].path")


def _paths_held(ids: list) -> str:
    """What a split holds, for an unknown instr_id's message: ``it holds 340 paths, path_ids from
    37 to 7303, e.g. 37_0`` (``ids`` ascending), one path, or none."""
    if not ids:
        return "it holds no path"
    held = f"path_id {ids[0]}" if len(ids) == 1 else f"{len(ids)} paths, path_ids from {ids[0]} to {ids[-1]}"
    return f"it holds {held}, e.g. {ids[0]}_0"


def _is_dir(path: Path) -> bool:
    """`Path.is_dir`, False also for a name the system cannot hold (a split of 300 characters: "File
    name too long", which `Path.is_dir` raises)."""
    try:
        return path.is_dir()
    except OSError:
        return False


def _is_file(path: Path) -> bool:
    """`Path.is_file`, False also for a name the system cannot hold (as `_is_dir`)."""
    try:
        return path.is_file()
    except OSError:
        return False
