"""The studio's Browse and Corrections callbacks on a grown database, the code before and after
side by side: a real R2R split's run with a large edit log and many correction sets.

    .venv/bin/python bench/bench_studio_scale.py [--data ../shared/data/r2r] [--split val_seen]
        [--edits 100000] [--records 10000] [--repeats 5] [--export] [--db URL]

Records a random walk of every instruction of the split into a temporary SQLite database (or the
empty database at ``--db``, e.g. ``postgresql+psycopg://user@/name?host=/socket/dir``; its
decisions offer real captions; no model is needed), appends ``--edits`` edit events and 11
correction sets as bench/bench_storage.py makes them (``--records`` accepted items in one set,
three times as many items spread over ten others), then times, each median of ``--repeats``:

* a Browse filter change (`Studio.browse`): *before*, the run's episode rows rebuilt on every
  call, the edit marks reading the whole edit log and the steps at the corrected viewpoints
  (`Studio._rows_of_run` with a fresh `storage.chains.ChainLog` and no view offerings: what
  `episode_rows` did);
  *after*, the rows kept while `storage.browse.rows_key` is unchanged;
* the first Browse change after one more edit (the rows rebuilt once): *before*, the edit marks
  folding the whole edit log and reading the steps at every corrected view's viewpoint; *after*,
  the studio's kept fold (`storage.chains.ChainLog`) folding only the events since its last
  rebuild, and the run's `storage.browse.view_offerings` read once; and whether the rows equal a
  fresh studio's;
* the Corrections tab's edit log (`Curation.log_table`, its newest 500 events): *before*, every
  item of every set read for the "in sets" column (the loop reproduced here); *after*, the
  items of the shown edits only (`storage.corrections.memberships`);
* a set's items table (`Curation.items`): *before*, every item of the largest set; *after*,
  its first `app.studio.curation.ITEMS_SHOWN`;
* Replay's newer-edits poll (`app.studio.replay_panel.poll_newer`, one tick of one open page):
  with nothing logged since its last tick (the log's key of the episode's scan only); checking in full, on the first
  episode with nothing newer and with a teammate's edit of one of its views logged since, and on
  the episode whose views the log edits most;
* the Compare tab (`Compare.compare`) of the run against a second random run of the split;
* with ``--export``, `storage.export.export_set` of the largest set once (what ``langnav export``
  runs; one process), wall time.

Prints the figures with the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from sqlalchemy import select  # noqa: E402

from bench_storage import decisions, insert_curation, insert_edits  # noqa: E402
from timing import times_ms  # noqa: E402
from app.studio import StudioConfig  # noqa: E402
from app.studio.callbacks import Studio  # noqa: E402
from app.studio.compare import Compare  # noqa: E402
from app.studio.curation import Curation, items_table  # noqa: E402
from app.studio.replay_panel import poll_newer  # noqa: E402
from app.studio.session import Session  # noqa: E402
from app.studio.views import shown_cells  # noqa: E402
from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.policy import RandomPolicy  # noqa: E402
from core.world import Dataset  # noqa: E402
from storage import ModelInfo, open_database, record_run  # noqa: E402
from storage.browse import rows_key, set_names  # noqa: E402
from storage.chains import ChainLog  # noqa: E402
from storage.corrections import review_histories, set_items  # noqa: E402
from storage.edits import list_edits, record_edit  # noqa: E402
from storage.episode_edits import episode_history  # noqa: E402
from storage.export import export_set  # noqa: E402
from storage.schema import RunRow  # noqa: E402


def _ms(function: Callable[[], Any], repeats: int, warm: bool = True) -> float:
    """Median wall time of ``function()`` in ms over ``repeats`` calls (after one warm-up call)."""
    return statistics.median(times_ms(function, repeats, warm))


def log_table_before(curation: Curation, limit: int = 500) -> list[list[Any]]:
    """The edit log as `Curation.log_table` made it before 18 Dec: every set's items read."""
    memberships: dict[int, list[str]] = {}
    for name in set_names(curation.db):
        for item in set_items(curation.db, name):
            memberships.setdefault(item.edit.id, []).append(f"{name}: {item.status}/{item.review}")
    return shown_cells([[e.id, e.created_at.strftime("%Y-%m-%d %H:%M:%S"), e.action, e.scope, f"{e.viewpoint} view {e.view}",
                         e.old_text, e.new_text, e.author, "; ".join(memberships.get(e.id, []))]
                        for e in list_edits(curation.db, limit=limit)])


def second_run(db: Any, dataset: Dataset, split: str) -> int:
    """Another random run of ``split`` (seed 2), for Compare."""
    rollouts = run_rollouts(dataset, dataset.instructions(split), RandomPolicy(2))
    metrics, _ = score_rollouts(dataset, split, rollouts)
    return record_run(db, dataset, ModelInfo("random", revision="seed=2"), split, "greedy", rollouts, metrics)


def grown_database(dataset: Dataset, split: str, url: str, edits: int, records: int) -> tuple[Any, int]:
    """A database with a random run of ``split`` and the edit log and sets (see the module docstring)."""
    db = open_database(url)
    rollouts = run_rollouts(dataset, dataset.instructions(split), RandomPolicy(1))
    metrics, _ = score_rollouts(dataset, split, rollouts)
    run_id = record_run(db, dataset, ModelInfo("random", revision="seed=1"), split, "greedy", rollouts, metrics)
    rng = random.Random(0)
    with db.read() as session:
        dataset_id = session.scalar(select(RunRow.dataset_id).where(RunRow.id == run_id))
    groups, authors = insert_edits(db, dataset_id, decisions(db), edits, rng)
    insert_curation(db, groups, authors, edits, min(records, len(groups)), rng)
    return db, run_id


def time_poll(studio: Studio, session: Session, run_id: int, repeats: int) -> None:
    """Print what one tick of Replay's newer-edits poll costs (see the module docstring): with its
    mark (nothing logged since its last tick: the log's key of the episode's scan only) and without (the full check)."""
    mark = studio.log_key(session)
    marked = _ms(lambda: poll_newer(studio, session, "", mark), repeats)
    quiet = _ms(lambda: poll_newer(studio, session, ""), repeats)
    context, _ = studio._context(session)  # noqa: SLF001
    key = context.view_key(0)
    record_edit(studio.db, studio.dataset, *key, "a teammate's newer caption", scope="correction", author="teammate",
                parent_id=session.heads.get(("correction", *key)))
    newer = _ms(lambda: poll_newer(studio, session, ""), repeats)
    ids = [row.instr_id for row in studio.episode_rows(run_id)]
    busiest = max(ids[:200], key=lambda instr_id: len(episode_history(studio.db, run_id, instr_id)))
    events = len(episode_history(studio.db, run_id, busiest))
    other = studio.open(Session(), run_id, busiest)
    most = _ms(lambda: poll_newer(studio, other, ""), repeats)
    print(f"  Replay poll tick: {marked:6.1f} ms (nothing logged since the last tick)   full check {quiet:6.1f} ms "
          f"(nothing newer)  {newer:6.1f} ms (a teammate's edit logged since)  {most:6.1f} ms ({busiest}, of the "
          f"first 200 the episode with the most events on its views: {events})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default=os.environ.get("LANGNAV_R2R_DIR", "../shared/data/r2r"))
    parser.add_argument("--split", default="val_seen")
    parser.add_argument("--edits", type=int, default=100_000)
    parser.add_argument("--records", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--db", default=None, help="an empty database to fill (default: a fresh SQLite file in a temp dir)")
    parser.add_argument("--export", action="store_true", help="also time an export of the largest set (tens of seconds)")
    args = parser.parse_args()
    dataset = Dataset(args.data)
    with tempfile.TemporaryDirectory() as folder:
        db, run_id = grown_database(dataset, args.split, args.db or f"sqlite:///{folder}/scale.db", args.edits, args.records)
        config = StudioConfig(dataset=dataset, database=db, policy_factory=lambda: None)
        studio, curation = Studio(config), Curation(config)
        split = args.split
        sets = {name: len(set_items(db, name)) for name in set_names(db)}
        largest = max(sets, key=sets.get)
        print(f"{args.data} {args.split}: run of {len(studio.episode_rows(run_id))} episodes, {args.edits:,} edits, "
              f"{len(sets)} sets of {sum(sets.values()):,} items (largest {largest!r}: {sets[largest]:,}); "
              f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
              f"1-min load {os.getloadavg()[0]:.2f}; {db.dialect}")
        print(f"  storage.browse.rows_key  {_ms(lambda: rows_key(db, run_id), args.repeats):8.1f} ms")
        old = Studio(config)  # before: the whole edit log folded and the corrected views' steps read on each rebuild
        old._offerings = lambda run, key: None  # noqa: SLF001

        def old_rows() -> list:
            old._chains = ChainLog()  # noqa: SLF001
            return list(old._rows_of_run(run_id, split, rows_key(db, run_id)))  # noqa: SLF001
        for sort, text in (("instr_id", ""), ("ne", "kitchen")):
            before = _ms(lambda: studio.browse(run_id, "all", text, "", False, sort, True, rows=old_rows()), args.repeats)
            after = _ms(lambda: studio.browse(run_id, "all", text, "", False, sort, True), args.repeats)
            print(f"  Browse sort {sort!r:10} search {text!r:10}  before {before:8.1f} ms   after {after:7.1f} ms")
        session = studio.open(Session(), run_id, studio.episode_rows(run_id)[0].instr_id)
        texts = iter(f"a wooden door number {k}" for k in range(10 * args.repeats))

        def edit_and_browse(on: Studio) -> None:
            on.apply_edit(session, 0, next(texts), "probe", "bench")
            on.browse(run_id, "all", "", "", False, "instr_id", False, rows=old_rows() if on is old else None)
        before = _ms(lambda: edit_and_browse(old), args.repeats, warm=False)
        after = _ms(lambda: edit_and_browse(studio), args.repeats, warm=False)
        same = studio.episode_rows(run_id) == Studio(config).episode_rows(run_id)
        print(f"  Browse right after an edit (edit + rows rebuilt once)  before {before:8.1f} ms   after {after:7.1f} ms   "
              f"same rows: {same}")
        before = _ms(lambda: log_table_before(curation), args.repeats)
        after = _ms(curation.log_table, args.repeats)
        same = log_table_before(curation) == curation.log_table()
        print(f"  Corrections edit log (500 rows)  before {before:8.1f} ms   after {after:7.1f} ms   same rows: {same}")
        before = _ms(lambda: items_table(set_items(db, largest), review_histories(db, largest)), args.repeats)
        after = _ms(lambda: curation.items(largest), args.repeats)
        print(f"  items of {largest!r}  before {before:8.1f} ms ({sets[largest]:,} rows)   "
              f"after {after:7.1f} ms ({len(curation.items(largest))} rows)")
        time_poll(studio, session, run_id, args.repeats)
        other, compare = second_run(db, dataset, split), Compare(studio)
        took = _ms(lambda: compare.compare(run_id, other, "sr"), args.repeats)
        print(f"  Compare run {run_id} vs run {other}  {took:8.1f} ms")
        if args.export:
            started = time.perf_counter()
            manifest = export_set(db, largest, Path(folder) / "export", workers=1)
            print(f"  export of {largest!r}: {time.perf_counter() - started:.1f} s ({manifest['counts']['records']:,} records, "
                  f"{manifest['counts']['train_examples']:,} training examples, {manifest['counts']['caption_files']} caption files)")
        db.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
