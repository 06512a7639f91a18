"""The KV-cached decision engine against plain full-sequence forward passes and HF `generate`.

Models: tiny `LlamaForCausalLM`s built from a config with a tokenizer trained in-process
(tests/lm_fixtures.py); prompts: the exact LangNav prompts of the synthetic world.
"""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from core.policy.engine import ContextError, DecisionEngine  # noqa: E402
from core.policy.lm import LMPolicy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402

TOLERANCE = 1e-4


def plain_logp(model, engine, prompt_ids, answer):
    """Sum log p(answer + EOS | prompt) from one uncached forward pass over prompt + answer."""
    continuation = engine.answer_ids(answer)
    with torch.no_grad():
        logits = model(input_ids=torch.tensor([list(prompt_ids) + continuation])).logits[0]
    logp = torch.log_softmax(logits.float(), dim=-1)
    start = len(prompt_ids) - 1
    return sum(float(logp[start + j, t]) for j, t in enumerate(continuation)), len(continuation)


def plain_greedy(model, tokenizer, prompt_ids, max_new_tokens=100):
    """HF greedy generation, cut like the engine: at EOS or after the first newline."""
    with torch.no_grad():
        out = model.generate(torch.tensor([list(prompt_ids)]), max_new_tokens=max_new_tokens, do_sample=False,
                             eos_token_id=tokenizer.eos_token_id, pad_token_id=tokenizer.pad_token_id)
    tokens = out[0, len(prompt_ids):].tolist()
    kept = []
    for token in tokens:
        if token == tokenizer.eos_token_id:
            break
        kept.append(token)
        if "\n" in tokenizer.decode([token]):
            break
    return tokenizer.decode(kept, skip_special_tokens=True)


def episode_prompts():
    """The step prompts (and answers offered) of every teacher demonstration, grouped by instr."""
    groups = {}
    for record in lm_fixtures.records():
        groups.setdefault(record.instr_id, []).append(record)
    return list(groups.values())


ANSWERS = ["a hallway with a door", "a view 12", "a view", "a hallway with a door", "e view 15", STOP_ANSWER]


@pytest.mark.parametrize("which", ["untrained", "trained"])
def test_scores_equal_plain_forward_passes_across_the_steps_of_episodes(which):
    model = lm_fixtures.untrained(seed=1) if which == "untrained" else lm_fixtures.trained()
    tokenizer = lm_fixtures.tokenizer()
    engine = DecisionEngine(model, tokenizer)
    for run in episode_prompts()[:4]:
        for record in run:
            result = engine.evaluate(record.prompt, ANSWERS + [record.answer])
            ids = engine.encode_prompt(record.prompt)
            for answer, (logp, n) in zip(ANSWERS + [record.answer], result.logps):
                expected, count = plain_logp(model, engine, ids, answer)
                assert n == count
                assert abs(logp - expected) < TOLERANCE, (answer, logp, expected)
            assert result.greedy_text == plain_greedy(model, tokenizer, ids)


def test_each_step_computes_only_its_new_tokens():
    engine = DecisionEngine(lm_fixtures.untrained(), lm_fixtures.tokenizer())
    run = max(episode_prompts(), key=len)
    assert len(run) >= 3
    previous = None
    for record in run:
        result = engine.evaluate(record.prompt, [record.answer, STOP_ANSWER], greedy=False)
        ids = engine.encode_prompt(record.prompt)
        if previous is None:
            assert result.computed_tokens == len(ids)
        else:
            shared = next(i for i, (a, b) in enumerate(zip(previous + [None], ids)) if a != b)
            assert shared == len(previous)  # the prompt only grew
            assert result.computed_tokens == len(ids) - len(previous)
        continuations = [engine.answer_ids(a) for a in (record.answer, STOP_ANSWER)]
        prefixes = {tuple(c[:k]) for c in continuations for k in range(1, len(c))}
        assert result.trie_nodes == len(prefixes)  # shared answer prefixes are computed once
        previous = ids


def test_redecision_after_an_edit_recomputes_from_the_first_changed_token():
    model, tokenizer = lm_fixtures.untrained(seed=2), lm_fixtures.tokenizer()
    engine = DecisionEngine(model, tokenizer)
    record = max(episode_prompts(), key=len)[-1]
    engine.evaluate(record.prompt, [STOP_ANSWER])
    original = engine.encode_prompt(record.prompt)
    cut = record.prompt.index("### Trajectory:") + 30
    edited = record.prompt[:cut] + "a freshly edited caption" + record.prompt[cut:]
    result = engine.evaluate(edited, [record.answer, STOP_ANSWER])
    ids = engine.encode_prompt(edited)
    first_change = next(i for i, (a, b) in enumerate(zip(original, ids)) if a != b)
    assert result.computed_tokens == len(ids) - first_change
    for answer, (logp, _) in zip([record.answer, STOP_ANSWER], result.logps):
        assert abs(logp - plain_logp(model, engine, ids, answer)[0]) < TOLERANCE
    # deciding the very same prompt again reuses everything but the last token
    assert engine.evaluate(edited, [STOP_ANSWER]).computed_tokens == 1


def test_truncation_rule_keeps_head_and_recent_tokens_and_is_reported():
    tokenizer = lm_fixtures.tokenizer()
    record = max(episode_prompts(), key=len)[-1]
    model = lm_fixtures.untrained(seed=3)
    full = DecisionEngine(model, tokenizer).encode_prompt(record.prompt)
    head = len(DecisionEngine(model, tokenizer).encode_prompt(record.prompt[: record.prompt.index("### Trajectory:\n") + 16]))
    context = len(full) + 20 - 60  # 60 tokens too many with a 20-token reserve
    model.config.max_position_embeddings = context
    engine = DecisionEngine(model, tokenizer, max_new_tokens=20)
    result = engine.evaluate(record.prompt, [STOP_ANSWER])
    assert result.truncated_tokens == 60
    kept = full[:head] + full[head + 60:]
    assert result.prompt_tokens == len(kept) == context - 20
    assert abs(result.logps[0][0] - plain_logp(model, engine, kept, STOP_ANSWER)[0]) < TOLERANCE
    decision = LMPolicy(model, tokenizer, max_new_tokens=20).decide(record.prompt, _panorama_of(record))
    assert decision.truncated_tokens == 60 and decision.as_dict()["truncated_tokens"] == 60
    model.config.max_position_embeddings = head + 10
    with pytest.raises(ContextError, match=rf"does not fit the model's context of {head + 10} tokens: the head and instruction "
                                           rf"alone take {head} and 20 more are reserved for the answer \({head + 20} > {head + 10}\)"):
        DecisionEngine(model, tokenizer, max_new_tokens=20).evaluate(record.prompt, [STOP_ANSWER])
    huge = "a kitchen " * 200  # an option longer than the answer budget takes the reserve: the error names it
    with pytest.raises(ContextError, match=r"more are reserved for the longest option, the caption 'a kitchen a kitchen a "
                                           r"kitchen a kitchen '… \(\d+ tokens\) .*or a shorter caption"):
        DecisionEngine(model, tokenizer, max_new_tokens=20).evaluate(record.prompt, [huge, STOP_ANSWER])


def test_an_instruction_holding_the_trajectory_marker_does_not_move_the_kept_head():
    tokenizer = lm_fixtures.tokenizer()
    record = max(episode_prompts(), key=len)[-1]
    marker = "\n\n### Trajectory:\nStep 1:\n\n"  # the template's own text, written by a user
    at = record.prompt.index("### Instruction:\n") + len("### Instruction:\n")
    prompt = record.prompt[:at] + "Go left." + marker + "Then walk to the far door and stop." + record.prompt[at:]
    model = lm_fixtures.untrained(seed=3)
    full = DecisionEngine(model, tokenizer).encode_prompt(prompt)
    head_text = prompt[: prompt.rindex("### Trajectory:\n") + 16]  # the marker after the whole instruction
    assert "Then walk to the far door and stop." in head_text
    head = len(DecisionEngine(model, tokenizer).encode_prompt(head_text))
    model.config.max_position_embeddings = len(full) + 20 - 60  # 60 tokens too many with a 20-token reserve
    engine = DecisionEngine(model, tokenizer, max_new_tokens=20)
    result = engine.evaluate(prompt, [STOP_ANSWER])
    kept = full[:head] + full[head + 60:]  # the whole instruction kept, the oldest trajectory tokens dropped
    assert engine.fit(prompt, full, 20) == (kept, 60)
    assert result.truncated_tokens == 60 and result.prompt_tokens == len(kept)
    assert abs(result.logps[0][0] - plain_logp(model, engine, kept, STOP_ANSWER)[0]) < TOLERANCE


def test_a_prompt_that_cannot_fit_names_the_model_and_the_step(synthetic_world):
    from core.eval import run_rollouts

    model, tokenizer = lm_fixtures.untrained(), lm_fixtures.tokenizer()
    model.config.max_position_embeddings = 24
    dataset = synthetic_world.dataset()
    policy = LMPolicy(model, tokenizer, max_new_tokens=4, model_dir="models/tiny-ctx")
    with pytest.raises(ContextError, match=r"^models/tiny-ctx: 1_0 step 1: prompt of \d+ tokens does not fit"):
        run_rollouts(dataset, dataset.instructions("val_seen")[:1], policy)


def _panorama_of(record):
    """The panorama of a demonstration step, rebuilt by following the teacher."""
    from core.prompting.template import build_panorama
    from core.world import Simulator
    from core.world.teacher import teacher_choice

    dataset = lm_fixtures.world().dataset()
    episode, k = dataset.episode(record.split, record.instr_id)
    simulator = Simulator(dataset)
    state = simulator.reset(episode, k)
    for _ in range(record.step - 1):
        candidates = simulator.candidates()
        state = simulator.step(teacher_choice(dataset.graph(episode.scan), state.viewpoint, episode.goal,
                                              [c.viewpoint for c in candidates]))
    return build_panorama(state.view, simulator.candidates())


def test_decision_readings_probabilities_and_json():
    policy = LMPolicy(lm_fixtures.trained(), lm_fixtures.tokenizer(), decode="score")
    for run in episode_prompts():
        for record in run:
            panorama = _panorama_of(record)
            decision = policy.decide(record.prompt, panorama)
            assert len(decision.scores) == len(panorama.candidates) + 1
            assert [s.index for s in decision.scores] == list(range(len(panorama.candidates))) + [None]
            assert decision.scores[-1].answer == STOP_ANSWER
            assert abs(sum(s.probability for s in decision.scores) - 1) < 1e-9
            best = max(decision.scores, key=lambda s: s.logp_sum)
            assert decision.scored_choice == best.index == decision.choice
            runner = decision.runner_up
            assert runner.answer != best.answer and all(s.answer == best.answer or s.probability <= runner.probability
                                                        for s in decision.scores)
            assert decision.margin == pytest.approx(decision.text_probability(best.answer) - decision.text_probability(runner.answer))
            for s in decision.scores:
                assert s.logp_mean == pytest.approx(s.logp_sum / s.n_tokens)
            greedy = policy.decide(record.prompt, panorama, mode="greedy")
            assert greedy.choice == greedy.greedy_parse.candidate
            json.dumps(decision.as_dict())


def test_a_mode_that_is_no_decode_mode_is_refused_before_the_model_runs():
    """`decide(mode=...)` checks the mode first: a typo cost a whole decision (minutes on a 7B
    model) before its refusal. No forward pass runs before the `ConfigError`; an empty mode is a
    typo too, not the policy's own mode."""
    from core.errors import ConfigError

    model = lm_fixtures.untrained(seed=1)
    policy = LMPolicy(model, lm_fixtures.tokenizer(), max_new_tokens=4)
    record = episode_prompts()[0][0]
    panorama = _panorama_of(record)
    passes = []
    hook = model.register_forward_hook(lambda *_: passes.append(1))
    try:
        for typo in ("scored", ""):
            with pytest.raises(ConfigError, match="decode"):
                policy.decide(record.prompt, panorama, mode=typo)
            assert passes == [], typo
        assert policy.decide(record.prompt, panorama, mode="score").mode == "score" and passes
    finally:
        hook.remove()


def test_a_fresh_policy_decides_as_a_newly_made_one_whatever_its_source_decided_before():
    """`LMPolicy.fresh` (the loop loads each model once and evaluates several arms with it): the
    same model and tokenizer, a new engine, so its decisions equal, exactly, those of a policy made
    anew over them — not those of an engine warmed by other prompts and answers."""
    model, tokenizer = lm_fixtures.trained(), lm_fixtures.tokenizer()
    warm = LMPolicy(model, tokenizer, decode="greedy", max_new_tokens=20)
    first, *others = episode_prompts()
    for record in first:
        warm.decide(record.prompt, _panorama_of(record))
    held = list(warm.engine._ids)
    fresh = warm.fresh()
    assert fresh.model is warm.model and fresh.engine is not warm.engine and not fresh.engine._ids
    assert warm.engine._ids == held and fresh.decode == "greedy" and fresh.engine.max_new_tokens == 20
    new = LMPolicy(model, tokenizer, decode="greedy", max_new_tokens=20)
    for record in [r for run in others for r in run]:
        panorama = _panorama_of(record)
        assert fresh.decide(record.prompt, panorama).as_dict() == new.decide(record.prompt, panorama).as_dict()


def plain_next_logits(model, ids):
    with torch.no_grad():
        return torch.log_softmax(model(input_ids=torch.tensor([list(ids)])).logits[0].float(), dim=-1)


def test_draft_verification_equals_plain_passes_whatever_the_cache_holds():
    """`_verify` (speculative greedy decoding off the trie) returns the next-token logits after
    the generated tokens and after each draft token, equal to a plain pass, both when the cache
    already holds a longer wrong draft (cropped) and when it holds a right one (reused)."""
    model, tokenizer = lm_fixtures.trained(), lm_fixtures.tokenizer()
    engine = DecisionEngine(model, tokenizer)
    record = episode_prompts()[0][-1]
    engine.evaluate(record.prompt, [STOP_ANSWER], greedy=False)
    ids = engine.encode_prompt(record.prompt)
    length = len(ids)
    cases = [([11], [12, 13, 14]), ([11, 12], [20, 21]), ([11, 12, 20, 21, 5], []), ([30], [31])]
    for generated, draft in cases:
        rows = torch.log_softmax(engine._verify(generated, length, draft), dim=-1)
        full = plain_next_logits(model, ids + generated + draft)
        expected = full[length + len(generated) - 1:]
        assert rows.shape == expected.shape
        assert float((rows - expected).abs().max()) < TOLERANCE
        assert engine._ids == ids + generated + draft
        assert engine._cache.get_seq_length() == len(engine._ids)


def test_drafts_copy_what_followed_the_latest_match_up_to_a_newline():
    engine = DecisionEngine(lm_fixtures.untrained(), lm_fixtures.tokenizer())
    newline = engine._encode("\n")[-1]
    prompt = [5, 6, 7, 8, newline, 9, 5, 6, 10, 11, newline, 12, 13]
    engine._ids = list(prompt)
    assert engine._draft([5, 6], len(prompt)) == [10, 11, newline]  # latest occurrence of the 2-gram
    assert engine._draft([99, 6, 7], len(prompt)) == [8, newline]  # longest suffix that occurs
    assert engine._draft([42], len(prompt)) == []
    assert engine._draft([5, 6], len(prompt), most=1) == [10]


def test_drafts_prefer_earlier_off_option_answers():
    engine = DecisionEngine(lm_fixtures.untrained(), lm_fixtures.tokenizer())
    prompt = [5, 6, 7, 8, 9]
    engine._ids = list(prompt)
    engine._remember([40, 6, 41, 42, engine.eos_id])
    assert engine._draft([6], len(prompt)) == [41, 42, engine.eos_id]  # the earlier answer, not the prompt's 6 → 7
    assert engine._draft([40, 6, 41], len(prompt)) == [42, engine.eos_id]
    assert engine._draft([7], len(prompt)) == [8, 9]  # unknown to the answers: the prompt


def test_a_greedy_answer_ends_at_every_end_token_the_generation_config_names():
    """An instruct model's generation_config.json names several end tokens (end of turn, end of
    text): ``generate`` stops at any of them, and so must the engine's greedy reading."""
    import copy

    model, tokenizer = copy.deepcopy(lm_fixtures.trained()), lm_fixtures.tokenizer()  # the shared model stays as it is
    eos, record = tokenizer.eos_token_id, lm_fixtures.records()[0]
    ids = DecisionEngine(model, tokenizer).encode_prompt(record.prompt)

    def generated(**stop):
        with torch.no_grad():
            out = model.generate(torch.tensor([ids]), max_new_tokens=4, do_sample=False, pad_token_id=tokenizer.pad_token_id, **stop)
        return out[0, len(ids):].tolist()

    free = generated(eos_token_id=eos)
    assert len(free) >= 3 and eos not in free[:2] and "\n" not in tokenizer.decode(free[:2])  # two plain tokens first
    model.generation_config.eos_token_id = [eos, free[1]]  # its second token ends an answer now
    assert generated() == free[:2]  # generate stops there (writing the end token)
    result = DecisionEngine(model, tokenizer).evaluate(record.prompt, [record.answer])
    assert result.greedy_text == tokenizer.decode(free[:1], skip_special_tokens=True) != plain_greedy(lm_fixtures.trained(), tokenizer, ids)
