"""``langnav score``: metrics of any leaderboard-format results file."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.data import add_data_arguments, open_dataset
from app.output import emit, metric_intervals, metrics_table
from core.errors import NoGoalError
from core.eval import read_results, score_entries


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("score", help="metrics (NE, SR, OSR, SPL, TL, nDTW, SDTW) of a results file")
    add_data_arguments(parser)
    parser.add_argument("results", type=Path, help="results JSON: [{instr_id, trajectory}, ...]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    dataset = open_dataset(args)
    if not dataset.has_goals(args.split):
        raise NoGoalError(f"{args.results}: nothing to score against: split {args.split} of {dataset.root} has no goals "
                          "(LANGNAV_FORMAT §1; its results file is a submission for the leaderboard's server)")
    entries = read_results(args.results, dataset, args.split)
    metrics, per_episode = score_entries(dataset, args.split, entries)
    intervals = metric_intervals(per_episode)
    total = len(dataset.instructions(args.split))
    payload = {"results": str(args.results), "split": args.split, "metrics": metrics, "intervals": intervals,
               "instructions_in_split": total}
    covered = "" if len(entries) == total else f" (covers {len(entries)} of the split's {total} instructions)"
    emit(payload, args.json, f"{args.results} on {args.split}{covered}\n{metrics_table(metrics, intervals)}")
    return 0
