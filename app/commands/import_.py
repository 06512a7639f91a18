"""``langnav import``: read an export's records.jsonl into a database (the export's round trip)."""

from __future__ import annotations

import argparse
import warnings
from functools import lru_cache
from pathlib import Path

from app.databases import open_db
from app.output import emit
from core.errors import LangNavError, LangNavNote
from core.world import Dataset
from storage.ingest import PreparedImport, import_records, prepare_import, unmatchable_edits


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
    unmatchable = note_unmatchable(prepared)
    db = open_db(args.db)
    try:
        counts = import_records(db, prepared, set_name=args.set_name)
    finally:
        db.close()
    emit({**counts, "records_file": str(path), "unmatchable_captions": unmatchable}, args.json,
         f"imported {counts['records']} record(s) from {path}: {counts['edits']} new edit(s), "
         f"{counts['skipped_edits']} already present")
    return 0


def note_unmatchable(prepared: PreparedImport) -> int:
    """How many edited captions of the records the greedy reading could never match
    (`storage.ingest.unmatchable_edits`, with the special tokens of each record's model when its
    folder is on this machine), with one `LangNavNote` naming the first: they import as logged."""
    specials = lru_cache(maxsize=None)(_specials)  # this import's: each model folder's tokenizer read once
    found = unmatchable_edits(prepared.records, lambda model: specials(str((model or {}).get("path") or "")))
    if found:
        key, text, reason = found[0]
        warnings.warn(LangNavNote(
            f"{len(found)} imported caption(s) can never be chosen by the greedy reading (imported as logged; a studio "
            f"edit refuses such a text), e.g. {prepared.path}: {key}: {text!r} {reason}"), stacklevel=2)
    return len(found)


def _specials(model_path: str) -> tuple[str, ...]:
    """The special tokens' texts of the tokenizer in ``model_path`` (`core.policy.tokens.special_texts`);
    () where there is no such folder or no tokenizer to read in it."""
    if not model_path or not Path(model_path).is_dir():
        return ()
    from core.policy.tokenizer_files import load_tokenizer
    from core.policy.tokens import special_texts

    try:
        return special_texts(load_tokenizer(model_path))
    except (LangNavError, OSError, ValueError):
        return ()
