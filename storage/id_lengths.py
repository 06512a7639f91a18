"""Whether a dataset's own ids fit the database columns a run stores them in.

A user's dataset names its split, scans, viewpoints and paths as it likes; a run stores them in
``String(N)`` columns (`storage.schema`: an instr_id of at most 64 characters, a scan or a
viewpoint of at most 128). PostgreSQL refuses a longer value half way through the write, where
SQLite keeps it (and a records file exported from it then fails to import elsewhere), so both are
refused here, before a policy is loaded or a row written: `check_ids_fit` raises a `DataError`
naming the dataset file, the key and the length, as `langnav import` does for a records file
(`storage.record_schema.Fits`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

from core.errors import DataError
from core.world.dataset import Dataset
from core.world.episodes import Episode
from storage.schema import CaptionEditRow, EpisodeResultRow, RunRow, StepDecisionRow

_VIEWPOINT_COLUMNS = (StepDecisionRow.viewpoint, CaptionEditRow.viewpoint)
_SCAN_COLUMNS = (EpisodeResultRow.scan, CaptionEditRow.scan)


def check_ids_fit(dataset: Dataset, split: str, instructions: Iterable[tuple[Episode, int]]) -> None:
    """`DataError` for the first id a run of ``instructions`` (episode, instruction index pairs of
    ``split``) would store that is longer than its column: the split's name, an instr_id (from
    its path_id), a scan, a viewpoint of an episode's path, or any viewpoint of a scan the run
    visits (a step's candidates, and the caption edits made on them, may name any of them)."""
    annotations = dataset.root / "annotations" / f"R2R_{split}.json"
    _check(annotations, None, "the split's name", split, (RunRow.split,))
    index_of = {episode.path_id: i for i, episode in enumerate(dataset.episodes(split))}
    scans: set[str] = set()
    for episode, k in instructions:
        where = f"[{index_of[episode.path_id]}]"
        _check(annotations, f"{where}.path_id", "the instr_id it makes", episode.instr_id(k), (EpisodeResultRow.instr_id,))
        _check(annotations, f"{where}.scan", "the scan", episode.scan, _SCAN_COLUMNS)
        for j, viewpoint in enumerate(episode.path):
            _check(annotations, f"{where}.path[{j}]", "the viewpoint", viewpoint, _VIEWPOINT_COLUMNS)
        scans.add(episode.scan)
    for scan in sorted(scans):
        connectivity = dataset.root / "connectivity" / f"{scan}_connectivity.json"
        for viewpoint in dataset.graph(scan).viewpoints():
            _check(connectivity, f"image_id {viewpoint[:24]!r}…", "the viewpoint", viewpoint, _VIEWPOINT_COLUMNS)


def _check(file: Path, key: str | None, what: str, value: str, columns: tuple[Any, ...]) -> None:
    column = min(columns, key=lambda c: c.type.length)
    if len(value) > column.type.length:
        raise DataError(file, f"{what} {value[:24]!r}… is {len(value)} characters, longer than the "
                              f"{column.type.length} the database's {column.class_.__tablename__}.{column.key} holds "
                              "(PostgreSQL refuses it; SQLite would keep it): shorten it to record a run", key)
