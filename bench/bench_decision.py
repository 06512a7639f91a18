"""Decision benchmark: the KV-cached engine vs the naive LangNav loop, same model, same episodes.

    .venv/bin/python bench/bench_decision.py [--data DIR] [--split val_unseen] [--model DIR]
        [--episodes 30] [--edit-step 3] [--threads N]

Defaults: the embedded default world (built under $LANGNAV_HOME/world if missing) and the
shipped default model (assets/default_model). In one run it measures:

1. **decision latency**, per step, over the same instructions:
   * naive LangNav loop: at every step the full prompt is tokenised and re-encoded and
     ``model.generate`` decodes greedily (up to 100 new tokens, stop at EOS), then §7 parsing;
   * engine (`LMPolicy`, decode greedy): KV cache reused across steps, all options scored in
     one batched pass, greedy decoding along the options' trie — it returns *both* readings;
   p50/p95/mean in ms and the ratio naive/engine, plus whether both loops took the same actions;
   and the same comparison along the teacher's path (every step of each instruction's
   demonstration, ρ = 0), where episodes run their full length whatever the model chooses;
   and, like for like on those steps, the naive loop made to return both readings as well
   (``generate`` plus every option scored by uncached full-sequence passes, one padded batch
   or one pass per option; scores checked against the engine's);
2. **re-decision after an edit** at step ``--edit-step``: one caption of the current panorama,
   then one caption of step 1, changed, re-decided through the warm engine (vs a cold decision);
3. **rollout throughput** (episodes/s, engine) in greedy and score modes, and the process's
   peak resident memory (ru_maxrss);
4. **arithmetic floor** of the decisions of 1 (`decision_floor`): each one's matrix products and
   attention alone, timed at its exact shapes with no framework around them — for the engine's
   pass and for the naive loop's prefill + decoding steps — and so the largest ratio any exact
   float32 engine could reach against the naive loop on this machine.
"""

from __future__ import annotations

import argparse
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.data import default_world  # noqa: E402
from core.eval import rollout, run_rollouts, score_rollouts  # noqa: E402
from core.policy.base import Action  # noqa: E402
from core.policy.engine import log_softmax_sum  # noqa: E402
from core.prompting import parse_panorama_answer  # noqa: E402
from core.world import Dataset, Simulator  # noqa: E402


class NaivePolicy:
    """LangNav's released loop: re-encode the whole prompt and ``generate`` at every step."""

    name = "naive"

    def __init__(self, model, tokenizer, max_new_tokens=100):
        self.model, self.tokenizer, self.max_new_tokens = model, tokenizer, max_new_tokens
        self.latencies: list[float] = []
        self.shapes: list[tuple[int, int]] = []  # (prompt tokens, generated tokens) per decision

    def reset(self, episode, index):
        pass

    def generate(self, ids):
        """``model.generate`` greedily from the (1, n) prompt ids: prompt + new token ids, ending at
        the tokens the engine ends an answer at (`core.policy.engine.stop_tokens`)."""
        import torch

        from core.policy.engine import stop_tokens

        stops = sorted(stop_tokens(self.model, self.tokenizer.eos_token_id))
        with torch.inference_mode():
            return self.model.generate(ids, max_new_tokens=self.max_new_tokens, do_sample=False,
                                       eos_token_id=stops, pad_token_id=self.tokenizer.pad_token_id)

    def act(self, observation):
        started = time.perf_counter()
        ids = self.tokenizer(observation.prompt, return_tensors="pt")["input_ids"]
        out = self.generate(ids)
        text = self.tokenizer.decode(out[0, ids.shape[1]:], skip_special_tokens=True)
        parsed = parse_panorama_answer(text, observation.panorama)
        self.latencies.append(time.perf_counter() - started)
        self.shapes.append((ids.shape[1], out.shape[1] - ids.shape[1]))
        return Action(parsed.candidate, {"greedy_text": text})


class TimedPolicy:
    """Wraps an `LMPolicy` and records the wall time and the engine's result of each ``act``."""

    def __init__(self, policy):
        self.policy, self.name, self.latencies, self.results = policy, policy.name, [], []

    def reset(self, episode, index):
        self.policy.reset(episode, index)

    def act(self, observation):
        started = time.perf_counter()
        action = self.policy.act(observation)
        self.latencies.append(time.perf_counter() - started)
        self.results.append(self.policy.engine.last_result)
        return action


def percentiles(values):
    ms = sorted(v * 1000 for v in values)
    pick = lambda q: ms[min(len(ms) - 1, int(q * len(ms)))]  # noqa: E731
    return {"p50": statistics.median(ms), "p95": pick(0.95), "mean": statistics.fmean(ms), "n": len(ms)}


def show(name, stats):
    print(f"  {name:<28} p50 {stats['p50']:8.2f} ms   p95 {stats['p95']:8.2f} ms   mean {stats['mean']:8.2f} ms   ({stats['n']} decisions)")


def edit_benchmark(dataset, policy, instructions, step):
    """Re-decision times after editing a caption at the current step and at step 1."""
    current, first, cold, computed = [], [], [], {"current": [], "first": []}
    for episode, k in instructions:
        recorder = []
        simulator = Simulator(dataset)
        result = rollout(simulator, _Recorder(policy, recorder), episode, k)
        if len(result.steps) < step:
            continue
        prompt, panorama = recorder[step - 1]
        captions = [c.answer for c in panorama.candidates]
        if not captions:
            continue
        policy.decide(prompt, panorama)  # warm: the cache holds this prompt
        # 1) the first candidate's caption of the current step changes
        marker = prompt.rindex(captions[0])
        edited = prompt[:marker] + "an edited caption" + prompt[marker + len(captions[0]):]
        current.append(_timed(lambda: policy.decide(edited, panorama)))
        computed["current"].append(policy.engine.last_result.computed_tokens)
        policy.decide(prompt, panorama)
        # 2) a caption of step 1 changes (everything after it is recomputed)
        first_step = prompt.index("Step 1:\n\n")
        at = prompt.index("\n", prompt.index("is, \n", first_step) + 5)
        edited_early = prompt[: at - 1] + "X" + prompt[at:]
        first.append(_timed(lambda: policy.decide(edited_early, panorama)))
        computed["first"].append(policy.engine.last_result.computed_tokens)
        policy.engine.reset()
        cold.append(_timed(lambda: policy.decide(prompt, panorama)))
    return current, first, cold, computed


class _Recorder:
    def __init__(self, policy, seen):
        self.policy, self.seen, self.name = policy, seen, policy.name

    def reset(self, episode, index):
        self.policy.reset(episode, index)

    def act(self, observation):
        self.seen.append((observation.prompt, observation.panorama))
        return self.policy.act(observation)


def _timed(call):
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


def teacher_path(dataset, split, instructions, policy, naive):
    """Latency of both loops on every step of the teacher's path (prompts up to the last step)."""
    from core.training.demonstrations import demonstrations

    records = list(demonstrations(dataset, split, rho=0.0, instructions=instructions))
    naive_times, engine_times = [], []
    for record in records:
        ids = policy.tokenizer(record.prompt, return_tensors="pt")["input_ids"]
        started = time.perf_counter()
        naive.generate(ids)
        naive_times.append(time.perf_counter() - started)
    policy.engine.reset()
    for record in records:
        started = time.perf_counter()
        policy.engine.evaluate(record.prompt, _options(record.prompt))
        engine_times.append(time.perf_counter() - started)
    steps = statistics.fmean(r.step for r in records)
    print(f"1b. along the teacher's path ({len(records)} steps, mean step {steps:.1f}, prompts up to "
          f"{max(len(policy.engine.encode_prompt(r.prompt)) for r in records)} tokens)")
    naive_stats, engine_stats = percentiles(naive_times), percentiles(engine_times)
    show("naive LangNav loop", naive_stats)
    show("engine (both readings)", engine_stats)
    print(f"  ratio naive/engine: p50 {naive_stats['p50'] / engine_stats['p50']:.1f}x, mean {naive_stats['mean'] / engine_stats['mean']:.1f}x")
    both_readings(records, policy, naive, engine_stats)


def _options(prompt):
    """The answers a step's prompt offers (its candidates' captions) and Stop."""
    lines = prompt.rsplit("Step ", 1)[1].split("\n")
    return [line for line in lines if line and not line.startswith(("To your", "You chose"))][1:] + ["Stop"]


def plain_scores(model, engine, prompt, options):
    """Sum log p(option + EOS | prompt) for every option from one uncached, right-padded batch of
    full sequences (prompt + option): the straightforward way to score options without a cache."""
    import torch

    prompt_ids = engine.encode_prompt(prompt)
    continuations = [engine.answer_ids(o) for o in options]
    width = len(prompt_ids) + max(len(c) for c in continuations)
    batch = torch.zeros((len(options), width), dtype=torch.long)
    mask = torch.zeros((len(options), width), dtype=torch.long)
    for row, c in enumerate(continuations):
        sequence = prompt_ids + c
        batch[row, :len(sequence)] = torch.tensor(sequence)
        mask[row, :len(sequence)] = 1
    with torch.inference_mode():
        logits = model(input_ids=batch, attention_mask=mask).logits
    start = len(prompt_ids) - 1
    return [log_softmax_sum(logits[row, start:start + len(c)], c) for row, c in enumerate(continuations)]


def plain_scores_each(model, engine, prompt, options):
    """`plain_scores` with one uncached forward pass per option (no padding)."""
    import torch

    prompt_ids = engine.encode_prompt(prompt)
    start, scores = len(prompt_ids) - 1, []
    for option in options:
        continuation = engine.answer_ids(option)
        with torch.inference_mode():
            logits = model(input_ids=torch.tensor([prompt_ids + continuation])).logits[0]
        scores.append(log_softmax_sum(logits[start:start + len(continuation)], continuation))
    return scores


def both_readings(records, policy, naive, engine_stats):
    """1c. like for like: the naive loop made to return both readings too (greedy `generate` plus
    every option scored by uncached full-sequence passes, batched or one by one), against the
    engine's timings of 1b; the scores are checked against the engine's."""
    import torch

    policy.engine.reset()
    cached = [policy.engine.evaluate(record.prompt, _options(record.prompt)).logps for record in records]
    print("1c. like for like: the naive loop also scoring every option with uncached passes, same steps")
    for label, scorer in (("naive + padded batch", plain_scores), ("naive + pass per option", plain_scores_each)):
        times, worst = [], 0.0
        for record, engine_logps in zip(records, cached):
            options = _options(record.prompt)
            ids = torch.tensor([policy.engine.encode_prompt(record.prompt)])
            started = time.perf_counter()
            naive.generate(ids)
            scores = scorer(naive.model, policy.engine, record.prompt, options)
            times.append(time.perf_counter() - started)
            worst = max(worst, max(abs(a - b) for a, (b, _) in zip(scores, engine_logps)))
        stats = percentiles(times)
        show(label, stats)
        print(f"    ratio to the engine (1b): p50 {stats['p50'] / engine_stats['p50']:.1f}x, mean "
              f"{stats['mean'] / engine_stats['mean']:.1f}x; largest |log p| difference from the engine {worst:.2e}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--edit-step", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()

    import torch

    from core.policy.lm import load_lm_policy

    dataset = Dataset(args.data or default_world())
    instructions = dataset.instructions(args.split)[: args.episodes]
    policy = load_lm_policy(args.model, decode="greedy", threads=args.threads)  # None: the policy's default
    parameters = sum(p.numel() for p in policy.model.parameters())
    print(f"model {policy.model_dir} ({parameters:,} parameters, context {policy.engine.context}); data {dataset.root} {args.split}; "
          f"{len(instructions)} instructions; torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"{platform.processor() or platform.machine()}")

    naive = NaivePolicy(policy.model, policy.tokenizer)
    started = time.perf_counter()
    naive_runs = run_rollouts(dataset, instructions, naive)
    naive_wall = time.perf_counter() - started
    engine = TimedPolicy(policy)
    policy.engine.reset()
    started = time.perf_counter()
    engine_runs = run_rollouts(dataset, instructions, engine)
    engine_wall = time.perf_counter() - started
    same = sum(a.path == b.path for a, b in zip(naive_runs, engine_runs))
    naive_stats, engine_stats = percentiles(naive.latencies), percentiles(engine.latencies)
    print("1. decision latency (greedy, same episodes)")
    show("naive LangNav loop", naive_stats)
    show("engine (both readings)", engine_stats)
    print(f"  ratio naive/engine: p50 {naive_stats['p50'] / engine_stats['p50']:.1f}x, mean "
          f"{naive_stats['mean'] / engine_stats['mean']:.1f}x; identical trajectories {same}/{len(instructions)}")
    print(f"  wall: naive {naive_wall:.1f} s, engine {engine_wall:.1f} s")

    teacher_path(dataset, args.split, instructions, policy, naive)

    current, first, cold, computed = edit_benchmark(dataset, policy, instructions, args.edit_step)
    print(f"2. re-decision after an edit at step {args.edit_step} ({len(current)} episodes long enough)")
    if current:
        show("edit at the current step", percentiles(current))
        show("edit at step 1", percentiles(first))
        show("cold decision (empty cache)", percentiles(cold))
        print(f"  tokens recomputed: current-step edit median {statistics.median(computed['current'])}, "
              f"step-1 edit median {statistics.median(computed['first'])}")

    print("3. rollout throughput (engine)")
    for mode in ("greedy", "score"):
        policy.decode = mode
        policy.engine.reset()
        started = time.perf_counter()
        runs = run_rollouts(dataset, instructions, policy)
        wall = time.perf_counter() - started
        metrics, _ = score_rollouts(dataset, args.split, runs)
        steps = sum(len(r.steps) for r in runs)
        print(f"  {mode:<6} {len(runs) / wall:6.1f} episodes/s  ({steps / wall:.1f} decisions/s; SR {100 * metrics['sr']:.1f}, "
              f"SPL {100 * metrics['spl']:.1f} on these {len(runs)})")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak resident memory of this process: {peak:.0f} MiB")
    arithmetic_floor(policy.model, naive, engine, naive_stats, engine_stats)
    return 0


def arithmetic_floor(model, naive, engine, naive_stats, engine_stats):
    """4. the decisions of 1 reduced to their matrix products and attention (`decision_floor`)."""
    import decision_floor

    if not decision_floor.supported(model):
        print("4. arithmetic floor: skipped (not a Llama-style decoder)")
        return
    engine_floor = [decision_floor.engine_floor_ms(model, r.computed_tokens, r.trie_nodes, r.prompt_tokens)
                    for r in engine.results]
    naive_floor = [decision_floor.naive_floor_ms(model, tokens, generated) for tokens, generated in naive.shapes]
    computed = [r.computed_tokens + r.trie_nodes for r in engine.results]
    print(f"4. arithmetic floor of the decisions of 1: matrix products and attention only, at their exact shapes, "
          f"best of {decision_floor.REPEATS} (a lower bound)")
    print(f"  engine pass: median {statistics.median(computed)} positions (new prompt tokens + answer trie)")
    print(f"  naive: median prompt {statistics.median(t for t, _ in naive.shapes)} tokens, "
          f"median {statistics.median(g for _, g in naive.shapes)} generated")
    floors = {"naive LangNav loop": percentiles([v / 1000 for v in naive_floor]),
              "engine (both readings)": percentiles([v / 1000 for v in engine_floor])}
    for name, stats in floors.items():
        show(name, stats)
    best = naive_stats["p50"] / floors["engine (both readings)"]["p50"]
    print(f"  measured naive p50 / engine floor p50 = {best:.1f}x: the most an exact float32 engine could reach against "
          f"the naive loop here (measured engine: {naive_stats['p50'] / engine_stats['p50']:.1f}x; "
          f"share of the engine's p50 that is arithmetic: {floors['engine (both readings)']['p50'] / engine_stats['p50']:.0%})")


if __name__ == "__main__":
    sys.exit(main())
