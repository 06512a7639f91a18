"""``langnav export``: write a correction set as records.jsonl, train.jsonl, captions/ and a manifest."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.databases import open_db
from app.export_notes import left_out_text, no_training_text
from app.output import emit, progress
from core.errors import ConfigError
from core.world import Dataset
from core.world.images import DirectoryImages
from storage import set_items
from storage.set_provenance import Provenance
from storage.export import check_export_out, export_set


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("export", help="export a correction set for retraining and captioner fixes")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--set", dest="set_name", required=True, help="name of the correction set")
    parser.add_argument("--out", type=Path, required=True, help="directory to write (must not already hold an export)")
    parser.add_argument("--include-pending", action="store_true", help="also export submitted items still pending review")
    parser.add_argument("--allow-eval-splits", action="store_true", help="let train.jsonl use val/test splits too")
    parser.add_argument("--data", default=None, help="the dataset directory, if it moved since the edits were made")
    parser.add_argument("--replay", type=int, default=0, metavar="N",
                        help="also write replay.jsonl: N teacher demonstrations of other training-split instructions, "
                             "to mix into a finetune (rehearsal; default 0)")
    parser.add_argument("--replay-seed", type=int, default=0, help="which instructions --replay draws (default 0)")
    parser.add_argument("--captioner", action="store_true",
                        help="also write captioner.jsonl and images/: each corrected view's picture with its caption "
                             "before and after (pictures: the generated world's renderer, or --images-dir)")
    parser.add_argument("--images-dir", type=Path, default=None,
                        help="--captioner: view pictures as {DIR}/{scan}/{viewpoint}_{view}.jpg|jpeg|png|webp|tif|tiff, suffix in any case (real R2R ships none)")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier export in --out")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes writing records.jsonl (default: one per CPU, up to 4, for sets of 20,000+ items; "
                             "the output is the same either way)")
    parser.add_argument("--json", action="store_true", help="print the manifest as one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.images_dir is not None and not args.captioner:
        raise ConfigError("--images-dir", str(args.images_dir), "used with --captioner (the pictures go into its pairs)")
    db = open_db(args.db, must_exist=True)
    try:
        data = Dataset(args.data) if args.data else None
        items = set_items(db, args.set_name)  # an unknown set: its error before any progress bar
        check_export_out(args.out, args.overwrite)  # so is an earlier export in --out
        with progress(0, f"export {args.set_name}") as bar:
            manifest = export_set(db, args.set_name, args.out, include_pending=args.include_pending,
                                  allow_eval_splits=args.allow_eval_splits, data=data, overwrite=args.overwrite,
                                  progress=lambda n: bar.update(n - bar.n), on_total=lambda n: bar.reset(total=n),
                                  workers=args.workers,
                                  replay=args.replay, replay_seed=args.replay_seed, captioner=args.captioner,
                                  images=DirectoryImages(args.images_dir) if args.images_dir else None)
        left_out = left_out_text(items, args.include_pending)  # an export changes no item
    finally:
        db.close()
    counts, no_training = manifest["counts"], no_training_text(manifest, "--allow-eval-splits")
    self_accepted = Provenance(**manifest["curation"]).note
    text = (f"exported {counts['records']} record(s), {counts['train_examples']} training example(s) and "
            f"{counts['caption_files']} caption file(s) of set {args.set_name!r} to {args.out}"
            + _replay_text(manifest, args.replay)
            + (f"; captioner.jsonl holds {counts['captioner_pairs']} corrected view(s), {counts['captioner_images']} with "
               "a picture" if args.captioner else "") + no_training + left_out
            + (f"\nnote: {self_accepted}" if self_accepted else ""))
    notes = {"no_training": no_training.removeprefix("; "), "left_out": left_out.removeprefix("; "), "self_accepted": self_accepted}
    emit({**manifest, "notes": {key: note for key, note in notes.items() if note}}, args.json, text)
    return 0


def _replay_text(manifest: dict, asked: int) -> str:
    """What ``--replay`` gave, and why it gave fewer than asked."""
    if not asked:
        return ""
    if not manifest["filters"]["replay"]["splits"]:
        return f"; no replay records: the dataset has no training split to replay from (asked {asked})"
    return f"; replay.jsonl holds {manifest['counts']['replay_examples']} of {asked} replay record(s) asked"
