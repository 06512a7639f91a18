"""Counterfactual benchmark: flip-search throughput and blame figures on a split's failures.

    .venv/bin/python bench/bench_counterfactual.py [--data DIR] [--model DIR] [--split val_unseen]
        [--decode greedy] [--limit N] [--failures N] [--rule 'OLD -> NEW' ...]

Defaults: the embedded default world (built under $LANGNAV_HOME/world if missing) and the
shipped default model (assets/default_model). Steps:

1. roll the model out over the first ``--limit`` instructions of the split (KV-cached engine);
2. blame the first ``--failures`` failures (`core.counterfactual.blame_run`): occlusion, flip
   search over every candidate edit at the first wrong step, re-rollout under the best fix;
3. print: candidate edits evaluated per second by the flip search (edits / search seconds, each
   edit one re-decision through the engine; the unedited decision is not counted), the share of
   failures fixed by one caption edit (with and without the ledger's restore edit), re-rollout
   success, and — in a generated world — ledger precision/recall of blame, and where the
   corrupted captions of the first wrong steps sit: per corruption kind, how many views, their
   median occlusion influence (|Δ log p| of the decision when the caption is neutralised) against
   clean captions', and whether the view is the model's choice, the teacher's, or another; and
   the paper's experiment: every corrupted caption of each first wrong step restored to its true
   text, how many decisions then become the teacher's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.commands.blame import culprit_line  # noqa: E402
from app.data import default_world  # noqa: E402
from core.counterfactual import blame_run, failed_rollouts, parse_rules, redecide, truth_for  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.world import Dataset  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--model", type=Path, default=None, help="default: assets/default_model")
    parser.add_argument("--adapter", type=Path, default=None)
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--decode", default="greedy", choices=("greedy", "score"))
    parser.add_argument("--limit", type=int, default=None, help="instructions to roll out (default all)")
    parser.add_argument("--failures", type=int, default=None, help="failures to blame (default all)")
    parser.add_argument("--rule", action="append", default=[], help="user replacement rules for the flip search")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    from core.policy.lm import load_lm_policy

    dataset = Dataset(args.data or default_world())
    policy = load_lm_policy(args.model, args.adapter, decode=args.decode)
    instructions = dataset.instructions(args.split)[: args.limit]
    started = time.perf_counter()
    rollouts = run_rollouts(dataset, instructions, policy)
    rollout_seconds = time.perf_counter() - started
    metrics, _ = score_rollouts(dataset, args.split, rollouts)
    failures = failed_rollouts(dataset, args.split, rollouts)
    started = time.perf_counter()
    truth = truth_for(dataset)
    report = blame_run(dataset, args.split, failures, policy, policy, truth, parse_rules(args.rule),
                       limit=args.failures)
    blame_seconds = time.perf_counter() - started
    summary = report.summary()
    edits = sum(len(b.search.outcomes) for b in report.blames)
    search_seconds = sum(b.search.seconds for b in report.blames)
    figures = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}",
        "data": str(dataset.root), "model": str(policy.model_dir), "decode": args.decode, "split": args.split,
        "instructions": len(instructions), "rollout_seconds": rollout_seconds, "metrics": metrics,
        "failures": len(failures), "blamed": summary["blamed"], "blame_seconds": blame_seconds,
        "edits_evaluated": edits, "search_seconds": search_seconds,
        "edits_per_second": edits / search_seconds if search_seconds else None,
        "summary": summary,
    }
    print(f"data {figures['data']} split {args.split}: {len(instructions)} instructions rolled out in "
          f"{rollout_seconds:.1f} s; SR {100 * metrics.get('sr', 0):.1f}%; {len(failures)} failures")
    print(f"blame of {summary['blamed']} failures in {blame_seconds:.1f} s; flip search: {edits} candidate edits in "
          f"{search_seconds:.1f} s = {figures['edits_per_second'] or 0:.1f} edits/s")
    print(f"fixed by one caption edit: {summary['fixable']}/{summary['blamed']} ({100 * (summary['fixable_share'] or 0):.1f}%); "
          f"without the ledger: {summary['fixable_without_truth']} ({100 * (summary['fixable_without_truth_share'] or 0):.1f}%); "
          f"re-rollout succeeds: {summary['rerollout_success']} ({100 * (summary['rerollout_success_share'] or 0):.1f}%)")
    print(f"fixes by kind: {summary['fix_kinds']}")
    ledger = summary.get("ledger")
    if ledger:
        p, r = ledger["precision"], ledger["recall"]
        base = ledger["base_rate"]
        print(f"ledger: precision {p if p is None else round(100 * p, 1)}% (a caption picked at random: "
              f"{base if base is None else round(100 * base, 1)}%), recall {r if r is None else round(100 * r, 1)}% "
              f"({ledger['hits']} hits, {ledger['blamed_views']} blamed, {ledger['corrupted_views']} corrupted views at "
              f"{ledger['steps_with_corruption']} first wrong steps; restore fixes {ledger['restore_fixes']})")
        pc = ledger["precision_where_corrupted"]
        print(f"at the {ledger['steps_with_corruption']} first wrong steps showing a corrupted caption: blame precision "
              f"{pc if pc is None else round(100 * pc, 1)}%, fixable by one edit {ledger['fixable_where_corrupted']}")
        print("precision by what chose the blamed views: " + ", ".join(
            f"{basis} {v['hits']}/{v['blamed_views']}" for basis, v in ledger["by_basis"].items()))
        print(culprit_line(ledger["culprits"]).strip())
        figures["corruptions"] = corruption_roles(report.blames, truth)
        for kind, row in figures["corruptions"].items():
            print(f"  {kind:>20}: {row['views']:4d} views, median |dlog p| when occluded {row['median_influence']:.3f}, "
                  f"chosen {row['chosen']}, teacher's {row['teacher']}, other {row['other']}")
        figures["restore_all"] = restore_all(blames=report.blames, truth=truth, decider=policy)
        ra = figures["restore_all"]
        print(f"restoring every corrupted caption of the first wrong step (the paper's 'fix the wrong captions'): "
              f"{ra['steps']} steps, the decision changes at {ra['changed']}, becomes the teacher's at {ra['teacher']} "
              f"({ra['teacher_share'] if ra['teacher_share'] is None else round(100 * ra['teacher_share'], 1)}%); where a "
              f"corrupted caption is the chosen or the teacher's view: {ra['teacher_on_path']}/{ra['steps_on_path']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1, default=str) + "\n", encoding="utf-8")


def restore_all(blames, truth, decider) -> dict:
    """At every blamed first wrong step that shows a corrupted caption: re-decide with all of them
    restored to their true text (`core.counterfactual.redecide`, episode scope, so the history
    reads them too) and count the decisions that change and those that become the teacher's;
    also for the steps where a corrupted caption is the chosen or the teacher's view."""
    counts = {"steps": 0, "changed": 0, "teacher": 0, "steps_on_path": 0, "teacher_on_path": 0}
    for blame in blames:
        if not blame.corrupted:
            continue
        context = blame.context
        result = redecide(decider, context, {key: truth.corruption(key).true_text for key in blame.corrupted},
                          before=blame.search.before)
        keys = {context.view_key(i) for i in (context.recorded_choice, context.teacher_choice) if i is not None}
        on_path = bool(keys & set(blame.corrupted))
        to_teacher = result.after.choice == context.teacher_choice
        counts["steps"] += 1
        counts["changed"] += result.flipped
        counts["teacher"] += to_teacher
        counts["steps_on_path"] += on_path
        counts["teacher_on_path"] += on_path and to_teacher
    counts["teacher_share"] = counts["teacher"] / counts["steps"] if counts["steps"] else None
    return counts


def corruption_roles(blames, truth) -> dict[str, dict]:
    """Per corruption kind ("clean" for the rest) at the blamed first wrong steps: views, median
    occlusion influence, and how many are the model's chosen view, the teacher's, or another."""
    rows: dict[str, dict] = {}
    for blame in blames:
        chosen, teacher = blame.context.recorded_choice, blame.context.teacher_choice
        for influence in blame.occlusion.influences:
            corruption = truth.corruption(influence.key)
            row = rows.setdefault(corruption.kind if corruption else "clean",
                                  {"views": 0, "influences": [], "chosen": 0, "teacher": 0, "other": 0})
            row["views"] += 1
            row["influences"].append(abs(influence.delta_logp) if math.isfinite(influence.delta_logp) else math.inf)
            role = "chosen" if chosen in influence.candidates else "teacher" if teacher in influence.candidates else "other"
            row[role] += 1
    for row in rows.values():
        row["median_influence"] = statistics.median(row.pop("influences"))
    return dict(sorted(rows.items()))


if __name__ == "__main__":
    main()
