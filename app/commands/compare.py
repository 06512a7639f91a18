"""``langnav compare``: two runs side by side, episodes sorted by the difference, every metric's
difference with its paired confidence interval and p-value.

The two runs are either stored runs (``--run A --run B``, from ``eval --record``, ``loop``, the
studio) or two leaderboard-format results files of one split (``--results A.json --results B.json``,
scored against ``--data``/``--split``: e.g. LangNav's own released outputs against ours).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.data import add_data_arguments, open_dataset
from app.databases import open_db
from app.output import change_text, emit
from core.counterfactual.comparison import COMPARED, RunComparison, compare_runs
from core.errors import ConfigError
from core.eval import read_results, score_entries
from core.eval.significance import CONFIDENCE, SCOPE_NOTE
from storage.browse import compare_stored_runs
from storage.run_differences import RunDifference, differences_text, how_runs_differ


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("compare", help="compare two runs episode by episode (A vs B, sorted by difference)")
    runs = parser.add_mutually_exclusive_group(required=True)
    runs.add_argument("--run", type=int, action="append", help="a stored run id; give exactly two (A then B)")
    runs.add_argument("--results", type=Path, action="append",
                      help="a results JSON file ([{instr_id, trajectory}, ...]); give exactly two (A then B), scored on --data/--split")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL for --run (default sqlite:///$LANGNAV_HOME/studio.db)")
    add_data_arguments(parser)
    parser.add_argument("--metric", default="sr", help=f"sort by this metric's difference: {', '.join(COMPARED)} (default sr)")
    parser.add_argument("--limit", type=int, default=20, help="episodes to list (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.limit < 0:  # rows[:-1] listed every episode but the last
        raise ConfigError("--limit", args.limit, "a number of episodes to list, 0 or more")
    differences: list[RunDifference] = []
    if args.results is not None:
        comparison, split, labels = _compare_results(args)
        names = {"results_a": str(args.results[0]), "results_b": str(args.results[1])}
    else:
        comparison, split, differences = _compare_stored(args)
        labels, names = (f"run {args.run[0]}", f"run {args.run[1]}"), {"run_a": args.run[0], "run_b": args.run[1]}
        names["made_differently"] = [d.as_dict() for d in differences]
    data = comparison.as_dict(args.limit) | names | {"split": split}
    emit(data, args.json, _text(comparison, data, labels, split, args, differences))
    return 0


def _compare_stored(args: argparse.Namespace) -> tuple[RunComparison, str, list[RunDifference]]:
    """The comparison of stored runs A and B, their split, and how they were made differently."""
    if len(args.run) != 2:
        raise ConfigError("--run", args.run, "exactly two runs: --run A --run B")
    db = open_db(args.db, must_exist=True)
    try:
        comparison, split = compare_stored_runs(db, args.run[0], args.run[1], args.metric)
        return comparison, split, how_runs_differ(db, args.run[0], args.run[1])
    finally:
        db.close()


def _compare_results(args: argparse.Namespace) -> tuple[RunComparison, str, tuple[str, str]]:
    if len(args.results) != 2:
        raise ConfigError("--results", [str(p) for p in args.results], "exactly two files: --results A.json --results B.json")
    dataset = open_dataset(args)
    per_episode = []
    for path in args.results:
        _, episodes = score_entries(dataset, args.split, read_results(path, dataset, args.split))
        per_episode.append({instr_id: metrics.as_dict() for instr_id, metrics in episodes.items()})
    return compare_runs(per_episode[0], per_episode[1], args.metric), args.split, (str(args.results[0]), str(args.results[1]))


def metric_line(name: str, comparison: RunComparison) -> str:
    """One metric's line of the comparison (`app.output.change_text`)."""
    return (f"  {name.upper():<5} "
            f"{change_text(name, comparison.means_a[name], comparison.means_b[name], comparison.differences[name])}")


def _text(comparison: RunComparison, data: dict, labels: tuple[str, str], split: str, args: argparse.Namespace,
          differences: list[RunDifference]) -> str:
    unshared = (f" ({data['only_a']} only in A, {data['only_b']} only in B, left out)"
                if data["only_a"] or data["only_b"] else "")
    made = differences_text(differences)
    lines = [f"{labels[0]} (A) vs {labels[1]} (B) on {split}: {data['shared']} shared episode(s){unshared}",
             *([f"  {made}"] if made else []),
             f"  metric  A -> B, B - A, paired {100 * CONFIDENCE:.0f} % CI and two-sided p (is the difference more than noise?);"
             " rates in % (differences in points), NE in metres, as `langnav eval` prints them",
             *(metric_line(m, comparison) for m in COMPARED),
             f"  {data['improved']} improved, {data['worsened']} worsened by {args.metric.upper()}",
             f"  ({SCOPE_NOTE})"]
    for row in comparison.rows[: args.limit]:
        if row.delta(args.metric) == 0:
            break
        lines.append(f"  {row.instr_id:<12} {args.metric} {row.a[args.metric]:.2f} -> {row.b[args.metric]:.2f}")
    return "\n".join(lines)
