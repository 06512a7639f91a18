"""What `langnav loop`'s arms read: the captions run A read, rebuilt for the instructions each arm walks.

A stored run keeps the caption overrides of the views it showed (`storage.runs.record_run`'s
``caption_overrides``), not the captioner that made them; an arm walks where its model takes it
(run B's adapter decides otherwise) or on another split (``--disjoint-split``), so it needs the
captioner. Two are rebuilt: the dataset's own captions (a run that stores no overrides) and
``eval --true-captions``' perfect captioner (every caption the generated world's ledger marks as
corrupted, restored: `core.counterfactual.ledger_truth.true_captions`) — exactly what ``eval
--true-captions`` gives those instructions. A run A under any other captions (a loop's
corrected-captions arm, read through a set's corrections of that time) is refused up front: its
arms would read its corrections on the views it showed and the dataset's captions everywhere else.
"""

from __future__ import annotations

from typing import Any

from core.errors import LangNavError
from core.world import Dataset
from core.world.captions import CaptionOverlay
from storage import RunSource


def check_run_captions(dataset: Dataset, source: RunSource) -> None:
    """A `LangNavError` naming run A, before any work, when the loop cannot give its arms what run
    A read: other captions than the dataset's that are not ``eval --true-captions``' (a loop's
    corrected-captions arm: `rebuilds`), or true captions that the world's ledger no longer gives
    (its ledger edited since: the dataset fingerprint covers annotations, captions and graphs only)."""
    overrides = source.config.get("caption_overrides")
    if overrides is None:
        return
    run = source.run_id
    if not rebuilds(source.config):
        arm = f" (the loop arm {source.config['loop']!r})" if source.config.get("loop") else ""
        raise LangNavError(f"run {run}{arm} read captions other than the dataset's and not eval --true-captions' "
                           f"({len(overrides)} of the views it showed): the loop cannot rebuild them for arms that walk "
                           "elsewhere (a run stores the views it showed, not its captioner); loop a run made on the "
                           "dataset's captions or with eval --true-captions")
    from core.counterfactual.ledger_truth import true_captions

    rebuilt = true_captions(dataset, {scan for scan, *_ in overrides})
    changed = [o for o in overrides if rebuilt.caption(o[0], o[1], int(o[2])).global_cap != o[3]]
    if changed:
        raise LangNavError(f"run {run} was made with eval --true-captions, but the world's ledger now gives {len(changed)} "
                           f"of the views it showed another true caption (e.g. {changed[0][0]} {changed[0][1]} view "
                           f"{changed[0][2]}): its arms would not read what run {run} read; evaluate again with "
                           "eval --true-captions --record and loop that run")


def rebuilds(config: dict[str, Any]) -> bool:
    """Whether a run of this config read ``eval --true-captions``' perfect captioner and nothing on
    top (an ``eval --true-captions`` run, or a loop arm of one that read no set's corrections)."""
    return bool(config.get("true_captions")) and not config.get("correction_set")


def _read_true_captions(source: RunSource) -> bool:
    """Whether run A read other captions than the dataset's: after `check_run_captions`, the
    perfect captioner of ``eval --true-captions``."""
    return "caption_overrides" in source.config


def arm_captions(dataset: Dataset, source: RunSource, instructions) -> CaptionOverlay | None:
    """What run A read, over ``instructions`` (episode, index pairs, of any split): None, the
    dataset's own captions, for a run A on them; for a true-captions run A, every ledger corruption
    of their houses restored (checked by `check_run_captions` first)."""
    if not _read_true_captions(source):
        return None
    from core.counterfactual.ledger_truth import true_captions

    return true_captions(dataset, {episode.scan for episode, _ in instructions})


def arm_config(source: RunSource, correction_set: str | None = None) -> dict[str, Any]:
    """What an arm read, kept in its config: ``true_captions`` when it read run A's perfect
    captioner, ``correction_set`` when it read that set's corrections on top (so a loop of that arm
    refuses it, `rebuilds`, and `storage.evaluated.find_run` never takes it: it stores overrides)."""
    return ({"true_captions": True} if _read_true_captions(source) else {}) | (
        {"correction_set": correction_set} if correction_set else {})


def captions_read(source: RunSource) -> str:
    """What the loop's result says its arms read as run A's captions: ``dataset`` or ``true``."""
    return "true" if _read_true_captions(source) else "dataset"
