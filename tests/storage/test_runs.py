"""Recording runs from core objects and the studio's run queries."""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from types import SimpleNamespace

import pytest

from core.errors import DataError, UnknownIdError
from core.eval import rollout, run_rollouts, score_rollouts
from core.policy import Action, Observation, ShortestPathPolicy
from core.policy.decision import Decision, option_scores
from core.prompting import parse_panorama_answer
from core.world import Simulator
from storage import ModelInfo, episode_steps, failures, list_runs, record_run


class ScoringTeacher:
    """Follows the teacher and explains each step with a real `Decision` (scores favour the
    teacher's option), keeping every prompt it read."""

    name = "scoring-teacher"

    def __init__(self, dataset):
        self.teacher = ShortestPathPolicy(dataset)
        self.prompts: dict[tuple[str, int], str] = {}

    def reset(self, episode, instruction_index):
        self.teacher.reset(episode, instruction_index)

    def act(self, observation: Observation) -> Action:
        self.prompts[(observation.instr_id, observation.step)] = observation.prompt
        choice = self.teacher.act(observation).choice
        options = [(c.candidate.index, c.answer) for c in observation.panorama.candidates] + [(None, "Stop")]
        logps = [(-1.0 if index == choice else -3.0 - i, 2) for i, (index, _) in enumerate(options)]
        answer = "Stop" if choice is None else observation.panorama.candidates[choice].answer
        decision = Decision("score", option_scores(options, logps), answer, parse_panorama_answer(answer, observation.panorama),
                            prompt_tokens=len(observation.prompt.split()))
        return Action(decision.choice, decision.as_dict())


def test_record_run_keeps_metrics_decisions_probabilities_and_prompt_hashes(db, synthetic_world):
    dataset = synthetic_world.dataset()
    policy = ScoringTeacher(dataset)
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), policy)
    metrics, per_instr = score_rollouts(dataset, "val_seen", rollouts)
    run_id = record_run(db, dataset, ModelInfo("tiny", "/models/tiny", "", "abc123"), "val_seen", "score", rollouts, metrics,
                        config={"max_steps": 15})
    [run] = list_runs(db)
    assert (run.id, run.split, run.decode, run.model, run.metrics, run.config) == (run_id, "val_seen", "score", "tiny", metrics, {"max_steps": 15})
    for r in rollouts:
        steps = episode_steps(db, run_id, r.instr_id)
        assert [s["choice"] for s in steps] == [s.choice for s in r.steps]
        for stored, original in zip(steps, r.steps):
            assert stored["teacher_choice"] == original.teacher_choice
            assert stored["details"] == original.details
            assert stored["probabilities"] == [s["probability"] for s in original.details["scores"]]
            assert abs(sum(stored["probabilities"]) - 1.0) < 1e-9
            assert stored["generated_text"] == original.details["greedy_text"]
            assert [c["viewpoint"] for c in stored["candidates"]] == list(original.candidates)
            prompt = policy.prompts[(r.instr_id, original.step)]
            assert stored["prompt_hash"] == hashlib.sha256(prompt.encode()).hexdigest()
            assert all(c["direction"] in prompt and c["caption"] in prompt for c in stored["candidates"])
    assert failures(db, run_id) == []  # the teacher succeeds everywhere
    assert per_instr["1_0"].sr == 1.0


def test_failures_by_scan_and_pages(recorded):
    db, dataset, run_id = recorded
    failed = failures(db, run_id)
    assert failed and all(not f.success and f.ne >= 3.0 for f in failed)
    assert failures(db, run_id, scan="synth01") == failed
    assert failures(db, run_id, scan="other") == []
    assert failures(db, run_id, limit=1, offset=1) == failed[1:2]
    with pytest.raises(UnknownIdError, match=rf"unknown run {run_id + 100} in this database \(it holds runs? [\d, –]*{run_id}\)"):
        failures(db, run_id + 100)


def test_a_rollout_for_an_unknown_instruction_or_other_graph_is_refused(db, synthetic_world):
    dataset = synthetic_world.dataset()
    episode, _ = dataset.episode("val_seen", "1_0")
    result = rollout(Simulator(dataset), ShortestPathPolicy(dataset), episode, 0)
    with pytest.raises(UnknownIdError, match="1_0"):
        record_run(db, dataset, ModelInfo("x"), "train", "greedy", [result])
    tampered = type(result)(result.instr_id, result.scan, result.path, result.trajectory,
                            [type(result.steps[0])(**{**result.steps[0].__dict__, "candidates": ("zz",)})] + result.steps[1:])
    with pytest.raises(DataError, match="stored candidates do not match"):
        record_run(db, dataset, ModelInfo("x"), "val_seen", "greedy", [tampered])
    assert list_runs(db) == []  # nothing half-written


class MumblingTeacher(ScoringTeacher):
    """`ScoringTeacher` whose greedy text at every second step is no offered caption (unmatched),
    with the margins of its scores varying by step."""

    name = "mumbling-teacher"

    def act(self, observation: Observation) -> Action:
        choice = self.teacher.act(observation).choice
        options = [(c.candidate.index, c.answer) for c in observation.panorama.candidates] + [(None, "Stop")]
        gap = 0.25 * observation.step
        logps = [(-1.0 if index == choice else -1.0 - gap - i, 2) for i, (index, _) in enumerate(options)]
        text = "a purple elephant" if observation.step % 2 == 0 else \
            ("Stop" if choice is None else observation.panorama.candidates[choice].answer)
        decision = Decision("score", option_scores(options, logps), text, parse_panorama_answer(text, observation.panorama),
                            prompt_tokens=len(observation.prompt.split()))
        return Action(decision.choice, decision.as_dict())


def test_decision_stats_are_each_episodes_smallest_margin_and_unmatched_answers(db, synthetic_world):
    from storage.browse import DecisionStats, decision_stats

    dataset = synthetic_world.dataset()
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), MumblingTeacher(dataset))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    run_id = record_run(db, dataset, ModelInfo("mumbler"), "val_seen", "score", rollouts, metrics)
    expected = {r.instr_id: DecisionStats(min(s.details["margin"] for s in r.steps),
                                          sum(s.details["greedy_kind"] == "unmatched" for s in r.steps)) for r in rollouts}
    stats = decision_stats(db, run_id)
    assert stats.keys() == expected.keys()
    for instr_id, want in expected.items():
        assert stats[instr_id].min_margin == pytest.approx(want.min_margin) and stats[instr_id].unmatched == want.unmatched
    assert any(s.unmatched for s in stats.values()) and len({round(s.min_margin, 6) for s in stats.values()}) > 1
    baseline = record_run(db, dataset, ModelInfo("shortest"), "val_seen", "greedy",
                          run_rollouts(dataset, dataset.instructions("val_seen"), ShortestPathPolicy(dataset)), metrics)
    assert set(decision_stats(db, baseline).values()) == {DecisionStats(None, 0)}  # no scores: no margin


def test_a_stored_run_is_found_by_its_models_weights_wherever_the_model_was_loaded_from(db, synthetic_world):
    """The same weights digest and adapter at another path (a reinstall, a teammate's copy) find
    the run instead of evaluating again; other weights, another adapter, a revision that is no
    digest at another path, or a baseline of another name do not."""
    from core.policy import RandomPolicy
    from storage.evaluated import ensure_run, find_run

    dataset = synthetic_world.dataset()
    made = ModelInfo("default_model", "/old/venv/assets/default_model", "", "sha256:aaaa")
    run_id, evaluated = ensure_run(db, dataset, RandomPolicy(0), made, "val_seen", "greedy")
    assert evaluated
    moved = ModelInfo("default_model", "/new/venv/assets/default_model", "", "sha256:aaaa")
    assert ensure_run(db, dataset, RandomPolicy(0), moved, "val_seen", "greedy") == (run_id, False)
    assert find_run(db, dataset, ModelInfo("default_model", moved.path, "", "sha256:bbbb"), "val_seen", "greedy", None) is None
    with_adapter = ModelInfo("default_model", moved.path, "/an/adapter", "sha256:cccc")  # a digest of base + adapter
    assert find_run(db, dataset, with_adapter, "val_seen", "greedy", None) is None
    sampled, _ = ensure_run(db, dataset, RandomPolicy(0), ModelInfo("m", "/old/m", "", "abc123"), "val_seen", "greedy")
    assert find_run(db, dataset, ModelInfo("m", "/old/m", "", "abc123"), "val_seen", "greedy", None) == sampled
    assert find_run(db, dataset, ModelInfo("m", "/new/m", "", "abc123"), "val_seen", "greedy", None) is None
    baseline, _ = ensure_run(db, dataset, RandomPolicy(0), ModelInfo("random", revision="seed=0"), "val_seen", "greedy")
    assert find_run(db, dataset, ModelInfo("shortest", revision="seed=0"), "val_seen", "greedy", None) is None
    assert find_run(db, dataset, ModelInfo("random", revision="seed=0"), "val_seen", "greedy", None) == baseline


def test_runs_of_one_model_s_weights_in_two_precisions_are_told_apart(db, synthetic_world):
    """A model loaded with --dtype bfloat16 decides otherwise than in float32: its run is not the
    float32 run's (nor that one its), each is found again in its own precision, and a run stored
    before runs kept their precision (no ``dtype``) is float32's."""
    from core.policy import RandomPolicy
    from storage.evaluated import dtype_config, ensure_run, find_run

    dataset = synthetic_world.dataset()
    made = ModelInfo("m", "/models/m", "", "sha256:aaaa")
    full, half = RandomPolicy(0), RandomPolicy(0)
    full.dtype, half.dtype = "float32", "bfloat16"  # what LMPolicy.dtype says of its model
    run_full, _ = ensure_run(db, dataset, full, made, "val_seen", "greedy")
    run_half, evaluated = ensure_run(db, dataset, half, made, "val_seen", "greedy")
    assert evaluated and run_half != run_full
    assert ensure_run(db, dataset, half, made, "val_seen", "greedy") == (run_half, False)
    assert ensure_run(db, dataset, full, made, "val_seen", "greedy") == (run_full, False)
    assert find_run(db, dataset, made, "val_seen", "greedy", None, dtype="float16") is None
    assert dtype_config(RandomPolicy(0)) == {} and dtype_config(half) == {"dtype": "bfloat16"}
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(0))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    older = ModelInfo("old", "/models/old", "", "sha256:bbbb")
    legacy = record_run(db, dataset, older, "val_seen", "greedy", rollouts, metrics, config={"limit": None})
    assert find_run(db, dataset, older, "val_seen", "greedy", None) == legacy
    assert find_run(db, dataset, older, "val_seen", "greedy", None, dtype="bfloat16") is None


def _model_folder(path, weights: bytes):
    path.mkdir()
    (path / "config.json").write_text('{"model_type": "llama"}')
    (path / "model.safetensors").write_bytes(weights)
    return SimpleNamespace(name="lm", model_dir=str(path))


def test_weights_that_differ_only_inside_are_another_model_and_runs_of_an_earlier_langnav_are_found_at_their_path(
        db, synthetic_world, tmp_path):
    """Runs are matched by the digest of the weights' whole content (`weights_digest`): a copy at
    another path reuses the run; weights that differ only in the middle, which the sampled
    `base_fingerprint` cannot tell apart, evaluate anew. A run stored under the sampled
    fingerprint (by an earlier langnav) is found from its own path only."""
    from app.identity import policy_identity
    from core.policy import RandomPolicy
    from core.policy.weights_identity import base_fingerprint
    from storage.evaluated import ensure_run, find_run

    dataset = synthetic_world.dataset()
    weights = bytes(range(256)) * (3 << 12)  # 3 MiB: more than the first and last MiB base_fingerprint reads
    middle = bytearray(weights)
    middle[len(weights) // 2] ^= 0xFF
    original, copy, changed = (_model_folder(tmp_path / name, data)
                               for name, data in (("original", weights), ("copy", weights), ("changed", bytes(middle))))
    assert base_fingerprint(original.model_dir) == base_fingerprint(changed.model_dir)
    legacy = ModelInfo("original", policy_identity(original).path, "", base_fingerprint(original.model_dir))
    older, _ = ensure_run(db, dataset, RandomPolicy(0), legacy, "val_seen", "greedy")
    assert find_run(db, dataset, policy_identity(original), "val_seen", "greedy", None) == older
    assert find_run(db, dataset, policy_identity(copy), "val_seen", "greedy", None) is None
    run_id, evaluated = ensure_run(db, dataset, RandomPolicy(0), policy_identity(copy), "val_seen", "greedy")
    assert evaluated and run_id != older
    assert find_run(db, dataset, policy_identity(original), "val_seen", "greedy", None) == run_id  # the newest, by digest
    assert find_run(db, dataset, policy_identity(changed), "val_seen", "greedy", None) is None


def test_an_adapter_retrained_in_place_is_another_model(db, synthetic_world, tmp_path):
    """With an adapter the revision digests base and adapter weights: a run made with the adapter
    is found again while its files are unchanged, wherever they were copied, not once it was
    retrained into the same folder;
    a run an earlier langnav stored with the adapter (base fingerprint and adapter path only) is
    not reused."""
    from app.identity import policy_identity
    from core.policy import RandomPolicy
    from storage.evaluated import ensure_run, find_run

    dataset = synthetic_world.dataset()
    base = _model_folder(tmp_path / "base", b"\0" * 4096)
    adapter = tmp_path / "adapter"
    adapter.mkdir()
    (adapter / "adapter_config.json").write_text('{"peft_type": "LORA"}')
    (adapter / "adapter_model.safetensors").write_bytes(b"\1" * 4096)
    tuned = policy_identity(base, adapter)
    assert tuned.adapter == str(adapter.resolve()) and tuned.revision != policy_identity(base).revision
    earlier = ModelInfo("base", tuned.path, tuned.adapter, policy_identity(base).older_revision)  # as langnav stored it before
    ensure_run(db, dataset, RandomPolicy(0), earlier, "val_seen", "greedy")
    assert find_run(db, dataset, tuned, "val_seen", "greedy", None) is None  # it never said which adapter weights it ran
    run_id, _ = ensure_run(db, dataset, RandomPolicy(0), tuned, "val_seen", "greedy")
    assert find_run(db, dataset, policy_identity(base, adapter), "val_seen", "greedy", None) == run_id
    copied = shutil.copytree(adapter, tmp_path / "teammate" / "adapter")  # the same adapter weights elsewhere
    assert find_run(db, dataset, policy_identity(base, copied), "val_seen", "greedy", None) == run_id
    (adapter / "adapter_model.safetensors").write_bytes(b"\2" * 4096)
    os.utime(adapter / "adapter_model.safetensors", ns=(1, 1))  # retrained later, however coarse the file system's clock
    assert find_run(db, dataset, policy_identity(base, adapter), "val_seen", "greedy", None) is None


def test_a_run_of_an_earlier_langnav_is_the_model_s_only_where_find_run_reuses_it(db, synthetic_world, tmp_path):
    """Found by a verifier tabulating find_run against model_note on real folders: a run an
    earlier langnav stored under the sampled `base_fingerprint` is reused by `find_run` only from
    its own folder, without an adapter, while that fingerprint still matches; the note said "the
    same model" for its folder alone, so weights retrained there since (first MiB changed) and a
    run stored with an adapter (never reused: its revision did not cover the adapter's weights)
    were re-run without a warning although the launch evaluated them anew."""
    from app.identity import policy_identity
    from app.studio.model_notes import model_note
    from core.policy import RandomPolicy
    from core.policy.weights_identity import base_fingerprint
    from storage.blames import run_source
    from storage.evaluated import ensure_run, find_run
    from storage.provenance import ModelInfo

    dataset = synthetic_world.dataset()
    model = _model_folder(tmp_path / "m", b"\0" * 4096)
    model.adapter_dir = None
    adapter = tmp_path / "adapter"
    adapter.mkdir()
    (adapter / "adapter_config.json").write_text('{"peft_type": "LORA"}')
    (adapter / "adapter_model.safetensors").write_bytes(b"\1" * 4096)
    path = policy_identity(model).path
    legacy = ModelInfo("m", path, "", base_fingerprint(model.model_dir))
    bare, _ = ensure_run(db, dataset, RandomPolicy(0), legacy, "val_seen", "greedy")
    tuned, _ = ensure_run(db, dataset, RandomPolicy(0), ModelInfo("m", path, str(adapter.resolve()), legacy.revision),
                          "val_seen", "greedy")

    def note(run_id, studio):
        return model_note(run_id, run_source(db, run_id), studio, lambda: policy_identity(
            studio, adapter if studio.adapter_dir else None).revision)

    assert find_run(db, dataset, policy_identity(model), "val_seen", "greedy", None) == bare and note(bare, model) == ""
    with_adapter = SimpleNamespace(**{**vars(model), "adapter_dir": str(adapter)})
    assert find_run(db, dataset, policy_identity(model, adapter), "val_seen", "greedy", None) is None
    assert "without the adapter's weights" in note(tuned, with_adapter)
    (tmp_path / "m" / "model.safetensors").write_bytes(b"\2" * 4096)  # retrained in place
    os.utime(tmp_path / "m" / "model.safetensors", ns=(1, 1))
    assert find_run(db, dataset, policy_identity(model), "val_seen", "greedy", None) is None
    assert "other weights than those there now" in note(bare, model)


def test_a_weights_digest_is_read_once_while_the_files_are_unchanged(tmp_path):
    """The studio's launch and its model notes ask for the same digest: the second read is the
    first's, and a rewritten weights file is read again."""
    from core.policy.weights_identity import _digest_of, weights_digest

    model = _model_folder(tmp_path / "m", b"\0" * 4096)
    first = weights_digest(model.model_dir)
    hits = _digest_of.cache_info().hits
    assert weights_digest(model.model_dir) == first and _digest_of.cache_info().hits == hits + 1
    weights = tmp_path / "m" / "model.safetensors"
    weights.write_bytes(b"\1" * 4096)
    os.utime(weights, ns=(1, 1))  # a new modification time, however coarse the file system's clock
    second = weights_digest(model.model_dir)
    assert second != first
    stat = weights.stat()
    while weights.stat().st_ctime_ns == stat.st_ctime_ns:  # until the file system's coarse clock ticks
        time.sleep(0.001)
        weights.write_bytes(b"\2" * 4096)  # rewritten in place, same size, its modification time put back
        os.utime(weights, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert weights.stat().st_mtime_ns == stat.st_mtime_ns
    assert weights_digest(model.model_dir) != second  # the change time, which utime cannot set, tells


def test_a_run_of_some_scans_another_step_cap_or_a_loop_arm_is_not_the_split_s_evaluation(db, synthetic_world):
    """Found by a verifier: `langnav eval --record --scans S` (or --max-steps 2) stores
    ``limit: None``, and a loop arm (run A's instructions, or a disjoint split's first --limit)
    stores no limit at all, so the studio's launch reused such a run of the same weights as its
    evaluation of the whole split."""
    from core.policy import RandomPolicy
    from storage.evaluated import ensure_run, find_run

    dataset = synthetic_world.dataset()
    model = ModelInfo("m", "/m", "", "sha256:aaaa")
    some = dataset.instructions("val_seen")[:1]
    rollouts = run_rollouts(dataset, some, RandomPolicy(0))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    for config in ({"source": "eval", "limit": None, "scans": "s1", "max_steps": 15},
                   {"source": "eval", "limit": None, "scans": "", "max_steps": 2}, {"loop": "base disjoint"}):
        record_run(db, dataset, model, "val_seen", "greedy", rollouts, metrics, config=config)
        assert find_run(db, dataset, model, "val_seen", "greedy", None) is None, config
    run_id, evaluated = ensure_run(db, dataset, RandomPolicy(0), model, "val_seen", "greedy")
    assert evaluated and find_run(db, dataset, model, "val_seen", "greedy", None) == run_id
    eval_run = record_run(db, dataset, model, "val_seen", "greedy", rollouts, metrics,
                          config={"source": "eval", "limit": None, "scans": "", "max_steps": 15})
    assert find_run(db, dataset, model, "val_seen", "greedy", None) == eval_run  # a whole-split eval --record is reused


def test_a_limit_past_the_end_of_the_split_is_the_whole_split(db, synthetic_world):
    """`eval --limit 5000 --record` of a 1,021-instruction split evaluates all of it, but the studio
    launched without --limit (or with another limit past the end) did not find that run and
    evaluated the whole split again (hours for a 7B); a limit short of the end is still another run."""
    from core.policy import RandomPolicy
    from storage.evaluated import ensure_run, find_run

    dataset = synthetic_world.dataset()
    count = len(dataset.instructions("val_seen"))
    model = ModelInfo("m", "/m", "", "sha256:aaaa")
    run_id, evaluated = ensure_run(db, dataset, RandomPolicy(0), model, "val_seen", "greedy", limit=count + 5)
    assert evaluated
    for limit in (None, count, count + 1, count + 5):
        assert find_run(db, dataset, model, "val_seen", "greedy", limit) == run_id, limit
    assert find_run(db, dataset, model, "val_seen", "greedy", count - 1) is None
    assert ensure_run(db, dataset, RandomPolicy(0), model, "val_seen", "greedy") == (run_id, False)


def test_limit_config_says_which_first_instructions_a_run_evaluated(synthetic_world):
    """What a loop arm stores so that `find_run` finds it as the split's evaluation: the limit its
    instructions are the first of (any order; all of them: None; the source run's own limit
    preferred when it names the same instructions), nothing for any other set."""
    from storage.evaluated import limit_config

    dataset = synthetic_world.dataset()
    ids = [episode.instr_id(k) for episode, k in dataset.instructions("val_seen")]
    assert len(ids) >= 3
    assert limit_config(dataset, "val_seen", ids[1::-1]) == {"limit": 2}
    assert limit_config(dataset, "val_seen", ids[:2], {"limit": 5}) == {"limit": 2}  # 5 names other instructions
    assert limit_config(dataset, "val_seen", ids) == limit_config(dataset, "val_seen", ids, {"limit": None}) == {"limit": None}
    assert limit_config(dataset, "val_seen", ids, {"limit": len(ids) + 9}) == {"limit": len(ids) + 9}  # eval --limit past the end
    assert limit_config(dataset, "val_seen", ids, {"limit": True}) == {"limit": None}  # not a limit: ignored
    assert limit_config(dataset, "val_seen", ids[1:2]) == limit_config(dataset, "val_seen", []) == {}


def test_another_tokenizer_beside_the_same_weights_is_another_model(tmp_path):
    """The digest covers the files that change what the weights are fed and how they generate
    (`BEHAVIOUR_FILES`), not only the weights: a swapped tokenizer is another model."""
    from core.policy.weights_identity import weights_digest

    model = _model_folder(tmp_path / "m", b"\0" * 4096)
    (tmp_path / "m" / "tokenizer.json").write_text('{"model": {"vocab": {"a": 0}}}')
    before = weights_digest(model.model_dir)
    (tmp_path / "m" / "tokenizer.json").write_text('{"model": {"vocab": {"b": 0}}}')
    os.utime(tmp_path / "m" / "tokenizer.json", ns=(1, 1))
    after = weights_digest(model.model_dir)
    assert after != before
    (tmp_path / "m" / "manifest.json").write_text("{}")  # training notes: the same model
    assert weights_digest(model.model_dir) == after


def test_an_unknown_run_says_which_runs_the_database_holds(db, synthetic_world):
    from core.policy import RandomPolicy
    from storage.runs import get_run

    with db.read() as session, pytest.raises(UnknownIdError, match=r"unknown run 3 in this database \(it holds no runs\)"):
        get_run(session, 3)
    dataset = synthetic_world.dataset()
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], RandomPolicy(0))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    ids = [record_run(db, dataset, ModelInfo("random", revision=str(i)), "val_seen", "random", rollouts, metrics) for i in range(10)]
    with db.read() as session, pytest.raises(UnknownIdError) as raised:
        get_run(session, 99)
    assert str(raised.value).endswith(f"(it holds runs {ids[0]}–{ids[-1]})")  # not "{ids[2]}–{ids[-1]} and 2 older ones"


def test_the_runs_an_unknown_run_names_read_as_ranges_and_counted_older_ones():
    """Not "it holds runs 4, 5, 6, 7, 8, 9, 10, 11 and 3 older" (older what? which?)."""
    from storage.runs import _id_ranges, _runs_held

    class Held:  # a session whose run table holds ``ids``
        def __init__(self, ids):
            self.ids = sorted(ids, reverse=True)

        def scalars(self, _query):
            return self

        def all(self):
            return self.ids

    assert _id_ranges([1, 2, 4, 5, 6, 7, 9]) == "1, 2, 4–7, 9" and _id_ranges([3]) == "3"
    assert _runs_held(Held(range(1, 12))) == "it holds runs 1–11"  # not "4–11 and 3 older ones (1–3)"
    assert _runs_held(Held(range(1, 10))) == "it holds runs 1–9"  # not "2–9 and 1 older one (1)"
    assert _runs_held(Held([2, 5, 6, 9])) == "it holds runs 2, 5, 6, 9"
    assert _runs_held(Held([5])) == "it holds run 5"
    assert _runs_held(Held([1, 3, *range(9, 18)])) == "it holds runs 9–17 and 2 older ones (1, 3)"
    assert _runs_held(Held([1, 2, *range(4, 18, 2)])) == "it holds runs 1, 2, 4, 6, 8, 10, 12, 14, 16"
    assert _runs_held(Held([1, *range(3, 19, 2)])) == "it holds runs 3, 5, 7, 9, 11, 13, 15, 17 and 1 older one (1)"
    assert _runs_held(Held([1, 3, 5, 7, *range(50, 58)])) == "it holds runs 50–57 and 4 older ones (1 to 7, with gaps)"


def test_a_run_stored_without_a_precision_computed_in_the_one_its_weights_were_saved_in(db, synthetic_world, tmp_path):
    """Before runs kept their precision, a model loaded its weights as saved (transformers' auto):
    the run of a model saved in bfloat16 is found in bfloat16, not in float32."""
    from storage.evaluated import find_run

    dataset = synthetic_world.dataset()
    folder = tmp_path / "half"
    folder.mkdir()
    (folder / "config.json").write_text('{"model_type": "llama", "dtype": "bfloat16"}')
    half = ModelInfo("half", str(folder), "", "sha256:cccc")
    from core.policy import RandomPolicy

    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(0))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    legacy = record_run(db, dataset, half, "val_seen", "greedy", rollouts, metrics, config={"limit": None})
    assert find_run(db, dataset, half, "val_seen", "greedy", None, dtype="bfloat16") == legacy
    assert find_run(db, dataset, half, "val_seen", "greedy", None) is None


def _long_path_id(world) -> str:
    """Path 2 of val_seen renumbered so that its instr_ids are 72 characters (the column holds 64)."""
    episodes = world.load("annotations/R2R_val_seen.json")
    episodes[1]["path_id"] = 10 ** 69
    world.save("annotations/R2R_val_seen.json", episodes)
    return f"{10 ** 69}_0"


def _long_viewpoint(world) -> str:
    """Viewpoint f (a neighbour of a, on no val_seen path) renamed to 130 characters (the column holds 128)."""
    long = "f" * 130
    connectivity = world.load(f"connectivity/{world.SCAN}_connectivity.json")
    next(e for e in connectivity if e["image_id"] == "f")["image_id"] = long
    world.save(f"connectivity/{world.SCAN}_connectivity.json", connectivity)
    captions = world.load(world.captions_file)
    captions[long] = captions.pop("f")
    world.save(world.captions_file, captions)
    return long


@pytest.mark.parametrize(("damage", "file", "key", "problem"), [
    (_long_path_id, "annotations/R2R_val_seen.json", "[1].path_id",
     "the instr_id it makes '100000000000000000000000'… is 72 characters, longer than the 64 the database's "
     "episode_results.instr_id holds"),
    (_long_viewpoint, "connectivity/synth01_connectivity.json", "image_id 'ffffffffffffffffffffffff'…",
     "is 130 characters, longer than the 128 the database's step_decisions.viewpoint holds"),
])
def test_a_dataset_id_longer_than_its_column_is_refused_before_anything_is_written(db, synthetic_world, damage, file, key, problem):
    """PostgreSQL refused such a run half way through the write (StringDataRightTruncation), SQLite
    kept it (and its records then failed to import elsewhere): both now refuse it, naming the file."""
    damage(synthetic_world)
    dataset = synthetic_world.dataset()
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), ShortestPathPolicy(dataset))
    with pytest.raises(DataError) as caught:
        record_run(db, dataset, ModelInfo("shortest", "", "", "0"), "val_seen", "greedy", rollouts)
    assert caught.value.file.endswith(file) and caught.value.key == key and problem in caught.value.problem
    assert list_runs(db) == []


def test_a_caption_file_holding_a_nul_character_is_refused_before_a_run_is_recorded(db, synthetic_world):
    """A caption with U+0000 was read, evaluated and then refused by PostgreSQL half way through
    recording the run ("text fields cannot contain NUL"); now its file is refused when read."""
    captions = synthetic_world.load(synthetic_world.captions_file)
    captions["a"]["12"]["global_cap"] = "a hall\u0000way"
    synthetic_world.save(synthetic_world.captions_file, captions)
    dataset = synthetic_world.dataset()
    with pytest.raises(DataError, match=r"synth01.json: a.12.global_cap: holds a NUL character"):
        rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), ShortestPathPolicy(dataset))
        record_run(db, dataset, ModelInfo("shortest", "", "", "0"), "val_seen", "greedy", rollouts)
    assert list_runs(db) == []
