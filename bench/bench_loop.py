"""The correction loop, measured in the embedded world: blame → reviewed corrections → LoRA →
re-evaluate on the same split and on a disjoint one.

    .venv/bin/python bench/bench_loop.py --data WORLD --model MODEL [--split val_unseen]
        [--disjoint val_seen] [--limit N] [--epochs 2] [--lora 8] [--replay N] --work DIR

1. evaluate MODEL on the first ``--limit`` instructions of ``--split`` and store run A
   (`storage.evaluated.ensure_run`, a SQLite database under DIR);
2. ``langnav blame --run A``;
3. a *simulated reviewer*: for every blamed failure, each blamed caption that the ledger says is
   truly corrupted is corrected to the ledger's true caption (what a person looking at the view
   would write); blamed captions that are not corrupted are left alone (a reviewer rejects them).
   The corrections are recorded as correction edits in set ``reviewed``, submitted and accepted;
4. ``langnav loop --set reviewed --run A --allow-eval-splits --disjoint-split DISJOINT``:
   LoRA on the corrected demonstrations (plus ``--replay`` N rehearsal records of the train
   split), run B on the same instructions; with ``--corrected-captions``, the same instructions
   read through the corrections (base model: run C; adapter: run D); base vs adapter on the
   disjoint split; prints the four comparisons with run A;
5. the ceiling: the base model on the split with *every* ledger corruption of its houses restored
   (a perfect captioner, `core.counterfactual.true_captions`; ``langnav eval --true-captions``),
   against the world's captions.

With ``--allow-eval-splits`` the demonstrations come from the evaluated split's own paths, so the
same-split change measures training on those paths with corrected captions; the disjoint split is
the held-out check.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.cli import main as cli  # noqa: E402
from app.commands.loop import comparison_line  # noqa: E402
from core.counterfactual import true_captions, truth_for  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.world import Dataset  # noqa: E402
from storage import ModelInfo, blame_report, open_database, propose_fixes, review_item, set_items, submit_set  # noqa: E402
from storage.evaluated import ensure_run  # noqa: E402


def run_cli(argv: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli(argv)
    if code != 0:
        raise SystemExit(f"langnav {' '.join(argv)} failed with exit code {code}")
    return json.loads(out.getvalue())


def perfect_captioner(dataset: Dataset, policy, split: str, limit: int | None, run_a_means: dict) -> dict:
    """SR/SPL of ``policy`` on the split's first ``limit`` instructions with every ledger
    corruption of their houses restored to its true text, beside run A's (the same instructions
    with the world's captions, already evaluated)."""
    instructions = dataset.instructions(split)[:limit]
    restored = true_captions(dataset, {e.scan for e, _ in instructions})
    after, _ = score_rollouts(dataset, split, run_rollouts(dataset, instructions, policy, restored))
    return {"restored": len(restored.overrides), "sr_a": run_a_means["sr"], "spl_a": run_a_means["spl"],
            "sr": after["sr"], "spl": after["spl"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--disjoint", default="val_seen")
    parser.add_argument("--decode", default="greedy")
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--epochs", default="2")
    parser.add_argument("--lora", default="8")
    parser.add_argument("--replay", default="0", help="langnav loop --replay N: rehearsal records mixed in")
    parser.add_argument("--work", type=Path, required=True, help="a new directory for the database, export and adapter")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from core.policy.lm import load_lm_policy

    args.work.mkdir(parents=True, exist_ok=False)
    url = f"sqlite:///{args.work / 'studio.db'}"
    dataset = Dataset(args.data)
    truth = truth_for(dataset)
    if truth is None:
        raise SystemExit(f"{args.data} has no ledger: the simulated reviewer needs the embedded world")
    db = open_database(url)
    started = time.perf_counter()
    policy = load_lm_policy(args.model, decode=args.decode)
    run_a, _ = ensure_run(db, dataset, policy, ModelInfo(args.model.name, str(args.model)), args.split, args.decode, args.limit)
    blame = run_cli(["blame", "--run", str(run_a), "--db", url, "--json"])
    fixes = []
    for episode in blame_report(db, blame["report"]).episodes:
        for view in episode["blamed"]:
            key = (view["scan"], view["viewpoint"], view["view"])
            corruption = truth.corruption(key)
            if corruption is not None:
                fixes.append((key, corruption.true_text, f"review of blame {episode['instr_id']}: ledger true caption"))
    ids = propose_fixes(db, dataset, fixes, "reviewed", "simulated-reviewer")
    submit_set(db, "reviewed")
    for item in set_items(db, "reviewed"):
        review_item(db, "reviewed", item.edit.id, "accepted", "simulated-reviewer")
    db.close()
    loop = run_cli(["loop", "--set", "reviewed", "--run", str(run_a), "--db", url, "--out", str(args.work / "loop"),
                    "--allow-eval-splits", "--disjoint-split", args.disjoint, "--epochs", args.epochs, "--lora", args.lora,
                    "--replay", args.replay, "--corrected-captions",
                    *(["--limit", str(args.limit)] if args.limit else []), "--json"])
    summary = blame["summary"]
    print(f"run A {run_a}: {args.split}, {summary['failures']} failures blamed; {len(fixes)} blamed captions truly corrupted "
          f"-> {len(ids)} accepted corrections; {loop['train_examples']} training examples + {loop['replay_examples']} replayed")
    arms = ((args.split + " (same split, adapter)", "same_split"),
            (args.split + " (corrected captions, base model)", "captions_fixed"),
            (args.split + " (corrected captions + adapter)", "captions_fixed_adapter"),
            (args.disjoint + " (disjoint, adapter)", "disjoint"))
    for label, key in arms:
        print(comparison_line(label, loop[key]).strip())
    ceiling = perfect_captioner(dataset, policy, args.split, args.limit, loop["same_split"]["means_a"])
    print(f"{args.split} (every corrupted caption of its houses restored, base model: a perfect captioner): "
          f"SR {100 * ceiling['sr_a']:.1f} -> {100 * ceiling['sr']:.1f}; SPL {100 * ceiling['spl_a']:.1f} -> "
          f"{100 * ceiling['spl']:.1f}; {ceiling['restored']} captions restored")
    print(f"total {time.perf_counter() - started:.0f} s")
    (args.work / "figures.json").write_text(json.dumps({"blame": summary, "corrections": len(ids), "loop": loop,
                                                        "perfect_captioner": ceiling}, indent=1) + "\n")


if __name__ == "__main__":
    main()
