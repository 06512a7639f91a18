"""Decisions of a half-precision model with and without float32 products, side by side in one run.

    .venv/bin/python bench/bench_half_products.py DIR [--data R2R] [--split val_seen] [--instr-id 4571_1]
        [--steps 1,3] [--dtype bfloat16] [--max-new-tokens 1] [--rounds 2] [--threads N]
        [--float32-reference] [--adapter ADAPTER_DIR [--merge]] [--arrangements both|float32] [--json OUT]

Loads ``DIR`` once with `core.policy.load_lm_policy(DIR, dtype=...)` (any causal LM directory:
the LLaMA-2-7B-shaped one `bench/bench_llama7b.py` writes, a researcher's own). Then, ``--rounds``
times, once with the loader's float32 products (`core.policy.half_linear.use_float32_products`,
forced on even where this CPU has native half-precision matmuls, so that the comparison exists
everywhere) and once with the layers' own half-precision kernels (`native_products`), in
alternating order, the engine's cache emptied before each: a cold decision at the first of
``--steps`` along the teacher path of a real R2R instruction, the later steps reusing the cache,
then a re-decision of the last step after candidate 0's caption is edited (`bench_llama7b`'s
prompts and edit). ``--max-new-tokens 1`` (the default) times what a decision costs when the greedy
answer follows the options, as a trained model's does: the scoring pass and one greedy pass.

It prints each decision's seconds and scoring-pass tokens, the median per kind and arrangement,
the ratio (native / float32 products), and how far the two arrangements' summed log-probabilities
of the same options moved (they round differently) and whether each decision chose alike. With
``--float32-reference`` it then loads the model in float32 as well (where memory allows: not a 7B
on a 24 GiB machine) and prints how far each arrangement's scores are from float32's. With
``--adapter`` the model is loaded with that adapter, as `load_model` does (over half-precision
weights kept apart in float32, as it trained), or merged into the weights with ``--merge`` (the
loader's behaviour before 18 Dec); ``--arrangements float32`` times the float32 products alone.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_llama7b import (ForwardLog, decide, decision_arguments, edit_prompt_tail, edited, load, machine, show,  # noqa: E402
                           teacher_steps)

from core.world import Dataset  # noqa: E402

ARRANGEMENTS = ("float32 products", "native half")


def arrange(model, arrangement: str) -> int:
    """Put ``model``'s half-precision layers in ``arrangement``; returns how many layers have float32 products."""
    from core.policy.half_linear import native_products, use_float32_products

    native_products(model)
    return use_float32_products(model, only_where_slow=False) if arrangement == ARRANGEMENTS[0] else 0


def one_pass(policy, log: ForwardLog, found, step: int) -> dict:
    """Every decision of ``found`` from an empty cache, then the edited re-decision of the last."""
    policy.engine.reset()
    out = {}
    for number, prompt, panorama in found:
        out[f"step {number}"] = decide(policy, log, prompt, panorama)
    _, prompt, panorama = found[-1]
    edit = edited(panorama, 0, "a red brick fireplace with a mirror above it")
    out[f"re-decision of step {step}"] = decide(policy, log, prompt[: prompt.rfind(f"Step {step}:")] + edit_prompt_tail(step, edit), edit)
    return out


def compare(rounds: list[dict[str, dict]]) -> dict:
    """Medians per decision kind and arrangement, their ratio, and how the two arrangements' scores differ."""
    kinds = list(rounds[0][ARRANGEMENTS[0]])
    summary = {}
    for kind in kinds:
        seconds = {a: round(statistics.median(r[a][kind]["seconds"] for r in rounds), 2) for a in ARRANGEMENTS}
        moved = max(abs(x.logp_sum - y.logp_sum) for r in rounds
                    for x, y in zip(r[ARRANGEMENTS[0]][kind]["decision"].scores, r[ARRANGEMENTS[1]][kind]["decision"].scores))
        same = all(r[ARRANGEMENTS[0]][kind]["decision"].choice == r[ARRANGEMENTS[1]][kind]["decision"].choice for r in rounds)
        summary[kind] = {"scoring_pass_tokens": rounds[0][ARRANGEMENTS[0]][kind]["scoring_pass"][0],
                         **{f"{a} median s": s for a, s in seconds.items()},
                         "ratio": round(seconds[ARRANGEMENTS[1]] / seconds[ARRANGEMENTS[0]], 2),
                         "max |d log p|": round(moved, 4), "same choice": same}
    return summary


def load_adapted(args: argparse.Namespace):
    """(policy, figures) of ``args.model_dir`` with ``args.adapter``, merged when ``args.merge``."""
    from core.policy.checkpoint import load_model
    from core.policy.lm import LMPolicy

    start = time.perf_counter()
    model, tokenizer = load_model(args.model_dir, args.adapter, merge=True if args.merge else None, dtype=args.dtype)
    seconds = time.perf_counter() - start
    policy = LMPolicy(model, tokenizer, "greedy", args.max_new_tokens, args.model_dir, args.adapter, args.threads)
    return policy, {"load_s": round(seconds, 1), "adapter": str(args.adapter), "merged": bool(args.merge),
                    "model_class": type(model).__name__}


def run(args: argparse.Namespace) -> dict:
    loaded = load_adapted(args) if args.adapter else load(args.model_dir, args.dtype, args.max_new_tokens, args.threads)
    policy, figures = loaded
    show("load", figures)
    log = ForwardLog(policy.engine)
    found, _ = teacher_steps(Dataset(args.data), args.split, args.instr_id, args.steps)
    rounds = []
    for k in range(args.rounds):
        order = ARRANGEMENTS if k % 2 == 0 else ARRANGEMENTS[::-1]
        order = [a for a in order if args.arrangements == "both" or a == ARRANGEMENTS[0]]
        passes = {}
        for arrangement in order:
            layers = arrange(policy.model, arrangement)
            passes[arrangement] = one_pass(policy, log, found, found[-1][0])
            for kind, result in passes[arrangement].items():
                show(f"round {k + 1}, {arrangement} ({layers} layers), {kind}", result)
        rounds.append(passes)
    figures["summary"] = compare(rounds) if args.arrangements == "both" else {
        kind: {"float32 products median s": round(statistics.median(r[ARRANGEMENTS[0]][kind]["seconds"] for r in rounds), 2),
               "best_logp_sum": rounds[0][ARRANGEMENTS[0]][kind]["best_logp_sum"]} for kind in rounds[0][ARRANGEMENTS[0]]}
    if args.float32_reference:
        del policy, log
        figures["float32_reference"] = against_float32(args, found, rounds[0])
    for kind, line in figures["summary"].items():
        print(f"{kind}: " + json.dumps(line | figures.get("float32_reference", {}).get(kind, {})), flush=True)
    return figures


def against_float32(args: argparse.Namespace, found, first_round: dict[str, dict]) -> dict:
    """The largest |Δ log p| of each arrangement's scores from those of the model loaded in
    float32 (the same decisions, from an empty cache): which rounding stays closer to float32."""
    policy, figures = load(args.model_dir, "float32", args.max_new_tokens, args.threads)
    show("float32 reference load", figures)
    reference = one_pass(policy, ForwardLog(policy.engine), found, found[-1][0])
    out = {}
    for kind, result in reference.items():
        out[kind] = {f"max |d log p| to float32, {a}": round(max(
            abs(x.logp_sum - y.logp_sum) for x, y in zip(first_round[a][kind]["decision"].scores, result["decision"].scores)), 4)
            for a in ARRANGEMENTS}
    return out


def main() -> None:
    parser = decision_arguments(__doc__.split("\n\n")[0], "a causal LM directory (bench_llama7b.py writes a 7B-shaped one)", 1)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--float32-reference", action="store_true",
                        help="then load the model in float32 too (4 bytes per parameter) and compare both arrangements' scores with it")
    parser.add_argument("--adapter", type=Path, help="a PEFT adapter directory to load over the model")
    parser.add_argument("--merge", action="store_true", help="merge --adapter into the weights (else as load_model does)")
    parser.add_argument("--arrangements", default="both", choices=("both", "float32"))
    parser.add_argument("--json", type=Path, help="also write every figure here")
    args = parser.parse_args()
    args.steps = sorted({int(s) for s in args.steps.split(",")})
    print(f"machine: {machine()}; {time.strftime('%Y-%m-%d %H:%M:%S %Z')}", flush=True)
    figures = run(args)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
