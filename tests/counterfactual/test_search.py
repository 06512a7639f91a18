"""Candidate edits, flip search, blame of one episode, batch blame and sweeps (overlap decider)."""

from __future__ import annotations

import pytest

from core.counterfactual import (
    NoFailuresError, NothingToBlameError, blame_episode, blame_run, candidate_edits, flip_search, parse_rules,
    step_context, sweep_run,
)
from core.counterfactual.blame import _rerolled
from core.counterfactual.edits import CandidateEdit
from core.counterfactual.rules import RewrittenCaptions
from core.counterfactual.truth import Corruption, MappingTruth
from core.errors import ConfigError, DataError, UnknownIdError
from core.eval import rollout, run_rollouts, score_rollouts
from core.policy import ShortestPathPolicy
from core.world import CaptionOverlay, Simulator
from tests.counterfactual.overlap_decider import OverlapDecider
from tests.counterfactual.scripted import ScriptedPolicy
from tests.counterfactual.world import TRUE_TEXT, story_world, view_towards


@pytest.fixture
def story(synthetic_world):
    world = story_world(synthetic_world.dataset())
    instructions = world.dataset.instructions("val_seen")
    rollouts = run_rollouts(world.dataset, instructions, OverlapDecider(), captions=world.captions)
    return world, instructions, rollouts


def test_edit_kinds_at_a_step_with_shared_views(story):
    world, _, _ = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    context = step_context(world.dataset, episode, k, oracle, 2, world.captions)  # at a: 3 distinct views
    edits = candidate_edits(context, rules=parse_rules(["stairs -> hallway", "drop-details"]))
    kinds = [e.kind for e in edits]
    assert kinds.count("neutralise") == 3 and kinds.count("swap") == 3 and kinds.count("restore") == 0
    assert [e.description for e in edits if e.kind == "rule"] == [
        "rule 'stairs -> hallway' on view 14: 'walk to the stairs' -> 'walk to the hallway'"]
    assert any(e.kind == "rewrite" and e.mapping()[e.keys()[0]] == "a hallway" for e in edits)  # truncate
    assert len({tuple(sorted(e.overrides)) for e in edits}) == len(edits)
    with pytest.raises(ConfigError, match="kinds"):
        candidate_edits(context, kinds=["restore", "teleport"])


def test_flip_search_finds_the_restore_and_a_truth_free_rule(story):
    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    context = step_context(world.dataset, episode, k, rollouts[0], 1, world.captions)
    decider = OverlapDecider()
    edits = candidate_edits(context, world.truth, parse_rules(["view -> stairs"]))
    assert [e.kind for e in edits] == ["restore", "neutralise", "rule", "rewrite"]
    assert edits[-1].description.startswith("room 'name stairs'")  # the caption names no room
    search = flip_search(decider, context, edits)
    assert decider.calls == 1 + len(edits)
    assert [o.fixed for o in search.outcomes] == [True, False, True, True]
    assert search.best.edit.kind == "restore"  # 3 shared words beat the rule's 1
    assert search.best_without_truth.edit.kind == "rule"  # ties with the rewrite: kind order decides
    assert search.best.p_teacher_after > search.best.p_teacher_before
    first = flip_search(OverlapDecider(), context, edits, stop_at_first=True)
    assert len(first.outcomes) == 1
    assert flip_search(OverlapDecider(), context, candidate_edits(context, kinds=["neutralise", "swap"])).best is None


def test_blame_of_the_story_failure(story):
    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    decider = OverlapDecider()
    blame = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], world.truth,
                          parse_rules(["view -> stairs"]), world.captions)
    assert blame.step == 1 and blame.fixable and blame.rerollout_success
    assert blame.blamed == (world.corrupted_key,) and blame.blame_source == "flip"
    assert blame.corrupted == (world.corrupted_key,) and blame.blamed_rooms == ("hallway",)
    data = blame.as_dict()
    assert data["best_edit"]["overrides"][0]["text"] == TRUE_TEXT
    assert data["rerollout"]["path"] == list(episode.path)
    success = world.dataset.episode("val_seen", "2_0")
    assert score_rollouts(world.dataset, "val_seen", [rollouts[3]])[0]["sr"] == 1.0
    with pytest.raises(NothingToBlameError, match="2_0"):
        blame_episode(world.dataset, decider, decider, *success, rollouts[3], captions=world.captions)


def test_blame_counts_only_views_that_read_a_wrong_caption(story):
    """A view the truth marks corrupted but that the run read with its true text (a run under
    restored captions, ``eval --true-captions``) is not a corrupted view of the step."""
    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    context = step_context(world.dataset, episode, k, rollouts[0], 1, world.captions)
    key = world.corrupted_key
    decider = OverlapDecider()
    blame = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], world.truth, captions=world.captions)
    assert blame.corrupted == (key,)
    read_true = MappingTruth({key: Corruption(key, "room_swap", context.caption_text(key), "a wrong text")}, world.truth.rooms)
    blame = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], read_true, captions=world.captions)
    assert blame.corrupted == () and blame.culprits == ()
    assert candidate_edits(context, read_true, kinds=["restore"]) == []


def test_blame_of_a_step_the_decider_no_longer_gets_wrong_tries_no_fix(story):
    """Re-run under other captions the first wrong step takes the teacher's choice (the recorded
    choice is not reproduced): every edit would "fix" it, so none is tried and none is best."""
    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    restored = CaptionOverlay(world.captions, {world.corrupted_key: TRUE_TEXT})
    decider = OverlapDecider()
    blame = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], world.truth,
                          parse_rules(["view -> stairs"]), restored)
    assert not blame.reproduced and not blame.fixable and blame.search.outcomes == ()
    assert blame.search.best is None and blame.rerollout is None and blame.as_dict()["best_edit"] is None
    assert decider.calls == 1 + len(blame.context.view_keys())  # the decision and its occlusions only
    assert blame.corrupted == ()  # the corrupted view reads its true text here
    # nothing is blamed: the occlusion of the (right) choice ranks the captions that support it, and
    # blaming its top one counted a helpful caption in the ledger's precision and the top words
    assert blame.blamed == () and blame.blamed_rooms == () and blame.blamed_words() == []


def test_batch_blame_summary_and_ledger_scores(story):
    world, _, rollouts = story
    decider = OverlapDecider()
    report = blame_run(world.dataset, "val_seen", rollouts, decider, decider, world.truth,
                       parse_rules(["view -> stairs"]), world.captions)
    failed = [r.instr_id for r in rollouts if r.path[-1] != "c" and r.instr_id.startswith("1_")]
    assert report.failures == len(failed) == 3  # path 1 fails for all three instructions; path 2 succeeds
    summary = report.summary()
    # 1_0 ("Walk north and climb the stairs.") is fixed by the true caption; 1_2 ("Climb past the
    # hallway.") by the generic rewrite naming the instruction's room ("a hallway"), though its
    # re-rollout then loops back; "Go up." names nothing, so its blame falls back to occlusion
    assert summary["blamed"] == 3 and summary["fixable_share"] == pytest.approx(2 / 3)
    assert summary["fix_kinds"] == {"restore": 1, "rewrite": 1} and summary["rerollout_success"] == 1
    assert [b.blame_source for b in report.blames] == ["flip", "occlusion", "flip"]
    assert [b.blame_basis for b in report.blames] == ["rule", "occlusion", "rewrite"]  # 1_0: restore reads truth; the rule fixes it too
    ledger = summary["ledger"]
    assert ledger["corrupted_views"] == 3 and ledger["precision"] == 1.0 and ledger["recall"] == 1.0
    assert ledger["by_basis"] == {basis: {"hits": 1, "blamed_views": 1, "precision": 1.0}
                                  for basis in ("occlusion", "rewrite", "rule")}
    # only 1_0's corrupted caption, restored alone, gives the teacher's choice: the one culprit, blamed
    assert [len(b.culprits) for b in report.blames] == [1, 0, 0]
    culprits = ledger["culprits"]
    assert (culprits["steps"], culprits["views"], culprits["hits"], culprits["recall"], culprits["precision"]) == (1, 1, 1, 1.0, 1.0)
    assert culprits["base_rate"] == pytest.approx(1 / len(report.blames[0].context.view_keys()))
    assert dict(summary["top_rooms"]) == {"hallway": 3}
    limited = blame_run(world.dataset, "val_seen", rollouts, decider, None, limit=1, captions=world.captions)
    assert len(limited.blames) == 1 and limited.blames[0].rerollout is None and "ledger" not in limited.summary()


def test_batch_blame_bad_runs(story, r2r_dataset):
    world, instructions, rollouts = story
    oracle = run_rollouts(world.dataset, instructions, ShortestPathPolicy(world.dataset), captions=world.captions)
    with pytest.raises(NoFailuresError, match="no failed episode among the 6 rollouts"):
        blame_run(world.dataset, "val_seen", oracle, OverlapDecider(), None)
    with pytest.raises(UnknownIdError):
        blame_run(world.dataset, "train", rollouts, OverlapDecider(), None)  # instr_ids of another split
    foreign = run_rollouts(r2r_dataset, r2r_dataset.instructions("val_seen")[:1], OverlapDecider())
    foreign[0].instr_id = "1_0"
    with pytest.raises(DataError, match="a run of another dataset"):
        blame_run(world.dataset, "val_seen", foreign, OverlapDecider(), None)


def test_sweep_counts_flips_and_rerolls_under_the_rules(story):
    world, instructions, rollouts = story
    rules = parse_rules(["view -> stairs"])
    report = sweep_run(world.dataset, "val_seen", rollouts, OverlapDecider(), rules, OverlapDecider(), world.captions)
    fresh = run_rollouts(world.dataset, instructions, OverlapDecider(), captions=RewrittenCaptions(world.captions, rules))
    assert [list(e.path_after) for e in report.episodes] == [r.path for r in fresh]
    slices = report.slices()
    assert list(slices)[0] == "all" and slices["all"]["episodes"] == 6
    assert slices["all"]["after"] == score_rollouts(world.dataset, "val_seen", fresh)[0]
    assert slices["outcome=failure"]["episodes"] == 3
    first = report.episodes[0]
    assert first.flips[:1] == (1,)  # at e the rule gives the caption a shared word: move instead of stop
    assert slices["all"]["flips"] == sum(len(e.flips) for e in report.episodes) > 0
    with pytest.raises(ConfigError, match="at least one rule"):
        sweep_run(world.dataset, "val_seen", rollouts, OverlapDecider(), [])


def test_room_and_object_mentions():
    from core.counterfactual.edits import object_mentions, room_mentions

    assert object_mentions("Walk past the couches, then stop at the Fire Place by the door.") == ["couch", "fire place", "door"]
    assert room_mentions("Leave the living room for the hallway, not the room.") == ["living room", "hallway"]
    assert object_mentions("a bedroom with a bed") == ["bed"]  # "bedroom" is not a bed


def test_blame_reads_the_deciders_prompt_layout_when_given_none(story):
    """A decider that carries the layout it was trained with (an LM policy's ``prompt_options``)
    is blamed on prompts of that layout unless the caller names one (the CLI and the
    studio pass the run's)."""
    from core.prompting.template import PromptOptions

    world, _, rollouts = story
    decider = OverlapDecider()
    decider.prompt_options = PromptOptions(object_details=True)
    episode, k = world.dataset.episode("val_seen", "1_0")
    blame = blame_episode(world.dataset, decider, None, episode, k, rollouts[0], captions=world.captions)
    assert blame.context.options == decider.prompt_options
    named = blame_episode(world.dataset, decider, None, episode, k, rollouts[0], captions=world.captions, options=PromptOptions())
    assert named.context.options == PromptOptions()


#: the scripted walk e → a → e → a of instruction 1_0 (it comes back to e at step 3)
REVISIT = ["a", "e", "a"]


def _revisiting_walk(world, step: int):
    """(the context of ``step`` of the `REVISIT` walk, the key of e's view of a)."""
    dataset = world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    recorded = rollout(Simulator(dataset), ScriptedPolicy(REVISIT), episode, k)
    return step_context(dataset, episode, k, recorded, step), ("synth01", "e", view_towards(dataset, "synth01", "e", "a"))


def test_blame_re_rolls_a_correction_everywhere_and_a_probe_at_its_step_alone(synthetic_world):
    """The walk e → a → e → a, re-rolled from step 1: a caption-like fix of e's view of a is seen
    again at step 3 (a correction), a neutral caption only at step 1 (a probe), as the studio's
    apply-fix makes them."""
    context, key = _revisiting_walk(synthetic_world, 1)
    for kind, seen_again in (("rule", True), ("neutralise", False)):
        policy = ScriptedPolicy(REVISIT)
        _rerolled(context, policy, CandidateEdit(kind, ((key, "a fixed view"),), kind))
        shown = [[c.candidate.caption.global_cap for c in o.panorama.candidates] for o in policy.seen]
        assert "a fixed view" in shown[0] and ("a fixed view" in shown[2]) is seen_again, kind


class _PromptRecorder(OverlapDecider):
    """The overlap decider, keeping every prompt it was asked to decide."""

    def __init__(self):
        super().__init__()
        self.prompts = []

    def decide(self, prompt, panorama):
        self.prompts.append(prompt)
        return super().decide(prompt, panorama)


def test_flip_search_decides_a_probe_kind_on_the_prompt_blame_re_rolls_at_a_revisited_step(synthetic_world):
    """The walk e → a → e → a, searched at step 3 (back at e): a neutral caption of e's view of a
    is a probe of step 3 alone (`_rerolled`, the studio's apply-fix), so the search must decide it
    on step 3's panorama with the history as recorded, the prompt the re-rollout shows at step 3;
    a rule (a correction) changes the history's step 1 too."""
    context, key = _revisiting_walk(synthetic_world, 3)
    for kind in ("neutralise", "rule"):
        edit = CandidateEdit(kind, ((key, "a fixed view"),), kind)
        decider, policy = _PromptRecorder(), ScriptedPolicy(REVISIT)
        flip_search(decider, context, [edit])
        _rerolled(context, policy, edit)
        assert decider.prompts[-1] == policy.seen[0].prompt, kind
        assert ("a fixed view" in policy.seen[0].prompt.split("Step 3:", 1)[0]) is (kind == "rule")


def test_a_rewrite_puts_the_article_its_new_word_takes(synthetic_world):
    """A room or object the instruction names written into a caption takes "an" before a vowel: the
    rewrite made "a office with a sink" and "a kitchen with a oven" (a blame fix proposed as a
    caption correction carried that into the corrected captions), where the world writes "an office"."""
    episodes = synthetic_world.load("annotations/R2R_val_seen.json")
    episodes[0]["instructions"][0] = "Walk into the office and stop by the oven."
    synthetic_world.save("annotations/R2R_val_seen.json", episodes)
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("val_seen", "1_0")
    key = ("synth01", "e", view_towards(dataset, "synth01", "e", "a"))
    captions = CaptionOverlay(dataset.captions, {key: "a kitchen with a sink"})
    oracle = rollout(Simulator(dataset, captions), ShortestPathPolicy(dataset), episode, k)
    context = step_context(dataset, episode, k, oracle, 1, captions)
    texts = {e.mapping()[key] for e in candidate_edits(context, kinds=["rewrite"]) if key in e.mapping()}
    assert {"an office with a sink", "a kitchen with an oven"} <= texts
    assert not any(" a office" in f" {t}" or " a oven" in f" {t}" for t in texts)


def test_a_rewrite_longer_than_a_caption_may_be_is_no_candidate_edit(story):
    """A rule under the rule limit can still lengthen a caption past `MAX_CAPTION_CHARS` (it
    replaces every match): no studio edit, caption file or import can hold that text, so the flip
    search does not offer it as a fix (before, it could be blame's best fix, which `blame
    --propose` and the studio's apply-fix then refused whole, naming no view)."""
    from core.world.captions import MAX_CAPTION_CHARS

    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    captions = CaptionOverlay(world.captions, {world.corrupted_key: "a view of a view of a view"})
    context = step_context(world.dataset, episode, k, rollouts[0], 1, captions)
    long = "stairs " + "and more stairs " * 12  # a 199-character rule: three matches make a 611-character caption
    rules = parse_rules([f"view -> {long.strip()}", "view -> stairs"])
    edits = candidate_edits(context, world.truth, rules, kinds=["rule"])
    assert [e.description for e in edits] == [
        f"rule 'view -> stairs' on view {world.corrupted_key[2]}: 'a view of a view of a view' -> 'a stairs of a stairs of a stairs'"]
    assert all(len(text) <= MAX_CAPTION_CHARS for e in edits for _, text in e.overrides)


def test_the_summary_splits_failures_fixed_by_a_caption_correction_from_those_only_a_probe_fixes(story):
    """A failure only a swap (two views' captions exchanged) or a neutral caption fixes is no "one
    caption edit" fix: the summary counts it apart, and says which kinds fix how many failures.
    Here 1_0 goes wrong at a, where another view reads more of the instruction than the teacher's
    (a swap or its neutral caption fixes it, no correction does); 1_2 a room rewrite fixes."""
    from app.commands.blame import summary_text

    world, _, _ = story
    dataset = world.dataset
    other = next(n for n in dataset.graph("synth01").neighbours("a") if n not in ("c", "e"))
    lure = ("synth01", "a", view_towards(dataset, "synth01", "a", other))
    captions = CaptionOverlay(world.captions, {lure: "walk north then climb stairs", world.corrupted_key: "walk somewhere"})
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), OverlapDecider(), captions=captions)
    decider = OverlapDecider()
    summary = blame_run(dataset, "val_seen", rollouts, decider, decider, world.truth, (), captions).summary()
    assert summary["fixable"] == 2 and summary["fix_kinds"] == {"swap": 1, "rewrite": 1}
    assert (summary["fixable_by_correction"], summary["fixable_only_by_probe"]) == (1, 1)
    assert summary["fixable_by_correction_share"] == pytest.approx(1 / 3)
    assert summary["fixable_by_kind"] == {"neutralise": 1, "swap": 1, "rewrite": 1}
    text = summary_text(1, 1, summary)
    assert "fixable by one caption edit" not in text
    assert ("  fixable by one edit at the first wrong step (a caption correction, a neutral caption or a swap of two "
            "views' captions): 2 (66.7%); by correcting one caption (restore, rule or rewrite): 1 (33.3%); only by a "
            "neutral caption or a swap: 1; failures fixed by each kind: neutralise 1, swap 1, rewrite 1; without ground "
            "truth: 2 (66.7%)") in text.split("\n")
    assert "best fix by kind: swap 1, rewrite 1" in text


def test_the_summary_text_says_what_its_shares_are_of_and_which_failures_were_not_reproduced(story):
    """Blamed under other captions than the run's (1_0's corrupted caption restored), 1_0's first
    wrong step takes the teacher's choice: no edit is tried and it counts as not fixable. The
    summary counted it (``not_reproduced``) but its text never said so, nor that its shares are of
    the blamed failures, not of all failures (``--limit``)."""
    from app.commands.blame import summary_text

    world, _, rollouts = story
    restored = CaptionOverlay(world.captions, {world.corrupted_key: TRUE_TEXT})
    decider = OverlapDecider()
    summary = blame_run(world.dataset, "val_seen", rollouts, decider, decider, world.truth, (), restored, limit=2).summary()
    assert (summary["failures"], summary["blamed"], summary["not_reproduced"]) == (3, 2, 1)
    first, second = summary_text(4, 5, summary).split("\n")[:2]
    assert first == "blame of run 4 (report 5): 2 of 3 failure(s) blamed (1 not blamed (--limit); shares below are of the 2 blamed)"
    assert summary["not_reproduced_teacher"] == 1
    assert second == ("  not reproduced: 1 of the 2: re-decided unedited, the first wrong step no longer makes the run's "
                      "choice (not the run's model, decode mode or captions?); 1 now take(s) the teacher's choice: no edit "
                      "was tried, each counts as not fixable")
    other = summary_text(4, 5, {**summary, "not_reproduced": 2, "not_reproduced_teacher": 1}).split("\n")[1]
    assert other.endswith("1 now take(s) the teacher's choice: no edit was tried, each counts as not fixable; "
                          "1 now make(s) another wrong choice, searched as any failure")
    stored_before = {k: v for k, v in summary.items() if k != "not_reproduced_teacher"}
    assert summary_text(4, 5, stored_before).split("\n")[1].endswith("(not the run's model, decode mode or captions?)")
    whole = summary_text(4, 5, {**summary, "failures": 2, "not_reproduced": 0}).split("\n")
    assert whole[0].endswith("2 of 2 failure(s) blamed (shares below are of the 2 blamed)") and "not reproduced" not in whole[1]


def test_the_studio_s_blame_of_a_step_not_reproduced_says_so_not_that_no_edit_fixes_it(story):
    """Re-decided under other captions than the run's, 1_0's first wrong step takes the teacher's
    choice: the studio's blame read 'the model chose #0, the teacher #0' then 'no single caption edit
    tried here makes the teacher's choice win', though none was tried (the step is not wrong now)."""
    from app.studio.views import blame_summary

    world, _, rollouts = story
    episode, k = world.dataset.episode("val_seen", "1_0")
    restored = CaptionOverlay(world.captions, {world.corrupted_key: TRUE_TEXT})
    decider = OverlapDecider()
    data = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], world.truth, captions=restored).as_dict()
    assert data["reproduced"] is False and data["choice"] == data["teacher_choice"] == 0
    lines = blame_summary(data).removesuffix("</div>").split("<br>")
    assert lines[1] == ("the run recorded Stop: re-decided now the model chooses #0 (not the run's model, decode mode or "
                        "captions?), the teacher's choice: the step is not wrong now, so no edit was tried")
    assert "no single caption edit tried here" not in blame_summary(data)
    fixed = blame_episode(world.dataset, decider, decider, episode, k, rollouts[0], world.truth, captions=world.captions)
    assert fixed.reproduced and "re-decided now" not in blame_summary(fixed.as_dict())


def test_the_ledger_scores_only_the_reproduced_blames_and_says_how_many_it_left_out(story):
    """Re-decided under captions where 1_0's corrupted view reads another wrong text that shares
    the instruction's words ("walk north somewhere"), 1_0's first wrong step takes the teacher's
    choice: not reproduced, nothing blamed, yet it still shows that corrupted view. The ledger
    counted its views and corrupted view all the same, so recall (hits / corrupted views), the base
    rate (corrupted / all views) and the steps with a corruption were pulled down by a step where
    blame rightly names nothing. Now the ledger (and its culprits) scores the reproduced blames only
    and says how many it left out."""
    from app.commands.blame import summary_text

    world, _, rollouts = story
    lured = CaptionOverlay(world.captions, {world.corrupted_key: "walk north somewhere"})
    decider = OverlapDecider()
    report = blame_run(world.dataset, "val_seen", rollouts, decider, decider, world.truth, (), lured)
    first = report.blames[0]
    assert not first.reproduced and first.blamed == () and first.corrupted == (world.corrupted_key,)
    kept = [b for b in report.blames if b.reproduced]
    assert len(kept) == 2 and all(b.corrupted == (world.corrupted_key,) for b in kept)
    ledger = report.summary()["ledger"]
    hits = sum(len(set(b.blamed) & set(b.corrupted)) for b in kept)
    assert hits == 2  # both reproduced steps blame the corrupted view
    assert ledger["recall"] == 1.0  # was 2 / 3: 1_0's corrupted view counted, where nothing is blamed
    assert ledger["base_rate"] == pytest.approx(2 / sum(len(b.context.view_keys()) for b in kept))
    assert (ledger["corrupted_views"], ledger["steps_with_corruption"], ledger["hits"]) == (2, 2, 2)
    assert (ledger["scored_blames"], ledger["left_out_not_reproduced"], ledger["left_out_corrupted_views"]) == (2, 1, 1)
    lines = summary_text(1, 1, report.summary()).split("\n")
    ledger_line = next(line for line in lines if line.startswith("  ledger"))
    assert ledger_line.startswith("  ledger (the 2 reproduced blamed failure(s); 1 not reproduced left out, showing 1 "
                                  "corrupted view(s): blame there explains another decision than the run's): precision "
                                  "100.0% (a caption picked at random: ")
    assert ", recall 100.0% (2 of 2 blamed view(s) truly corrupted" in ledger_line
    assert "left out" not in summary_text(1, 1, {**report.summary(), "ledger": {**ledger, "left_out_not_reproduced": 0}})
    lured_all = blame_run(world.dataset, "val_seen", rollouts, decider, decider, world.truth, (), lured, limit=1).summary()
    assert ("  ledger (the 0 reproduced blamed failure(s); 1 not reproduced left out, showing 1 corrupted view(s): blame "
            "there explains another decision than the run's): no reproduced first wrong step blamed shows a caption the "
            "ledger marks wrong") in summary_text(1, 1, lured_all)
