"""Entity-permutation augmentation (core.training.augmentation): consistent, whole-word, seeded,
prefix-preserving renames of room and object names; validation and originals untouched."""

from __future__ import annotations

import random

import pytest

from core.errors import ConfigError
from core.training.augmentation import AUGMENT_MARK, OBJECT_NAMES, ROOM_NAMES, augment_runs, renamer, renaming
from core.training.demonstrations import DemoRecord
from core.training.sequences import chains
from core.training.trainer import TrainConfig

HEAD = "### Instruction:\nLeave the office and stop next to the chair in the bedroom.\n\n### Trajectory:\n"
STEP1 = "Step 1:\n\nTo your back is, \nan office with a chair\n\nTo your straight ahead is, \na bedroom with a bed and a fire place\n\nYou chose:\n"
STEP2 = "\n\nStep 2:\n\nTo your 30 degree left is, \na chair next to a bed in a bedroom\n\nYou chose:\n"


def run(instr_id: str = "7_0") -> list[DemoRecord]:
    first = DemoRecord(instr_id, 1, HEAD + STEP1, "a bedroom with a bed and a fire place", "s", "train")
    second = DemoRecord(instr_id, 2, first.prompt + first.answer + STEP2, "Stop", "s", "train")
    return [first, second]


def test_copies_follow_the_originals_and_keep_the_path_id():
    records = run("7_0") + run("8_1")
    out = augment_runs(records, 2, seed=0)
    assert out[:4] == records
    assert len(out) == 12
    assert [r.instr_id for r in out[4:8]] == [f"7_0{AUGMENT_MARK}1"] * 2 + [f"8_1{AUGMENT_MARK}1"] * 2
    assert all(r.instr_id.rpartition("_")[0] in {"7", "8"} for r in out)  # validation split by path still works
    assert augment_runs(records, 0, seed=0) == records


def test_one_renaming_per_run_keeps_prefixes_and_answers_on_offer():
    out = augment_runs(run(), 3, seed=5)
    for copy in range(1, 4):
        first, second = [r for r in out if r.instr_id == f"7_0{AUGMENT_MARK}{copy}"]
        assert second.prompt.startswith(first.prompt + first.answer)
        assert f"\n{first.answer}\n" in first.prompt
        assert second.answer == "Stop"
        assert "fire place" in first.answer  # spelled differently in instructions: never renamed
    assert len(chains(out)) == 4  # every copy is still one packable run


def test_renaming_is_a_seeded_permutation_within_each_group():
    mapping = renaming(random.Random(1))
    assert sorted(mapping[r] for r in ROOM_NAMES) == sorted(ROOM_NAMES)
    assert sorted(mapping[o] for o in OBJECT_NAMES) == sorted(OBJECT_NAMES)
    assert mapping == renaming(random.Random(1))
    assert augment_runs(run(), 1, seed=3) == augment_runs(run(), 1, seed=3)
    assert augment_runs(run(), 1, seed=3) != augment_runs(run(), 1, seed=4)


def test_whole_names_only_and_articles_fixed():
    rename = renamer({"office": "kitchen", "kitchen": "office", "bed": "couch", "chair": "desk",
                      "bedroom": "bathroom", "desk": "chair", "couch": "bed", "bathroom": "bedroom"})
    assert rename("An office with a chair and a bed") == "A kitchen with a desk and a couch"
    assert rename("a kitchen with an oven") == "an office with an oven"
    assert rename("a bedroom with chairs") == "a bathroom with chairs"  # "bed" inside "bedroom", plural untouched
    assert rename("the bed and the couch") == "the couch and the bed"  # simultaneous, not chained


def test_bad_augment_count():
    with pytest.raises(ConfigError, match="augment"):
        TrainConfig(augment=-1)
