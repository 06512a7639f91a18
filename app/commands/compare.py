"""``langnav compare``: two stored runs side by side, episodes sorted by the difference."""

from __future__ import annotations

import argparse

from app.output import emit
from core.counterfactual.comparison import COMPARED, compare_runs
from core.errors import ConfigError, LangNavError
from storage import open_database, run_source
from storage.browse import run_episodes


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("compare", help="compare two stored runs episode by episode (A vs B, sorted by difference)")
    parser.add_argument("--run", type=int, action="append", required=True, help="a run id; give exactly two (A then B)")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--metric", default="sr", help=f"sort by this metric's difference: {', '.join(COMPARED)} (default sr)")
    parser.add_argument("--limit", type=int, default=20, help="episodes to list (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def _metrics(db, run_id: int) -> dict[str, dict[str, float]]:
    return {e.instr_id: {"sr": float(e.success), "spl": e.spl, "ne": e.ne, "ndtw": e.ndtw} for e in run_episodes(db, run_id)}


def run(args: argparse.Namespace) -> int:
    if len(args.run) != 2:
        raise ConfigError("--run", args.run, "exactly two runs: --run A --run B")
    db = open_database(args.db)
    try:
        a, b = (run_source(db, r) for r in args.run)
        if a.split != b.split:
            raise LangNavError(f"run {a.run_id} is on split {a.split!r} and run {b.run_id} on {b.split!r}: compare runs of one split")
        comparison = compare_runs(_metrics(db, a.run_id), _metrics(db, b.run_id), args.metric)
    finally:
        db.close()
    data = comparison.as_dict(args.limit) | {"run_a": a.run_id, "run_b": b.run_id, "split": a.split}
    lines = [f"run {a.run_id} (A) vs run {b.run_id} (B) on {a.split}: {data['shared']} shared episode(s)",
             "  " + "  ".join(f"{m.upper()} {comparison.means_a[m]:.3f} -> {comparison.means_b[m]:.3f} ({data['delta'][m]:+.3f})"
                              for m in COMPARED),
             f"  {data['improved']} improved, {data['worsened']} worsened by {args.metric.upper()}"]
    for row in comparison.rows[: args.limit]:
        if row.delta(args.metric) == 0:
            break
        lines.append(f"  {row.instr_id:<12} {args.metric} {row.a[args.metric]:.2f} -> {row.b[args.metric]:.2f}")
    emit(data, args.json, "\n".join(lines))
    return 0
