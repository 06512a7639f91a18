"""``langnav compare``: two stored runs side by side, episodes sorted by the difference."""

from __future__ import annotations

import argparse

from app.output import emit
from core.counterfactual.comparison import COMPARED
from core.errors import ConfigError
from core.eval.significance import CONFIDENCE
from storage import open_database
from storage.browse import compare_stored_runs


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("compare", help="compare two stored runs episode by episode (A vs B, sorted by difference)")
    parser.add_argument("--run", type=int, action="append", required=True, help="a run id; give exactly two (A then B)")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--metric", default="sr", help=f"sort by this metric's difference: {', '.join(COMPARED)} (default sr)")
    parser.add_argument("--limit", type=int, default=20, help="episodes to list (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if len(args.run) != 2:
        raise ConfigError("--run", args.run, "exactly two runs: --run A --run B")
    db = open_database(args.db)
    try:
        comparison, split = compare_stored_runs(db, args.run[0], args.run[1], args.metric)
    finally:
        db.close()
    run_a, run_b = args.run
    data = comparison.as_dict(args.limit) | {"run_a": run_a, "run_b": run_b, "split": split}
    lines = [f"run {run_a} (A) vs run {run_b} (B) on {split}: {data['shared']} shared episode(s)",
             f"  metric  A -> B, B - A, paired {100 * CONFIDENCE:.0f} % CI and two-sided p (is the difference more than noise?)",
             *(f"  {m.upper():<5} {comparison.means_a[m]:.3f} -> {comparison.means_b[m]:.3f}, {comparison.differences[m].describe()}"
               for m in COMPARED),
             f"  {data['improved']} improved, {data['worsened']} worsened by {args.metric.upper()}"]
    for row in comparison.rows[: args.limit]:
        if row.delta(args.metric) == 0:
            break
        lines.append(f"  {row.instr_id:<12} {args.metric} {row.a[args.metric]:.2f} -> {row.b[args.metric]:.2f}")
    emit(data, args.json, "\n".join(lines))
    return 0
