"""Properties of `edited_context` (hypothesis) on random walks of the synthetic world: edits made
to an already edited context keep the earlier ones, whichever way they were applied, and a
context's `caption_text` is what its panorama shows."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
import tempfile

from hypothesis import given, settings
from hypothesis import strategies as st

from core.counterfactual import edited_context, step_context
from core.eval import rollout
from core.world import Simulator
from tests.conftest import SyntheticWorld
from tests.counterfactual.scripted import ScriptedPolicy

NEIGHBOURS = {"a": "bcef", "b": "ac", "c": "abd", "d": "c", "e": "a", "f": "a"}
TEXTS = st.sampled_from(["a view", "a red door", "stairs going up", "a hallway with a door", "e view 18"])


@lru_cache(maxsize=1)
def dataset():
    return SyntheticWorld(Path(tempfile.mkdtemp(prefix="langnav-cf-")) / "r2r").write().dataset()


@st.composite
def contexts(draw):
    """The context of a random step of a random walk (revisits included) from episode 1_0's start."""
    walk, here = [], "e"
    for _ in range(draw(st.integers(1, 4))):
        here = draw(st.sampled_from(NEIGHBOURS[here]))
        walk.append(here)
    episode, k = dataset().episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset()), ScriptedPolicy(walk), episode, k)
    return step_context(dataset(), episode, k, recorded, draw(st.integers(1, len(recorded.steps))))


def edits(keys, min_size=0):
    return st.dictionaries(st.sampled_from(keys), TEXTS, min_size=min_size, max_size=3)


def any_keys(context):
    """Views offered at the step, at the viewpoints it went through, and some never offered."""
    scan = context.episode.scan
    return context.view_keys() + [(scan, vp, view) for vp in set(context.observation.path) for view in (12, 14, 18, 20, 24)]


SETTINGS = settings(max_examples=60, deadline=None)


@SETTINGS
@given(st.data())
def test_a_probe_of_an_edited_context_keeps_its_corrections_and_probes(data):
    context = data.draw(contexts())
    corrections = data.draw(edits(any_keys(context)))
    probes = data.draw(edits(context.view_keys()))
    probe = data.draw(edits(context.view_keys(), min_size=1))
    shown = edited_context(context, corrections, "episode", probes)
    assert edited_context(shown, probe, "decision").prompt == edited_context(context, corrections, "episode", {**probes, **probe}).prompt


@SETTINGS
@given(st.data())
def test_corrections_of_a_corrected_context_add_up(data):
    context = data.draw(contexts())
    first, second = data.draw(edits(any_keys(context))), data.draw(edits(any_keys(context)))
    twice = edited_context(edited_context(context, first, "episode"), second, "episode")
    assert twice.prompt == edited_context(context, {**first, **second}, "episode").prompt


@SETTINGS
@given(st.data())
def test_caption_text_is_what_the_panorama_shows(data):
    context = data.draw(contexts())
    corrections = data.draw(edits(any_keys(context)))
    probes = data.draw(edits(context.view_keys()))
    for scope in ("episode", "decision"):
        edited = edited_context(context, corrections, scope, probes)
        for i, candidate in enumerate(edited.panorama.candidates):
            assert edited.caption_text(edited.view_key(i)) == candidate.answer, (scope, i)
