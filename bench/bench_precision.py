"""What ``--dtype`` (and ``--device``) changes: one model rolled out in each precision, on each
device, over the same instructions.

    .venv/bin/python bench/bench_precision.py [--model DIR] [--data DIR] [--split val_unseen]
        [--limit 100] [--decode score] [--dtype float32 --dtype bfloat16 ...] [--device cpu --device cuda ...]
        [--json OUT.json]

Default: the shipped model on the embedded world's val_unseen (built under $LANGNAV_HOME when
missing), its first 100 instructions, in float32, bfloat16 and float16. For each precision it
prints the weights' memory (`core.policy.precision.weights_bytes`), SR / SPL, the mean decision
time, and against the first precision (float32 by default): how many episodes took the same
path, and over the decisions both took at the same place (each episode's common prefix of
steps), how often the choice and the greedy text agree and how far every option's probability
moved (median and largest |Δp|, and |Δ log p| of the options' summed log-probabilities). The
decision times are wall times on whatever machine runs it: compare them within one run only.
With ``--device`` given (repeatable; default the CPU alone) every precision runs on every device,
the first precision on the first device being the reference: ``--device cpu --device cuda
--dtype float32`` is the check that a GPU decides as the CPU does, and how much faster.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_counterfactual import default_world  # noqa: E402

from app.prompt_settings import prompt_options  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.world import Dataset  # noqa: E402


def roll_out(dataset: Dataset, split: str, model: Path, decode: str, dtype: str, limit: int, device: str = "cpu") -> dict:
    """The rollouts of ``model`` loaded in ``dtype`` on ``device``, their metrics and the mean decision time."""
    from core.policy.lm import default_model_dir, load_lm_policy
    from core.policy.precision import weights_bytes

    options, _ = prompt_options(None, model)
    policy = load_lm_policy(model, decode=decode, dtype=dtype, device=device)
    instructions = dataset.instructions(split)[:limit]
    started = time.perf_counter()
    rollouts = run_rollouts(dataset, instructions, policy, options=options)
    seconds = time.perf_counter() - started
    metrics, _ = score_rollouts(dataset, split, rollouts)
    decisions = sum(len(r.steps) for r in rollouts)
    root = model if model else default_model_dir()
    return {"dtype": dtype, "device": str(policy.engine.device), "loaded_as": policy.dtype, "weights_mib": weights_bytes(root, dtype) / 2 ** 20,
            "sr": metrics["sr"], "spl": metrics["spl"], "decisions": decisions,
            "ms_per_decision": 1000 * seconds / max(decisions, 1), "rollouts": rollouts}


def agreement(reference: list, other: list) -> dict:
    """How ``other``'s rollouts agree with ``reference``'s: same paths, and over each episode's
    common prefix of steps (the same place, the same history) choices, greedy texts and moves."""
    same_path = sum(a.trajectory == b.trajectory for a, b in zip(reference, other))
    choices = texts = compared = 0
    moved_p, moved_logp = [], []
    for a, b in zip(reference, other):
        for step_a, step_b in zip(a.steps, b.steps):
            if step_a.viewpoint != step_b.viewpoint or step_a.view != step_b.view:
                break
            compared += 1
            choices += step_a.choice == step_b.choice
            texts += step_a.details["greedy_text"] == step_b.details["greedy_text"]
            for x, y in zip(step_a.details["scores"], step_b.details["scores"]):
                moved_p.append(abs(x["probability"] - y["probability"]))
                moved_logp.append(abs(x["logp_sum"] - y["logp_sum"]))
            if step_a.choice != step_b.choice:
                break  # the next step is at another place
    return {"episodes": len(reference), "same_path": same_path, "decisions_compared": compared,
            "same_choice": choices, "same_greedy_text": texts,
            "median_abs_dp": statistics.median(moved_p) if moved_p else None, "max_abs_dp": max(moved_p, default=None),
            "median_abs_dlogp": statistics.median(moved_logp) if moved_logp else None,
            "max_abs_dlogp": max(moved_logp, default=None)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=None, help="a causal LM directory (default: the shipped model)")
    parser.add_argument("--data", type=Path, default=None, help="dataset directory (default: the embedded world)")
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--limit", type=int, default=100)
    parser.add_argument("--decode", default="score", choices=("greedy", "score"))
    parser.add_argument("--dtype", action="append", default=None, help="repeatable (default float32, bfloat16, float16)")
    parser.add_argument("--device", action="append", default=None, help="repeatable (default cpu): every --dtype on each")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    dataset = Dataset(args.data or default_world())
    dtypes = args.dtype or ["float32", "bfloat16", "float16"]
    print(f"{platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"{args.model or 'shipped model'} on {dataset.root} {args.split}, first {args.limit} instructions, "
          f"--decode {args.decode}")
    devices = args.device or ["cpu"]
    results = [roll_out(dataset, args.split, args.model, args.decode, d, args.limit, device) for device in devices for d in dtypes]
    for result in results:
        where = f" on {result['device']}" if len(devices) > 1 else ""
        line = (f"{result['dtype']:>9}{where} (loaded as {result['loaded_as']}): weights {result['weights_mib']:.1f} MiB, "
                f"SR {100 * result['sr']:.1f} SPL {100 * result['spl']:.1f}, {result['decisions']} decisions, "
                f"{result['ms_per_decision']:.1f} ms each")
        if result is not results[0]:
            result["against_first"] = agreement(results[0]["rollouts"], result["rollouts"])
            a = result["against_first"]
            line += (f"\n           vs {results[0]['dtype']}{f' on ' + results[0]['device'] if where else ''}: {a['same_path']}/{a['episodes']} same paths; of "
                     f"{a['decisions_compared']} decisions at the same place {a['same_choice']} same choice, "
                     f"{a['same_greedy_text']} same greedy text; |dp| median {a['median_abs_dp']:.2g} max "
                     f"{a['max_abs_dp']:.2g}; |d log p| median {a['median_abs_dlogp']:.2g} max {a['max_abs_dlogp']:.2g}")
        print(line)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {peak:.0f} MiB")
    if any(d.startswith("cuda") for d in devices):
        import torch

        print(f"peak CUDA memory allocated: {torch.cuda.max_memory_allocated() / 2 ** 20:.0f} MiB")
    if args.json:
        args.json.write_text(json.dumps([{k: v for k, v in r.items() if k != "rollouts"} for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
