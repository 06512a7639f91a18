"""What a Browse text search costs in the studio: `Studio.browse` (the episode rows rebuilt, the
filter over instruction, id and the captions the stored decisions offered, the sort and the table),
on a stored run of a whole split.

    .venv/bin/python bench/bench_browse_search.py [--data ../shared/data/r2r] [--split val_seen] [--repeats 15]

Records a random walk of every instruction of the split into a temporary SQLite database (a
random policy: its decisions offer real captions, and no model is needed), then times searches
that match many episodes, few, and none, and the parts alone; prints what it measured with the
machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import times_ms  # noqa: E402
from app.studio import StudioConfig  # noqa: E402
from app.studio.callbacks import Studio  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.eval.browse import RowFilter, filter_rows  # noqa: E402
from core.policy import RandomPolicy  # noqa: E402
from core.world import Dataset  # noqa: E402
from storage import ModelInfo, open_database, record_run  # noqa: E402

SEARCHES = ("", "staircase", "zzqx")  # everything, a word in some captions and instructions, nothing


def _ms(function, repeats: int) -> tuple[float, float]:
    """(median, fastest) wall time of ``function()`` in ms over ``repeats`` calls, after one warm-up."""
    times = times_ms(function, repeats)
    return statistics.median(times), min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default=os.environ.get("LANGNAV_R2R_DIR", "../shared/data/r2r"))
    parser.add_argument("--split", default="val_seen")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    dataset = Dataset(args.data)
    with tempfile.TemporaryDirectory() as folder:
        db = open_database(f"sqlite:///{folder}/browse.db")
        rollouts = run_rollouts(dataset, dataset.instructions(args.split), RandomPolicy(1))
        metrics, _ = score_rollouts(dataset, args.split, rollouts)
        run_id = record_run(db, dataset, ModelInfo("random", revision="seed=1"), args.split, "greedy", rollouts, metrics)
        studio = Studio(StudioConfig(dataset=dataset, database=db, policy_factory=lambda: None))
        rows = studio.episode_rows(run_id)
        print(f"{args.data} {args.split}: run of {len(rows)} episodes, {sum(len(r.offered.shown) for r in rows)} "
              f"offered captions (distinct per episode); {platform.machine()}, {os.cpu_count()} CPUs, "
              f"Python {platform.python_version()}")
        for text in SEARCHES:
            shown = len(studio.browse(run_id, "all", text, "", False, "instr_id", False)[0])
            median, low = _ms(lambda: studio.browse(run_id, "all", text, "", False, "instr_id", False), args.repeats)
            print(f"  Studio.browse {text!r:12} median {median:7.1f} ms  (fastest {low:6.1f})  {shown} shown")
        median, low = _ms(lambda: studio.episode_rows(run_id), args.repeats)
        print(f"  episode_rows alone      median {median:7.1f} ms  (fastest {low:6.1f})")
        for text in SEARCHES[1:]:
            median, low = _ms(lambda: filter_rows(rows, RowFilter(text=text)), args.repeats)
            print(f"  filter_rows {text!r:12}  median {median:7.2f} ms  (fastest {low:6.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
