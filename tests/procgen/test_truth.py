"""Ground truth: the ledger marks exactly the corrupted captions, true captions describe what the
view sees, the error model behaves as documented, and instructions agree with geometry."""

from __future__ import annotations

import math
import re
from collections import Counter

import pytest

from core.errors import DataError
from core.procgen.captions import NOUNS, ROOM_WORDS
from core.procgen.corruption import KIND_WEIGHTS
from core.procgen.ledger import load_ledger
from core.procgen.world import WorldConfig, build_world
from core.world.views import wrap_angle
from tests.procgen.conftest import SMALL


def _views(dataset, scan):
    for vp, views in dataset.captions.scan(scan).items():
        for index, caption in enumerate(views):
            yield vp, index, caption


def test_ledger_marks_exactly_the_corrupted_captions(small_dataset, small_world):
    kinds = Counter()
    for scan in small_dataset.scans():
        ledger = load_ledger(small_world, scan)
        listed = {(c.viewpoint, c.view): c for c in ledger.corruptions}
        assert len(listed) == len(ledger.corruptions)
        for vp, index, caption in _views(small_dataset, scan):
            truth = ledger.view(vp, index)
            corruption = ledger.corruption(vp, index)
            assert (caption.global_cap != truth.true_caption) == (corruption is not None) == ((vp, index) in listed)
            if corruption:
                assert corruption.corrupted_text == caption.global_cap and corruption.true_text == truth.true_caption
                kinds[corruption.kind] += 1
    total = sum(kinds.values())
    views = sum(36 * len(small_dataset.graph(s)) for s in small_dataset.scans())
    assert set(kinds) == set(KIND_WEIGHTS)
    assert 0.2 < total / views < SMALL.caption_error_rate + 0.02  # some drawn views cannot change


def test_error_rate_zero_and_monotone(small_world, tmp_path):
    base = dict(seed=SMALL.seed, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1)
    clean = build_world(tmp_path / "clean", WorldConfig(caption_error_rate=0.0, **base))
    low = build_world(tmp_path / "low", WorldConfig(caption_error_rate=0.1, **base))
    scan = (clean / "connectivity" / "scans.txt").read_text().split()[0]
    truth_clean, truth_low = load_ledger(clean, scan), load_ledger(low, scan)
    truth_high = load_ledger(small_world, scan)  # the same house at rate 0.3
    assert truth_clean.corruptions == ()
    assert truth_clean.truths == truth_low.truths == truth_high.truths  # true captions do not depend on the rate
    low_keys = {(c.viewpoint, c.view): c for c in truth_low.corruptions}
    high_keys = {(c.viewpoint, c.view): c for c in truth_high.corruptions}
    assert low_keys and set(low_keys) < set(high_keys)
    assert all(high_keys[k] == c for k, c in low_keys.items())


def _named_objects(text: str) -> set[str]:
    found = set()
    for kind, noun in sorted({**{k: k for k in _all_kinds()}, **NOUNS}.items(), key=lambda kv: -len(kv[1])):
        if re.search(rf"\b{re.escape(noun)}\b", text) and not any(noun in f for f in found):
            found.add(kind)
    return found


def _all_kinds():
    from core.procgen.objects import CATALOGUE

    return CATALOGUE


_THROUGH = ("an open door leading to", "a doorway leading into", "a view of a")


def test_true_captions_name_only_what_the_view_sees(small_dataset, small_world):
    """Objects named are in view; a room named is the view's true room, except in captions that
    look through a doorway ("an open door leading to a kitchen") or at a staircase."""
    rooms_named = 0
    for scan in small_dataset.scans():
        ledger = load_ledger(small_world, scan)
        for vp, views in ledger.truths.items():
            for index, truth in enumerate(views):
                text = truth.true_caption
                assert _named_objects(text) <= set(truth.objects), (text, truth.objects)
                mentioned = [r for r, w in ROOM_WORDS.items() if re.search(rf"\b{w}\b", text)]
                if set(mentioned) - {"stairs"} and not text.startswith(_THROUGH):
                    rooms_named += 1
                    assert truth.room_type in mentioned, (truth.room_type, text)
    assert rooms_named > 1000


def test_hallucinations_name_objects_not_in_view_and_confusions_change_the_room(small_dataset, small_world):
    seen = Counter()
    for scan in small_dataset.scans():
        ledger = load_ledger(small_world, scan)
        for c in ledger.corruptions:
            truth = ledger.view(c.viewpoint, c.view)
            if c.kind == "hallucinated_object":
                assert _named_objects(c.corrupted_text) - set(truth.objects), c
            elif c.kind == "room_confusion":
                assert ROOM_WORDS[truth.room_type] in c.true_text and ROOM_WORDS[truth.room_type] not in c.corrupted_text
            elif c.kind == "dropped_object":
                assert len(_named_objects(c.corrupted_text)) < len(_named_objects(c.true_text))
            seen[c.kind] += 1
    assert all(seen[k] >= 5 for k in KIND_WEIGHTS)


def _turn_words(text: str) -> list[str]:
    return re.findall(r"\b(left|right|around)\b", text.lower())


def test_instruction_turn_words_match_the_actual_turns(small_dataset, small_world):
    """Turns recomputed here from the graph's positions (ignoring doorway viewpoints, which the
    generator documents as walked through): > 140° around, > 50° left/right by the sign."""
    checked = 0
    for split in ("train", "val_seen", "val_unseen"):
        for episode in small_dataset.episodes(split):
            graph = small_dataset.graph(episode.scan)
            roles = {vp: v.role for vp, v in ((v.id, v) for v in load_ledger(small_world, episode.scan).house.viewpoints)}
            keep = [v for i, v in enumerate(episode.path) if roles[v] != "door" or i in (0, len(episode.path) - 1)]
            facing, expected = episode.heading, []
            for a, b in zip(keep, keep[1:]):
                (ax, ay, _), (bx, by, _) = graph.position(a), graph.position(b)
                heading = math.atan2(bx - ax, by - ay)
                rel = math.degrees(wrap_angle(heading - facing))
                if abs(rel) >= 140:
                    expected.append("around")
                elif abs(rel) >= 50:
                    expected.append("right" if rel > 0 else "left")
                facing = heading
            for text in episode.instructions:
                assert _turn_words(text) == expected, (text, expected)
                checked += 1
    assert checked > 50


def test_instructions_mention_stairs_rooms_and_a_true_stop(small_dataset, small_world):
    stairs_paths = 0
    for episode in small_dataset.episodes("train"):
        graph = small_dataset.graph(episode.scan)
        ledger = load_ledger(small_world, episode.scan)
        z = [graph.position(v)[2] for v in episode.path]
        climbs = z[-1] - z[0]
        for text in episode.instructions:
            lower = text.lower()
            if abs(climbs) > 2.0:
                assert re.search(r"\b(up|climb)\b" if climbs > 0 else r"\bdown\b", lower), text
            if "stairs" not in lower and "staircase" not in lower:
                assert max(z) - min(z) < 0.5, text
        if abs(climbs) > 2.0:
            stairs_paths += 1
        goal = ledger.house.viewpoint(episode.goal)
        room = next(r for r in ledger.house.plan.rooms if r.id == goal.room)
        stop = re.search(r"(stop|wait|stand)[^.]*next to the ([a-z ]+?)( in the [a-z ]+)?\.", episode.instructions[0].lower())
        if stop:
            kinds = {o.kind for o in ledger.house.objects if o.room == room.id}
            assert stop.group(2) in kinds, (episode.instructions[0], kinds)
    assert stairs_paths >= 1


def test_instructions_vary_in_wording(small_dataset):
    episodes = small_dataset.episodes("train")
    distinct = sum(len(set(e.instructions)) == 3 for e in episodes)
    assert distinct / len(episodes) > 0.9
    words = [len(t.split()) for e in episodes for t in e.instructions]
    assert 8 < sum(words) / len(words) < 40


def test_load_ledger_errors_name_the_file(small_world, tmp_path):
    with pytest.raises(DataError, match="no ledger for scan 'nope'"):
        load_ledger(small_world, "nope")
    broken = tmp_path / "ledger"
    broken.mkdir()
    (broken / "x.json").write_text('{"version": 1, "plan": {}}')
    with pytest.raises(DataError, match=r"x\.json: malformed ledger"):
        load_ledger(tmp_path, "x")
