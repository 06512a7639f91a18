"""Training-seed spread: how far models of one recipe, trained with different seeds, lie apart.

    .venv/bin/python bench/bench_seeds.py --model DIR --model DIR [--model DIR ...] [--data DIR]
        [--split val_unseen] [--decode greedy --decode score] [--json OUT.json]

Train the models first, one command per seed (the shipped recipe, e.g.
``langnav train --data WORLD --split train --out /tmp/seeds/seedS --preset small --augment 2
--epochs 3.0 --seed S --threads 2``); then, for every model and decoding, this rolls the split out
(KV-cached engine, each model's prompt layout from its manifest) and prints:

1. per model: its training seed, held-out answer accuracy (from the manifest; whether the models
   held out the same paths, i.e. were trained with one ``--val-seed``, is said under the table), SR / SPL / NE on the split with the 95 % path-bootstrap interval of SR;
2. across models: mean (with its 95 % t-interval over seeds: the recipe's expected figure),
   sample standard deviation, min and max of SR, SPL and NE — the spread a retrain alone
   produces — against the mean half-width of one run's SR interval (episode noise);
3. every pair of models, paired over the split's paths (`core.eval.significance`): B − A in SR
   and its p-value, and how many pairs of one recipe an episode-level test calls different at
   p < 0.05. A paired test on two fixed checkpoints says nothing about training noise: this
   counts how often it would mislead a comparison of two single training runs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_counterfactual import default_world  # noqa: E402

from app.output import metric_intervals  # noqa: E402
from app.prompt_settings import prompt_options  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.eval.significance import format_p, paired_difference, path_of  # noqa: E402
from core.world import Dataset  # noqa: E402

METRICS = ("sr", "spl", "ne")


def evaluate(dataset: Dataset, split: str, model: Path, decode: str) -> dict:
    """One model's rollout of the split: metrics, SR interval and per-episode SR/SPL/NE."""
    from core.policy.checkpoint import read_manifest
    from core.policy.lm import load_lm_policy

    options, _ = prompt_options(None, model)  # as `langnav eval` does: the layout the manifest says
    policy = load_lm_policy(model, decode=decode)
    instructions = dataset.instructions(split)
    started = time.perf_counter()
    with tqdm(total=len(instructions), desc=f"{model.name} {decode}", file=sys.stderr, leave=False) as bar:
        rollouts = run_rollouts(dataset, instructions, policy, options=options, on_done=lambda _: bar.update())
    metrics, per_episode = score_rollouts(dataset, split, rollouts)
    ids = sorted(per_episode)
    manifest = read_manifest(model)
    return {"model": str(model), "decode": decode, "seed": manifest.get("seed"),
            "val_answer_accuracy": manifest.get("metrics", {}).get("val_answer_accuracy"),
            "val_fingerprint": manifest.get("data", {}).get("val_fingerprint"),
            "seconds": time.perf_counter() - started, "metrics": {m: metrics[m] for m in METRICS},
            "sr_interval": metric_intervals(per_episode, ("sr",))["sr"],
            "episodes": {i: {m: getattr(per_episode[i], m) for m in METRICS} for i in ids}}


def spread(runs: list[dict]) -> dict:
    """Mean, sample sd, min and max of each metric across runs, the 95 % t-interval of the mean
    (the recipe's expected figure, seeds as the sample), and one run's mean SR half-width."""
    from scipy import stats

    out = {}
    for m in METRICS:
        values = [r["metrics"][m] for r in runs]
        mean, n = statistics.fmean(values), len(values)
        sd = statistics.stdev(values) if n > 1 else None
        half = float(stats.t.ppf(0.975, n - 1)) * sd / n ** 0.5 if sd is not None else None
        out[m] = {"mean": mean, "sd": sd, "min": min(values), "max": max(values),
                  "mean_ci": (mean - half, mean + half) if half is not None else None}
    widths = [(r["sr_interval"][1] - r["sr_interval"][0]) / 2 for r in runs if r["sr_interval"]]
    out["sr_half_width"] = statistics.fmean(widths) if widths else None
    return out


def pairs(runs: list[dict]) -> list[dict]:
    """Every pair (A before B in the order given), SR paired over the shared episodes' paths."""
    found = []
    for a, b in itertools.combinations(runs, 2):
        ids = sorted(set(a["episodes"]) & set(b["episodes"]))
        d = paired_difference("sr", [a["episodes"][i]["sr"] for i in ids], [b["episodes"][i]["sr"] for i in ids],
                              [path_of(i) for i in ids])
        found.append({"a": a["model"], "b": b["model"], **d.as_dict()})
    return found


def validation_note(runs: list[dict]) -> str:
    """Whether the models' held-out answer accuracies were measured on one validation set."""
    prints = {r.get("val_fingerprint") for r in runs}
    if None in prints:
        return "some manifests predate val_fingerprint: whether the validation sets match is unknown"
    if len(prints) == 1:
        return "one validation set for every model (comparable across rows)"
    return f"{len(prints)} different validation sets (each seed held out its own paths; train with --val-seed to share one)"


def report(decode: str, runs: list[dict]) -> dict:
    """Print one decoding's table, spread and pairs; return them."""
    print(f"\n--decode {decode}")
    print(f"  {'model':<28} {'seed':>4} {'val acc':>7} {'SR %':>5} {'95 % CI':>11} {'SPL':>6} {'NE m':>5} {'s':>5}")
    for r in runs:
        low, high = r["sr_interval"] or (float("nan"), float("nan"))
        acc = r["val_answer_accuracy"]
        print(f"  {Path(r['model']).name[-28:]:<28} {str(r['seed']):>4} {'' if acc is None else f'{100 * acc:.1f}':>7} "
              f"{100 * r['metrics']['sr']:5.1f} {f'{100 * low:.1f}-{100 * high:.1f}':>11} {r['metrics']['spl']:6.3f} "
              f"{r['metrics']['ne']:5.2f} {r['seconds']:5.1f}")
    print(f"  val acc: {validation_note(runs)}")
    s = spread(runs)
    sd = s["sr"]["sd"]
    ci = s["sr"]["mean_ci"]
    print(f"  across {len(runs)} models: SR mean {100 * s['sr']['mean']:.1f} "
          f"(95 % t-interval over seeds {'n/a' if ci is None else f'{100 * ci[0]:.1f} to {100 * ci[1]:.1f}'}), "
          f"sd {'n/a' if sd is None else f'{100 * sd:.1f}'}, "
          f"range {100 * s['sr']['min']:.1f}-{100 * s['sr']['max']:.1f}; SPL mean {s['spl']['mean']:.3f} "
          f"(range {s['spl']['min']:.3f}-{s['spl']['max']:.3f}); NE mean {s['ne']['mean']:.2f} m; "
          f"one run's SR interval: +/- {100 * (s['sr_half_width'] or 0):.1f} points on average")
    found = pairs(runs)
    for p in found:
        print(f"  {Path(p['a']).name} -> {Path(p['b']).name}: SR {100 * p['delta']:+.1f} points, "
              f"{format_p(p['p_value']) if p['p_value'] is not None else 'no test'}")
    flagged = sum(p["p_value"] is not None and p["p_value"] < 0.05 for p in found)
    print(f"  pairs called different at p < 0.05 by the per-checkpoint paired test: {flagged} of {len(found)}")
    return {"runs": [{k: v for k, v in r.items() if k != "episodes"} for r in runs], "spread": s, "pairs": found,
            "flagged_pairs": flagged}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, action="append", required=True, help="a model directory; two or more")
    parser.add_argument("--data", type=Path, default=None, help="default: the embedded world")
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--decode", action="append", choices=("greedy", "score"), default=None,
                        help="repeatable (default: greedy and score)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if len(args.model) < 2:
        parser.error("give at least two --model directories")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    dataset = Dataset(args.data or default_world())
    figures = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}",
               "data": str(dataset.root), "split": args.split, "decodes": {}}
    print(f"data {dataset.root} split {args.split}: {len(dataset.instructions(args.split))} instructions, "
          f"{len(args.model)} models")
    for decode in args.decode or ["greedy", "score"]:
        runs = [evaluate(dataset, args.split, model, decode) for model in args.model]
        figures["decodes"][decode] = report(decode, runs)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
