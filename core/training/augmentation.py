"""Entity-permutation augmentation: extra training runs in which room and object names are
consistently renamed, so that a caption can only be answered by copying it from the prompt.

A LangNav model must write the caption of the view it picks. A small model trained on a few
dozen houses tends to *memorise* those houses' captions instead of learning to copy the offered
one, and on unseen houses it then writes captions that are not on offer (an unmatched answer,
executed as a stop). An augmented copy of a run applies one random permutation of room names
(among room names) and one of object names (among object names) to every prompt and answer of
that run: instruction, history, views and answer alike. Grounding is preserved (the instruction's
"the chair" and the caption's "chair" become the same new word), house-specific memories are not,
so the cheapest way to predict the answer is to read it off the candidate list.

Only names that instructions and captions spell identically are permuted (e.g. "fireplace" /
"fire place" are left alone), an indefinite article before a renamed word is corrected ("an
office" → "a kitchen"), and the renaming is seeded per (seed, copy, instr_id), so records never
depend on order. Validation records are never augmented. Torch-free.
"""

from __future__ import annotations

import random
import re
from dataclasses import replace
from typing import Callable, Iterable, Sequence

from core.training.demonstrations import DemoRecord

ROOM_NAMES = ("living room", "kitchen", "dining room", "bedroom", "bathroom", "office",
              "laundry room", "garage", "porch")
OBJECT_NAMES = ("bathtub", "bed", "bench", "car", "ceiling fan", "chair", "chandelier", "clock", "coffee table",
                "couch", "desk", "dining table", "dresser", "dryer", "mirror", "night stand", "painting", "piano",
                "potted plant", "refrigerator", "rug", "shower", "sink", "toilet", "vase", "washer", "window")
AUGMENT_MARK = "~aug"  # augmented instr_ids are "<instr_id>~aug<copy>": same path, so same validation side


def _pattern(names: Iterable[str]) -> re.Pattern[str]:
    words = sorted(set(names), key=len, reverse=True)  # longest first: "dining table" before "table"
    return re.compile(r"\b(?:(a|an|A|An) )?(" + "|".join(re.escape(w) for w in words) + r")\b")


_NAMES = _pattern(ROOM_NAMES + OBJECT_NAMES)


def renaming(rng: random.Random, groups: Sequence[Sequence[str]] = (ROOM_NAMES, OBJECT_NAMES)) -> dict[str, str]:
    """A random permutation within each group of names, as old → new."""
    mapping: dict[str, str] = {}
    for group in groups:
        shuffled = list(group)
        rng.shuffle(shuffled)
        mapping.update(zip(group, shuffled))
    return mapping


def _article(old: str, new_word: str) -> str:
    article = "an" if new_word[0] in "aeiou" else "a"
    return article.capitalize() if old[0].isupper() else article


def renamer(mapping: dict[str, str]) -> Callable[[str], str]:
    """A function that applies ``mapping`` to whole names in a text, fixing a/an before them."""

    def substitute(match: re.Match[str]) -> str:
        article, name = match.group(1), match.group(2)
        new = mapping.get(name, name)
        return (f"{_article(article, new)} {new}" if article else new)

    return lambda text: _NAMES.sub(substitute, text)


def augment_runs(records: Sequence[DemoRecord], copies: int, seed: int) -> list[DemoRecord]:
    """``records`` followed by ``copies`` renamed copies of every run (all steps of one instr_id
    share one renaming, so a run's prompts keep their prefix structure for packing)."""
    if copies <= 0:
        return list(records)
    out = list(records)
    for copy in range(1, copies + 1):
        rename_of: dict[str, Callable[[str], str]] = {}
        for record in records:
            rename = rename_of.get(record.instr_id)
            if rename is None:
                rng = random.Random(f"{seed}/{copy}/{record.instr_id}")
                rename = rename_of[record.instr_id] = renamer(renaming(rng))
            out.append(replace(record, instr_id=f"{record.instr_id}{AUGMENT_MARK}{copy}",
                               prompt=rename(record.prompt), answer=rename(record.answer)))
    return out


__all__ = ["AUGMENT_MARK", "OBJECT_NAMES", "ROOM_NAMES", "augment_runs", "renamer", "renaming"]
