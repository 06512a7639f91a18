"""Storage benchmark: 1,000,000 caption-edit events on real R2R runs.

Measures, and prints:
* ``record_run`` of real random-policy runs (train + val_seen of the R2R data);
* bulk insertion of N edit events (append-only chains with parent links, probes and
  corrections, 50 authors, undo events) plus correction-set items and counterfactual results;
* database size per million edits (file growth from the edit events and their indexes);
* p50 / p95 / max of the studio's filter queries: failures of a run by scan, correction items by
  status/review/author, edit events by author, edits of one episode;
* the export of a correction set of M records (records.jsonl alone, and the whole export with
  train.jsonl and caption files).

Usage::

    .venv/bin/python bench/bench_storage.py [--data DIR] [--edits 1000000] [--records 100000]
        [--url sqlite:///…  (default: a fresh SQLite file in a temp dir)] [--json]
        [--keep]  (keep the temp dir: the database and the export)
        [--only export --url URL]  (export only, from a database an earlier --keep run built)
        [--workers N]  (export processes; default automatic, as ``langnav export``)
        [--export-repeats N]  (measure the export N times: the median run, every run listed)

Needs the real R2R data (``--data`` or ``$LANGNAV_R2R_DIR``, default ``../shared/data/r2r``).
Bulk rows go in through SQLAlchemy Core ``executemany`` (the write path for interactive edits,
``record_edit``, is measured by the concurrency tests instead).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import shutil
import statistics
import sys
import tempfile
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Callable

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sqlalchemy import func, insert, select  # noqa: E402

from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.policy import RandomPolicy  # noqa: E402
from core.world import Dataset  # noqa: E402
from storage import ModelInfo, episode_edits, failures, list_edits, list_items, open_database, record_run  # noqa: E402
from storage.export import export_set  # noqa: E402
from storage.schema import (  # noqa: E402
    CaptionEditRow, CorrectionItemRow, CorrectionSetRow, CounterfactualEditRow, CounterfactualRow, EpisodeResultRow,
    RunRow, StepDecisionRow,
)

WORDS = ("a", "the", "kitchen", "bedroom", "hallway", "living", "room", "with", "white", "wooden", "table", "chairs",
         "staircase", "door", "window", "couch", "bathroom", "sink", "mirror", "rug", "lamp", "large", "small", "and")
REASONS = ("wrong room", "missing object", "hallucination", "wrong colour", None)
BATCH = 50_000


def caption(rng: random.Random) -> str:
    return " ".join(rng.choice(WORDS) for _ in range(rng.randint(5, 11)))


def timed(label: str, fn: Callable[[], Any], log: dict[str, Any]) -> Any:
    start = time.perf_counter()
    result = fn()
    log[label] = round(time.perf_counter() - start, 3)
    print(f"  {label}: {log[label]:.2f} s", file=sys.stderr, flush=True)
    return result


def record_runs(db, dataset: Dataset, log: dict[str, Any]) -> list[int]:
    runs = []
    for split, seed in (("train", 0), ("val_seen", 1), ("val_seen", 2)):
        rollouts = timed(f"rollouts_{split}_{seed}", lambda: run_rollouts(dataset, dataset.instructions(split), RandomPolicy(seed)), log)
        metrics, _ = score_rollouts(dataset, split, rollouts)
        runs.append(timed(f"record_run_{split}_{seed}", lambda: record_run(
            db, dataset, ModelInfo("random", revision=str(seed)), split, "greedy", rollouts, metrics), log))
    return runs


def decisions(db) -> list[tuple[int, str, str, list[int], list[str]]]:
    with db.read() as session:
        rows = session.execute(select(StepDecisionRow.id, EpisodeResultRow.scan, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
                               .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)).all()
    return [(i, scan, vp, [c["view"] for c in cands], [c["caption"] for c in cands]) for i, scan, vp, cands in rows]


def insert_edits(db, dataset_id: int, pool: list, count: int, rng: random.Random) -> tuple[dict[tuple[int, str], int], list[str]]:
    """Append ``count`` events; returns the last event id of each (decision, scope) group and
    the author of every event (index = id)."""
    heads: dict[tuple, tuple[int, str]] = {}  # chain key -> (id, text)
    groups: dict[tuple[int, str], int] = {}
    authors = [""]
    start = datetime(2026, 1, 1, tzinfo=timezone.utc)
    rows: list[dict[str, Any]] = []
    for edit_id in range(1, count + 1):
        decision, scan, viewpoint, views, captions = rng.choice(pool)
        slot = rng.randrange(len(views))
        view = views[slot]
        scope = "probe" if rng.random() < 0.6 else "correction"
        chain = f"probe:{decision}" if scope == "probe" else "correction"
        key = (scan, viewpoint, view, chain)
        parent, old = heads.get(key, (None, captions[slot]))
        undo = parent is not None and rng.random() < 0.05
        new = caption(rng) if not undo else old + " (undone)"
        authors.append(f"author{rng.randrange(50):02d}")
        rows.append({"id": edit_id, "dataset_id": dataset_id, "scan": scan, "viewpoint": viewpoint, "view": view,
                     "scope": scope, "chain": chain, "action": "undo" if undo else "edit", "old_text": old, "new_text": new,
                     "author": authors[-1], "reason": rng.choice(REASONS),
                     "created_at": start + timedelta(milliseconds=edit_id), "parent_id": parent, "decision_id": decision,
                     "origin": None})
        heads[key] = (edit_id, new)
        groups[(decision, scope)] = edit_id
        if len(rows) == BATCH:
            db.write(lambda session: session.connection().execute(CaptionEditRow.__table__.insert(), rows))
            rows = []
    if rows:
        db.write(lambda session: session.connection().execute(CaptionEditRow.__table__.insert(), rows))
    return groups, authors


def advance_sequences(db, tables: tuple[str, ...] = ("caption_edits", "correction_sets", "counterfactual_results")) -> None:
    """On PostgreSQL, move each table's id sequence past the ids the bulk inserts gave explicitly
    (else the studio's next insert takes id 1 and fails as a duplicate); SQLite needs nothing."""
    if db.dialect != "postgresql":
        return
    with db.engine.begin() as connection:
        for table in tables:
            connection.exec_driver_sql(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), "
                                       f"(SELECT coalesce(max(id), 0) + 1 FROM {table}), false)")


def insert_curation(db, groups: dict[tuple[int, str], int], authors: list[str], count: int, records: int,
                    rng: random.Random) -> None:
    """An export set with one accepted item per record group; other sets with mixed states."""
    chosen = rng.sample(sorted(groups), records)
    export_ids = [groups[g] for g in chosen]
    now = datetime.now(timezone.utc)
    taken = set(export_ids)
    others = [i for i in rng.sample(range(1, count + 1), min(count, 3 * records)) if i not in taken]

    def write(session) -> None:
        session.execute(insert(CorrectionSetRow), [{"id": 1, "name": "bench-export", "author": "bench", "notes": "", "created_at": now}]
                        + [{"id": 2 + k, "name": f"curation-{k}", "author": f"author{k:02d}", "notes": "", "created_at": now} for k in range(10)])
        items = [{"set_id": 1, "edit_id": e, "author": authors[e], "status": "submitted", "review": "accepted", "reviewer": "rev", "notes": "",
                  "created_at": now, "updated_at": now} for e in export_ids]
        for e in others:
            status = rng.choices(("draft", "submitted", "discarded"), (3, 6, 1))[0]
            review = rng.choices(("pending", "accepted", "rejected"), (2, 6, 2))[0] if status == "submitted" else "pending"
            items.append({"set_id": 2 + e % 10, "edit_id": e, "author": authors[e], "status": status, "review": review,
                          "reviewer": "rev" if review != "pending" else None, "notes": "", "created_at": now, "updated_at": now})
        for start in range(0, len(items), BATCH):
            session.connection().execute(CorrectionItemRow.__table__.insert(), items[start:start + BATCH])
        cfs, links = [], []
        for n, (decision, _scope) in enumerate(chosen[: records // 2], start=1):
            p = rng.random()
            cfs.append({"id": n, "decision_id": decision, "choice": rng.choice((None, 0)), "probabilities": [p, 1 - p],
                        "details": {}, "flipped": rng.random() < 0.5, "trajectory": None, "metrics": None, "created_at": now})
            links.append({"counterfactual_id": n, "edit_id": groups[chosen[n - 1]]})
        for start in range(0, len(cfs), BATCH):
            session.connection().execute(CounterfactualRow.__table__.insert(), cfs[start:start + BATCH])
            session.connection().execute(CounterfactualEditRow.__table__.insert(), links[start:start + BATCH])

    db.write(write)
    advance_sequences(db)


def percentiles(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    return {"p50_ms": round(1000 * statistics.median(ordered), 2),
            "p95_ms": round(1000 * ordered[int(0.95 * (len(ordered) - 1))], 2), "max_ms": round(1000 * ordered[-1], 2),
            "n": len(ordered)}


def query_latencies(db, runs: list[int], rng: random.Random, repeats: int) -> dict[str, dict[str, float]]:
    with db.read() as session:
        episodes = session.execute(select(EpisodeResultRow.run_id, EpisodeResultRow.instr_id, EpisodeResultRow.scan)).all()
    authors = [f"author{k:02d}" for k in range(50)]
    cases: dict[str, Callable[[], Any]] = {
        "failures_of_run_by_scan": lambda: failures(db, (e := rng.choice(episodes)).run_id, scan=e.scan),
        "items_by_status_review_author": lambda: list_items(
            db, status=rng.choice(("draft", "submitted", "discarded")), review=rng.choice((None, "pending", "accepted", "rejected")),
            author=rng.choice(authors)),
        "edits_by_author": lambda: list_edits(db, author=rng.choice(authors)),
        "edits_of_one_episode": lambda: episode_edits(db, (e := rng.choice(episodes)).run_id, e.instr_id),
    }
    results = {}
    for name, query in cases.items():
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            query()
            samples.append(time.perf_counter() - start)
        results[name] = percentiles(samples)
    return results


def sqlite_size(db) -> int | None:
    if db.dialect != "sqlite":
        with db.engine.connect() as connection:
            return connection.exec_driver_sql("SELECT pg_database_size(current_database())").scalar()
    with db.engine.connect() as connection:
        connection.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    return os.path.getsize(db.engine.url.database)


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished child processes (the export's
    worker processes are waited for before records.jsonl is complete, so they are counted)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def measure_export(db, out: Path, records: int, workers: int | None = None) -> dict[str, Any]:
    """Export the ``bench-export`` set into ``out`` as ``langnav export`` does (its bar's total
    counted first): wall and CPU seconds (workers included) of records.jsonl alone (taken when
    its last record has reached the file), of the whole export, and of that count
    (`storage.record_parts.record_total`, checked against the records written)."""
    marks: dict[str, float] = {}
    os.sync()  # what earlier steps wrote is flushed first, so its write-back does not land inside the measurement
    start, cpu_start = time.perf_counter(), cpu_seconds()

    def mark(n: int) -> None:  # the last call is the last record's (fewer than ``records`` when items were undone)
        marks["records"] = time.perf_counter() - start
        marks["records_cpu"] = cpu_seconds() - cpu_start
        marks["records_load"] = os.getloadavg()[0]

    import storage.export as export_module

    counted = export_module.record_total

    def timed_total(session, selection) -> int:  # the count behind `langnav export`'s bar total, timed
        begun = time.perf_counter()
        marks["total"] = counted(session, selection)
        marks["total_s"] = time.perf_counter() - begun
        return marks["total"]

    export_module.record_total = timed_total
    try:
        manifest = export_set(db, "bench-export", out, progress=mark, workers=workers, on_total=lambda n: None)
    finally:
        export_module.record_total = counted
    whole, whole_cpu = time.perf_counter() - start, cpu_seconds() - cpu_start
    if marks["total"] != manifest["counts"]["records"]:
        raise RuntimeError(f"record_total counted {marks['total']} records, the export wrote {manifest['counts']['records']}")
    return {"records": manifest["counts"]["records"], "records_jsonl_s": round(marks.get("records", whole), 2),
            "record_total_s": round(marks["total_s"], 3),
            "records_jsonl_cpu_s": round(marks.get("records_cpu", whole_cpu), 2), "whole_export_cpu_s": round(whole_cpu, 2),
            "records_jsonl_bytes": manifest["files"]["records.jsonl"]["bytes"], "whole_export_s": round(whole, 2),
            "train_examples": manifest["counts"]["train_examples"], "caption_files": manifest["counts"]["caption_files"],
            "workers": "auto" if workers is None else workers,
            "load_average_1min_at_records": round(marks.get("records_load", os.getloadavg()[0]), 2),
            "load_average_1min": round(os.getloadavg()[0], 2)}


def measure_exports(db, out: Path, records: int, workers: int | None, repeats: int) -> dict[str, Any]:
    """`measure_export` ``repeats`` times (each into a fresh directory, removed after): the run
    with the median records.jsonl wall time, plus every run's wall and CPU seconds (this VM's
    CPU speed drifts by ±20 % between identical runs, so one run says little)."""
    runs = []
    for k in range(repeats):
        runs.append(measure_export(db, out / f"export{k}", records, workers))
        shutil.rmtree(out / f"export{k}")
    median = sorted(runs, key=lambda r: r["records_jsonl_s"])[(len(runs) - 1) // 2]
    return {**median, "runs": len(runs), "records_jsonl_s_all": [r["records_jsonl_s"] for r in runs],
            "records_jsonl_cpu_s_all": [r["records_jsonl_cpu_s"] for r in runs]}


def export_only(url: str, records: int, as_json: bool, workers: int | None, repeats: int = 1) -> int:
    """``--only export``: re-measure the export on an existing benchmark database."""
    db = open_database(url)
    out = Path(tempfile.mkdtemp(prefix="langnav-bench-export-"))
    try:
        result = measure_exports(db, out, records, workers, repeats)
    finally:
        db.close()
        shutil.rmtree(out)
    print(json.dumps(result, indent=1) if as_json else
          f"export of {result['records']:,} records: records.jsonl in {result['records_jsonl_s']:.2f} s wall / "
          f"{result['records_jsonl_cpu_s']:.2f} s CPU; whole export {result['whole_export_s']:.2f} s wall / "
          f"{result['whole_export_cpu_s']:.2f} s CPU (load average {result['load_average_1min']}); "
          f"the count for the progress bar's total {result['record_total_s']:.3f} s"
          + (f"; the median of {result['runs']} runs: {result['records_jsonl_s_all']} s" if "runs" in result else ""))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=os.environ.get("LANGNAV_R2R_DIR") or str(REPO.parent / "shared" / "data" / "r2r"))
    parser.add_argument("--edits", type=int, default=1_000_000)
    parser.add_argument("--records", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=200, help="samples per query")
    parser.add_argument("--url", "--db", default=None, help="database URL (default: a new SQLite file in a temp dir)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--keep", action="store_true", help="keep the temp dir (database and export) and print its path")
    parser.add_argument("--only", choices=("export",), help="measure only this part, on the database at --url")
    parser.add_argument("--workers", type=int, default=None, help="export processes (default: automatic, as langnav export)")
    parser.add_argument("--export-repeats", type=int, default=1, help="exports measured (the median run is reported, all listed)")
    args = parser.parse_args()
    if args.only:
        if not args.url:
            print("error: --only export needs --url of a database built by an earlier run (--keep)", file=sys.stderr)
            return 2
        return export_only(args.url, args.records, args.json, args.workers, args.export_repeats)
    if not (Path(args.data) / "connectivity").is_dir():
        print(f"error: R2R data not found at {args.data} (pass --data or set LANGNAV_R2R_DIR)", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="langnav-bench-"))
    db = open_database(args.url or f"sqlite:///{work / 'bench.db'}")
    dataset, rng, log = Dataset(args.data), random.Random(0), {}
    print(f"bench_storage: {args.edits} edits, {args.records} export records, db {db.url}", file=sys.stderr)
    runs = record_runs(db, dataset, log)
    pool = decisions(db)
    with db.read() as session:
        dataset_id = session.scalar(select(RunRow.dataset_id).where(RunRow.id == runs[0]))
    size_before = sqlite_size(db)
    groups, authors = timed("insert_edits", lambda: insert_edits(db, dataset_id, pool, args.edits, rng), log)
    size_after = sqlite_size(db)
    timed("insert_items_and_counterfactuals", lambda: insert_curation(db, groups, authors, args.edits, args.records, rng), log)
    with db.read() as session:
        counts = {"decisions": len(pool), "edits": session.scalar(select(func.count()).select_from(CaptionEditRow)),
                  "items": session.scalar(select(func.count()).select_from(CorrectionItemRow)),
                  "record_groups": len(groups)}
    latencies = timed("queries", lambda: query_latencies(db, runs, rng, args.repeats), log)
    export = measure_exports(db, work, args.records, args.workers, args.export_repeats) if args.export_repeats > 1 else \
        measure_export(db, work / "export", args.records, args.workers)
    result = {
        "edits": counts["edits"], "decisions": counts["decisions"], "correction_items": counts["items"],
        "db_bytes_total": sqlite_size(db), "edit_bytes_per_million": round((size_after - size_before) * 1e6 / args.edits),
        "queries": latencies,
        "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(), "export": export,
        "timings_s": log, "database": db.dialect,
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"edits: {result['edits']:,} on {result['decisions']:,} stored decisions ({db.dialect})")
        print(f"database growth per million edits: {result['edit_bytes_per_million'] / 2**20:.0f} MiB; total {result['db_bytes_total'] / 2**20:.0f} MiB")
        for name, stats in latencies.items():
            print(f"{name:>32}: p50 {stats['p50_ms']:.2f} ms  p95 {stats['p95_ms']:.2f} ms  max {stats['max_ms']:.2f} ms  (n={stats['n']})")
        e = result["export"]
        print(f"export of {e['records']:,} records: records.jsonl in {e['records_jsonl_s']:.2f} s wall / {e['records_jsonl_cpu_s']:.2f} s CPU "
              f"({e['records_jsonl_bytes'] / 2**20:.0f} MiB); whole export (with {e['train_examples']:,} train examples, "
              f"{e['caption_files']} caption files) in {e['whole_export_s']:.2f} s wall / {e['whole_export_cpu_s']:.2f} s CPU; "
              f"the count for the progress bar's total {e['record_total_s']:.3f} s")
        print(f"machine: {result['cpus']} CPUs, 1-min load average at the end {result['load_average_1min']}")
        print("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in log.items()))
    db.close()
    if args.keep:
        print(f"kept: {work} (re-measure with --only export --url sqlite:///{work / 'bench.db'})", file=sys.stderr)
    else:
        shutil.rmtree(work)
    return 0


if __name__ == "__main__":
    sys.exit(main())
