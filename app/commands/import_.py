"""``langnav import``: read an export's records.jsonl into a database (the export's round trip)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.databases import open_db
from app.output import emit
from core.world import Dataset
from storage.ingest import import_records, prepare_import


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("import", help="import the records.jsonl of an export into a database")
    parser.add_argument("records", type=Path, help="records.jsonl (or an export directory holding one)")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--set", dest="set_name", default=None, help="put the items into this set (default: the records' set)")
    parser.add_argument("--data", default=None, help="the dataset directory (an identical copy), if not at the recorded path")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = args.records / "records.jsonl" if args.records.is_dir() else args.records
    prepared = prepare_import(path, Dataset(args.data) if args.data else None)  # a bad file or dataset: before any database
    db = open_db(args.db)
    try:
        counts = import_records(db, prepared, set_name=args.set_name)
    finally:
        db.close()
    emit({**counts, "records_file": str(path)}, args.json,
         f"imported {counts['records']} record(s) from {path}: {counts['edits']} new edit(s), "
         f"{counts['skipped_edits']} already present")
    return 0
