"""A small story world for counterfactual tests, on top of the conftest's `SyntheticWorld`.

The captions the agent sees are the synthetic captions with three changes (``WORLD_CAPTIONS``):
at ``a`` the view towards ``c`` reads "walk to the stairs", at ``c`` the view towards ``d`` reads
"climb the stairs", and at ``e`` the view towards ``a`` is *corrupted*: it shows the synthetic
"e view N" where the truth is "walk north to the stairs". With `OverlapDecider`, instruction
``1_0`` ("Walk north and climb the stairs.") therefore stops at ``e`` (a failure at step 1);
restoring the corrupted caption makes the episode succeed (e → a → c → d, then stop).
"""

from __future__ import annotations

from dataclasses import dataclass

from core.counterfactual.truth import Corruption, MappingTruth
from core.world import CaptionOverlay, Dataset

TRUE_TEXT = "walk north to the stairs"


def view_towards(dataset: Dataset, scan: str, source: str, target: str) -> int:
    """The view (pointId) through which ``target`` is a candidate from ``source``."""
    return next(b.view for b in dataset.graph(scan).bearings(source) if b.viewpoint == target)


@dataclass
class StoryWorld:
    dataset: Dataset
    captions: CaptionOverlay
    truth: MappingTruth
    corrupted_key: tuple[str, str, int]


def story_world(dataset: Dataset) -> StoryWorld:
    scan = "synth01"
    a_to_c = view_towards(dataset, scan, "a", "c")
    c_to_d = view_towards(dataset, scan, "c", "d")
    e_to_a = view_towards(dataset, scan, "e", "a")
    captions = CaptionOverlay(dataset.captions, {(scan, "a", a_to_c): "walk to the stairs",
                                                 (scan, "c", c_to_d): "climb the stairs"})
    key = (scan, "e", e_to_a)
    shown = captions.caption(*key).global_cap
    truth = MappingTruth({key: Corruption(key, "room_swap", TRUE_TEXT, shown)}, {key: "hallway"})
    return StoryWorld(dataset, captions, truth, key)
