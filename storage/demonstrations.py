"""Demonstrations rebuilt with corrected captions (the trainer's record format, ρ = 0).

Each record is ``{"instr_id", "step" (1-based), "prompt", "answer", "scan", "split"}`` along the
shortest-path teacher (as `core.prompting.teacher_prompts.teacher_prompt` builds them), with the
captions read from an overlay of the corrections. Only instructions whose teacher path shows a
corrected view are written: the others are unchanged by the corrections.

`replay_demonstrations` draws the *other* instructions of the training splits (rehearsal): mixed
into a finetune on the corrected records, they keep the model close to what it already did well.
"""

from __future__ import annotations

import itertools
import random
from typing import Any, Iterable, Iterator, Mapping

from core.errors import ConfigError
from core.prompting.teacher_prompts import teacher_walk
from core.prompting.template import PromptHistory, PromptOptions, answer_text
from core.training.demonstrations import demonstrations
from core.world.captions import CaptionOverlay, ViewKey
from core.world.dataset import Dataset
from core.world.simulator import Simulator

EVAL_SPLITS = ("val_seen", "val_unseen", "test")


def training_splits(dataset: Dataset, allow_eval_splits: bool = False) -> list[str]:
    """The dataset's splits that may feed training (all of them with ``allow_eval_splits``), less
    any split without goals (R2R's test split: no teacher, so no demonstrations)."""
    return [s for s in dataset.splits() if (allow_eval_splits or s not in EVAL_SPLITS) and dataset.has_goals(s)]


def corrected_demonstrations(dataset: Dataset, overrides: Mapping[ViewKey, str], splits: Iterable[str],
                             options: PromptOptions = PromptOptions()) -> Iterator[dict[str, Any]]:
    """Teacher demonstrations of every instruction whose path sees an overridden view."""
    keys = set(overrides)
    scans = {key[0] for key in keys}
    simulator = Simulator(dataset, CaptionOverlay(dataset.captions, overrides))
    for split in splits:
        for episode in dataset.episodes(split):
            if episode.scan not in scans:
                continue
            walk = teacher_walk(simulator, episode, options)
            if not any((episode.scan, viewpoint, p.candidate.view) in keys for panorama, _, viewpoint in walk
                       for p in panorama.candidates):
                continue
            for index, instruction in enumerate(episode.instructions):
                history = PromptHistory(instruction)
                for step, (panorama, choice, _) in enumerate(walk, start=1):
                    answer = answer_text(panorama, choice)
                    yield {"instr_id": episode.instr_id(index), "step": step, "prompt": history.prompt(panorama),
                           "answer": answer, "scan": episode.scan, "split": split}
                    history.commit(panorama, answer)


def replay_demonstrations(dataset: Dataset, overrides: Mapping[ViewKey, str], count: int, seed: int = 0,
                          exclude: Iterable[str] = (), options: PromptOptions = PromptOptions()) -> Iterator[dict[str, Any]]:
    """Up to ``count`` teacher demonstrations (ρ = 0) of the dataset's non-evaluation splits, in
    the order of a ``seed``-shuffled list of their instructions, skipping the instruction ids in
    ``exclude`` (those already in the corrected records); whole episodes, the last one cut at
    ``count``. Captions are read through the corrections, so no replayed prompt contradicts one.
    Fewer records come out when the splits hold fewer; none when ``count`` is 0."""
    if count < 0:
        raise ConfigError("replay", count, "a number of records, 0 or more")
    if not count:
        return
    splits = training_splits(dataset)
    if not splits:
        raise ConfigError("replay", count, f"a dataset with a training split to replay from ({dataset.root} has only {dataset.splits()})")
    skip = set(exclude)
    pool = [(split, episode, index) for split in splits for episode, index in dataset.instructions(split)
            if episode.instr_id(index) not in skip]
    random.Random(f"replay:{seed}").shuffle(pool)
    captions = CaptionOverlay(dataset.captions, overrides)
    records = (record.as_dict() for split, episode, index in pool
               for record in demonstrations(dataset, split, options=options, instructions=[(episode, index)], captions=captions))
    yield from itertools.islice(records, count)
