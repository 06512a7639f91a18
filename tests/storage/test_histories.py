"""`storage.histories` renders stored steps exactly as core's templater does."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from core.prompting.template import PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.captions import DetectedObject, ViewCaption
from core.world.simulator import Candidate
from storage.histories import EpisodeHistory, step_panorama

CAPTIONS = st.sampled_from(["a kitchen", "a hallway", "a kitchen ", "stairs <b>up</b>", "café 🙂", ""])
CANDIDATES = st.lists(st.tuples(st.integers(0, 35), CAPTIONS), min_size=1, max_size=8)
OPTIONS = st.sampled_from([PromptOptions(), PromptOptions(object_details=True)])


def _core(current_view: int, candidates: list[tuple[int, str]], options: PromptOptions):
    return build_panorama(current_view, [Candidate(i, f"v{i}", view, 0.0, 0.0, 0.0, ViewCaption(text))
                                         for i, (view, text) in enumerate(candidates)], options)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 35), CANDIDATES, OPTIONS)
def test_step_panorama_text_equals_build_panorama(current_view, candidates, options):
    ours = step_panorama(current_view, [v for v, _ in candidates], [t for _, t in candidates], options)
    assert ours.text == _core(current_view, candidates, options).text


@dataclass
class _Step:
    id: int
    step: int
    viewpoint: str
    view: int
    choice: int | None
    candidates: list[dict[str, Any]]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from("abc"), st.integers(0, 35), CANDIDATES, st.integers(0, 8)), min_size=1, max_size=5),
       st.dictionaries(st.tuples(st.sampled_from("abc"), st.integers(0, 35)), CAPTIONS, max_size=3))
def test_prompts_with_edits_equal_a_full_rebuild_by_core(raw_steps, edits):
    steps = [_Step(10 + n, n + 1, viewpoint, view, choice if choice < len(cands) else None,
                   [{"viewpoint": f"v{i}", "view": v, "caption": t} for i, (v, t) in enumerate(cands)])
             for n, (viewpoint, view, cands, choice) in enumerate(raw_steps)]
    overrides = {("scan", vp, view): text for (vp, view), text in edits.items()}
    history = EpisodeHistory.build("Go.", "scan", steps, PromptOptions())
    for number in range(1, len(steps) + 1):
        expected = {}
        for label, captions in (("before", {}), ("after", overrides)):
            core = PromptHistory("Go.")
            for step in steps[:number]:
                panorama = _core(step.view, [(c["view"], captions.get(("scan", step.viewpoint, c["view"]), c["caption"]))
                                             for c in step.candidates], PromptOptions())
                prompt = core.prompt(panorama)
                core.commit(panorama, answer_text(panorama, step.choice))
            expected[label] = prompt
        assert history.prompt(number) == expected["before"]
        assert history.prompt_with(number, overrides) == expected["after"]
        assert history.touches_history(number, overrides) == any(
            ("scan", s.viewpoint, c["view"]) in overrides for s in steps[: number - 1] for c in s.candidates)


OBJECT = st.builds(lambda cls, x, side, conf, text: DetectedObject(cls, f"{x} 0 {x + side} {side}", conf, text),  # small
                   st.sampled_from(["chair", "bed"]), st.integers(0, 600), st.sampled_from([3, 40]),  # and unconfident: skipped
                   st.sampled_from(["0.30", "0.71"]), st.sampled_from(["a chair", "a <i>bed</i>"]))
WITH_OBJECTS = st.lists(st.tuples(st.integers(0, 35), CAPTIONS, st.lists(OBJECT, max_size=3).map(tuple)), min_size=1, max_size=8)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 35), WITH_OBJECTS, OPTIONS)
def test_step_panorama_with_detected_objects_equals_build_panorama(current_view, candidates, options):
    ours = step_panorama(current_view, [v for v, _, _ in candidates], [t for _, t, _ in candidates], options,
                         objects=[objects for _, _, objects in candidates])
    core = build_panorama(current_view, [Candidate(i, f"v{i}", view, 0.0, 0.0, 0.0, ViewCaption(text, objects))
                                         for i, (view, text, objects) in enumerate(candidates)], options)
    assert ours.text == core.text
