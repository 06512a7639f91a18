"""redecide / rerollout_from / occlusion with the deterministic overlap decider."""

from __future__ import annotations

import math

import pytest

from core.counterfactual import edited_context, occlusion, redecide, rerollout_from, step_context
from core.counterfactual.decisions import option_probability
from core.errors import ConfigError
from core.eval import rollout
from core.policy import ShortestPathPolicy
from core.world import Simulator
from tests.counterfactual.overlap_decider import OverlapDecider, overlap
from tests.counterfactual.scripted import ScriptedPolicy
from tests.counterfactual.world import TRUE_TEXT, story_world, view_towards


@pytest.fixture
def story(synthetic_world):
    world = story_world(synthetic_world.dataset())
    episode, k = world.dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(world.dataset, world.captions), OverlapDecider(), episode, k)
    return world, episode, k, recorded


def test_restoring_the_true_caption_flips_the_stop(story):
    world, episode, k, recorded = story
    assert [s.choice for s in recorded.steps] == [None]  # stops at e: nothing matches
    context = step_context(world.dataset, episode, k, recorded, 1, world.captions)
    before, after, flipped = redecide(OverlapDecider(), context, {world.corrupted_key: TRUE_TEXT})
    assert (before.choice, after.choice, flipped) == (None, 0, True)
    assert after.choice == context.teacher_choice
    # probabilities follow the scoring rule exactly: softmax over (3 shared words, Stop 0.5)
    expected = math.exp(3) / (math.exp(3) + math.exp(0.5))
    assert overlap(context.prompt, TRUE_TEXT) == 3
    assert option_probability(after, 0) == pytest.approx(expected)


def test_no_overrides_changes_nothing(story):
    world, episode, k, recorded = story
    context = step_context(world.dataset, episode, k, recorded, 1, world.captions)
    result = redecide(OverlapDecider(), context, {})
    assert not result.flipped and result.before.scores == result.after.scores
    with pytest.raises(ConfigError, match="scope"):
        edited_context(context, {world.corrupted_key: "x"}, scope="everything")


def test_malformed_or_unreachable_overrides_are_refused(story):
    """A key of another scan, a candidate's index where its view belongs, a text with a line break
    (it would end the caption inside the prompt) or an empty one: a `ConfigError` naming it, not a
    silent "not flipped" or a broken prompt."""
    world, episode, k, recorded = story
    context = step_context(world.dataset, episode, k, recorded, 1, world.captions)
    scan, viewpoint, view = world.corrupted_key
    decider = OverlapDecider()
    with pytest.raises(ConfigError, match="of scan 'synth01'"):
        redecide(decider, context, {("other", viewpoint, view): "a hallway"})
    with pytest.raises(ConfigError, match=f"a view offered at step 1 \\(views {view}\\)"):
        redecide(decider, context, {(scan, viewpoint, view + 1): "a hallway"})  # not a view of this step
    with pytest.raises(ConfigError, match="of scan"):
        redecide(decider, context, {(scan, viewpoint, str(view)): "a hallway"})
    for text in ("a hallway\nYou chose:", "  ", None):
        with pytest.raises(ConfigError, match="one non-empty line"):
            edited_context(context, {world.corrupted_key: text})
        with pytest.raises(ConfigError, match="one non-empty line"):
            rerollout_from(context, decider, {world.corrupted_key: text})
    assert decider.calls == 0  # refused before any decision
    assert redecide(decider, context, {world.corrupted_key: "A HALLWAY"}).after is not None  # a probe may try it


def test_an_edit_at_an_earlier_viewpoint_reaches_the_step_only_if_that_step_offered_the_view(synthetic_world):
    """The history repeats earlier steps' panoramas: an edit of a view they offered reaches the
    step (episode scope); a view of an earlier viewpoint that was never offered does not."""
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset), ShortestPathPolicy(dataset), episode, k)  # e, a, c, d
    context = step_context(dataset, episode, k, recorded, 3)  # at c
    shown = step_context(dataset, episode, k, recorded, 1).view_keys()  # what e offered
    never = next(("synth01", "e", v) for v in range(36) if ("synth01", "e", v) not in shown)
    decider = OverlapDecider()
    assert redecide(decider, context, {shown[0]: "a brand new caption"}).after is not None
    with pytest.raises(ConfigError, match="or at an earlier step: no edited view is"):
        redecide(decider, context, {never: "a brand new caption"})


def test_episode_scope_rewrites_history_decision_scope_does_not(synthetic_world):
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset), ShortestPathPolicy(dataset), episode, k)  # e, a, c, d
    context = step_context(dataset, episode, k, recorded, 3)  # at c; e and a are in the history
    key = step_context(dataset, episode, k, recorded, 1).view_keys()[0]  # e's view of a
    overrides = {key: "a brand new caption"}
    assert "a brand new caption" in edited_context(context, overrides, "episode").prompt
    assert edited_context(context, overrides, "decision").prompt == context.prompt


def test_probes_beside_corrections_change_the_panorama_only(synthetic_world):
    """``probes`` apply to the step's own panorama on top of the (episode-wide) overrides: the
    history shows the corrections, the panorama both; probes alone must be offered at the step."""
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset), ShortestPathPolicy(dataset), episode, k)  # e, a, c, d
    context = step_context(dataset, episode, k, recorded, 3)  # at c
    earlier = step_context(dataset, episode, k, recorded, 1).view_keys()[0]  # e's view of a
    here = context.view_keys()[0]
    edited = edited_context(context, {earlier: "a corrected view"}, "episode", probes={here: "a probed view"})
    history, panorama = edited.prompt.rsplit("Step 3:", 1)
    assert "a corrected view" in history and "a probed view" not in history and "a probed view" in panorama
    assert edited_context(context, {}, "episode", probes={earlier: "a probed view"}).prompt == context.prompt
    decider = OverlapDecider()
    assert redecide(decider, context, {}, probes={here: "a probed view"}).after is not None
    with pytest.raises(ConfigError, match="no edited view is"):
        redecide(decider, context, {}, probes={earlier: "a probed view"})  # a probe of another step's view


def test_rerollout_without_edits_reproduces_the_recorded_episode(story):
    world, episode, k, recorded = story
    instr = world.dataset.episode("val_seen", "1_2")
    again = rollout(Simulator(world.dataset, world.captions), OverlapDecider(), *instr)
    context = step_context(world.dataset, instr[0], instr[1], again, len(again.steps), world.captions)
    result = rerollout_from(context, OverlapDecider())
    assert result.rollout.path == again.path
    assert [s.choice for s in result.rollout.steps] == [s.choice for s in again.steps]
    assert result.metrics == result.original_metrics


def test_rerollout_with_the_fix_succeeds_and_keeps_earlier_steps(story):
    world, episode, k, recorded = story
    context = step_context(world.dataset, episode, k, recorded, 1, world.captions)
    result = rerollout_from(context, OverlapDecider(), {world.corrupted_key: TRUE_TEXT})
    assert result.rollout.path == list(episode.path)
    assert result.success and not result.original_metrics.sr
    # from a later step: the kept steps are replayed, not re-decided
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    later = step_context(world.dataset, episode, k, oracle, 3, world.captions)
    resumed = rerollout_from(later, OverlapDecider())
    assert resumed.rollout.path[:3] == oracle.path[:3]
    assert [s.details.get("replayed") for s in resumed.rollout.steps[:2]] == [True, True]
    assert "replayed" not in resumed.rollout.steps[2].details


def test_occlusion_costs_n_plus_one_decisions_and_measures_support(synthetic_world):
    world = story_world(synthetic_world.dataset())
    episode, k = world.dataset.episode("val_seen", "1_0")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    context = step_context(world.dataset, episode, k, oracle, 2, world.captions)  # at a
    decider = OverlapDecider()
    result = occlusion(decider, context)
    assert decider.calls == len(context.view_keys()) + 1 == 4
    chosen = result.of_candidate(result.choice)
    assert chosen.caption == "walk to the stairs" and chosen.delta_logp < 0
    assert result.ranked()[0] == chosen
    others = [i for i in result.influences if i is not chosen]
    # rivals share no word with the instruction, exactly like the neutral text: no effect at all
    assert [i.delta_logp for i in others] == [pytest.approx(0.0)] * 2
    assert result.as_dict()["influences"][0]["candidates"] == list(result.influences[0].candidates)
    with pytest.raises(ConfigError, match="neutral"):
        occlusion(decider, context, neutral="  ")


def test_occlusion_of_an_edited_step_keeps_its_edits_in_every_occluded_decision(synthetic_world):
    """The studio explains a step as its cards show it (`edited_context` with the pending edits):
    every occluded re-decision must keep the edits of the views it does not occlude. They were
    re-read from the unedited captions, so occluding an unrelated caption undid the edit too and
    seemed to remove the edit's support, and the influences named the caption before the edit."""
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset), ShortestPathPolicy(dataset), episode, k)  # e, a, c, d
    context = step_context(dataset, episode, k, recorded, 3)  # at c
    edited, other = context.view_keys()[:2]
    for edits in (({edited: "climb the stairs"}, None), ({}, {edited: "climb the stairs"})):  # a correction, a probe
        shown = edited_context(context, edits[0], probes=edits[1])
        result = occlusion(OverlapDecider(), shown)
        assert result.choice == 0 and result.of_candidate(0).caption == "climb the stairs"
        rival = next(i for i in result.influences if i.key == other)  # shares no word with the instruction, as "a view"
        assert (rival.delta_logp, rival.choice_after) == (pytest.approx(0.0), 0)
        again, fresh = rerollout_from(shown, OverlapDecider()), rerollout_from(context, OverlapDecider(), edits[0], probes=edits[1])
        assert again.rollout == fresh.rollout  # a re-rollout from it keeps them too


def test_a_probe_in_a_rerollout_shows_on_its_own_step_alone(synthetic_world):
    """The episode e → a → e → stop: a probe of e's view of a at step 3 shows there (and so in
    what step 4's history remembers of step 3), not at step 1's visit to e, whose history text
    stays the data's; the re-rolled step 3 decides what `redecide` with that probe decides."""
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    key = ("synth01", "e", view_towards(dataset, "synth01", "e", "a"))
    original = dataset.captions.caption(*key).global_cap
    walk = ["a", "e", "a"]
    recorded = rollout(Simulator(dataset), ScriptedPolicy(walk), episode, k)
    assert recorded.path == ["e", "a", "e", "a"]
    context = step_context(dataset, episode, k, recorded, 3)
    policy = ScriptedPolicy(walk)
    result = rerollout_from(context, policy, probes={key: "a probed view"})
    assert [o.step for o in policy.seen] == [3, 4]  # steps 1-2 replayed
    at_three, at_four = policy.seen
    assert "a probed view" in [c.candidate.caption.global_cap for c in at_three.panorama.candidates]
    history_of_three = at_three.prompt.rsplit("Step 3:", 1)[0]
    assert "a probed view" not in history_of_three and original in history_of_three
    assert "a probed view" in at_four.prompt.rsplit("Step 4:", 1)[0]
    assert at_three.prompt == edited_context(context, {}, probes={key: "a probed view"}).prompt
    assert result.rollout.path == recorded.path
    # from step 1: the probe is step 1's; the visit at step 3 shows the data's caption
    first = ScriptedPolicy(walk)
    rerollout_from(step_context(dataset, episode, k, recorded, 1), first, probes={key: "a probed view"})
    captions_at = [[c.candidate.caption.global_cap for c in o.panorama.candidates] for o in first.seen]
    assert "a probed view" in captions_at[0] and "a probed view" not in captions_at[2]
    with pytest.raises(ConfigError, match="a probe edits that step's panorama only"):
        rerollout_from(step_context(dataset, episode, k, recorded, 2), ScriptedPolicy(walk), probes={key: "x y"})


def test_a_rerollout_keeps_the_step_cap_its_run_was_made_with(story):
    """Found reading the re-rollouts: a run of `eval --max-steps 2` was rolled out again from an
    edited step under the default cap (15) by the studio's re-run from here, blame and sweep, so
    the "after" metrics compared a walk of up to 15 decisions with one of at most 2."""
    world, episode, k = story[0], story[1], story[2]
    oracle = ShortestPathPolicy(world.dataset)
    capped = rollout(Simulator(world.dataset, world.captions), oracle, episode, k, max_steps=2)
    assert len(capped.steps) == 2 and len(episode.path) > 3  # the cap cut the walk short
    context = step_context(world.dataset, episode, k, capped, 1, world.captions, max_steps=2)
    assert context.max_steps == 2 and context.with_panorama(context.panorama).max_steps == 2
    again = rerollout_from(context, oracle)
    assert len(again.rollout.steps) == 2 and again.rollout.path == capped.path
    assert len(rerollout_from(context, oracle, max_steps=15).rollout.steps) > 2  # the cap, not the walk, stopped it
    edited = edited_context(context, {world.corrupted_key: TRUE_TEXT}, "episode")
    assert edited.max_steps == 2
