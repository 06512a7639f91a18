"""Exporting a correction set into a directory that retraining and captioner fixes can consume.

``{out}/records.jsonl``   one self-contained record per corrected decision point (`storage.records`)
``{out}/train.jsonl``     demonstrations rebuilt with the corrected captions (caption fixes only,
                          training splits only unless ``allow_eval_splits``; `storage.demonstrations`)
``{out}/captions/{scan}.json``  corrected caption files in LangNav format (a drop-in replacement)
``{out}/manifest.json``   counts by type/status/review/split, sha256 and size of every file, versions,
                          and ``curation``: the items' authors and reviewers (items per name) and how
                          many were accepted by their own author (`storage.set_provenance.Provenance`)

Only submitted + accepted items by default (``include_pending`` adds submitted + pending), less
those whose edit was undone since (the manifest lists them under ``skipped.undone``). Every
path written is checked to lie inside ``out`` (scan names come from the database and are
untrusted). The export is written into a staging directory inside ``out`` and moved into place
only once its manifest is written: a failed export (even with ``overwrite``) leaves ``out`` as it
was, and an earlier export is replaced whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import socket
import tempfile
from contextlib import ExitStack, contextmanager, suppress
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

from sqlalchemy import select

from core.errors import ConfigError, DataError
from core.prompting.template import PromptOptions
from core.world.captions import ViewKey
from core.world.dataset import Dataset
from core.textfiles import json_text, read_json
from core.world.images import ImageSource, open_image_source
from storage.captioner import CAPTIONER_FILE, IMAGES_DIR, captioner_pairs
from storage.set_provenance import provenance_in
from storage.database import Database, head_revision
from storage.demonstrations import corrected_demonstrations, replay_demonstrations, training_splits
from storage.provenance import fingerprints
from storage.record_parts import Selection, Tally, WorkerPool, pool_size, record_total, survey, use_workers, write_records
from storage.records import SCHEMA_VERSION, ExportError, RecordBuilder, paused_gc, write_jsonl
from storage.runs import stored_prompt_options
from storage.schema import CaptionEditRow, DatasetRow, EpisodeResultRow, RunRow, StepDecisionRow
from storage.undos import undone_among

STAGE_PREFIX = ".export-partial-"  # + host-pid-random: the staging directory of an export being written
FILES = ("records.jsonl", "train.jsonl", "replay.jsonl", CAPTIONER_FILE, "manifest.json")


def confined(out: Path, relative: str) -> Path:
    """``out / relative`` if it stays inside ``out``, else an `ExportError`."""
    parts = Path(relative).parts
    target = (out / relative).resolve()
    if Path(relative).is_absolute() or ".." in parts or not target.is_relative_to(out.resolve()):
        raise ExportError(f"{relative!r}: refusing to write outside the export directory {out}")
    return target


def _dataset_opener(data: Dataset | None) -> Callable[[DatasetRow], Dataset]:
    def open_row(row: DatasetRow) -> Dataset:
        if data is not None and fingerprints(data)[0] == row.fingerprint:
            return data
        if not Path(row.path).is_dir():
            raise DataError(row.path, "the dataset these edits were made on is not there; pass --data DIR (an identical copy)")
        dataset = Dataset(row.path)
        if fingerprints(dataset)[0] != row.fingerprint:
            raise DataError(row.path, f"its files changed since the edits were made (fingerprint {row.fingerprint[:12]}…); pass --data with the original copy")
        return dataset
    return open_row


def _export_files(out: Path) -> list[str]:
    """The names in ``out`` an export writes (an earlier export's files)."""
    return [name for name in (*FILES, "captions", IMAGES_DIR) if (out / name).exists()]


def check_export_out(out: str | Path, overwrite: bool) -> list[str]:
    """The files of an earlier export in ``out`` (`_export_files`); an `ExportError` when there
    are any and ``overwrite`` is not set (the export checks this itself; a caller may check
    first, e.g. before showing a progress bar)."""
    out = Path(out).expanduser()
    clashes = _export_files(out) if out.is_dir() else []
    if clashes and not overwrite:
        raise ExportError(f"{out}: already holds {', '.join(clashes)} (choose an empty directory, or replace that export with --overwrite)")
    return clashes


def _remove_abandoned_stages(out: Path) -> None:
    """Remove the staging directories in ``out`` of exports killed on this machine (their process
    is gone); another machine's, or a live process's, are left alone."""
    for stage in out.glob(f"{STAGE_PREFIX}*"):
        host, _, rest = stage.name[len(STAGE_PREFIX):].rpartition("-")[0].rpartition("-")
        if host == socket.gethostname() and rest.isdigit() and not _alive(int(rest)):
            shutil.rmtree(stage, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()


@contextmanager
def _staged(out: Path, overwrite: bool) -> Iterator[Path]:
    """A fresh staging directory inside ``out`` that the export is written into.

    An earlier export in ``out`` is an `ExportError` unless ``overwrite``. When the block ends
    normally the staged files replace the earlier export's (all of them go, so none outlives its
    manifest; other files in ``out`` stay); when it raises, the staging directory goes and ``out``
    is exactly as it was (removed again if this export created it): a failed export, even one
    asked to overwrite, loses nothing."""
    out = Path(out).expanduser()
    clashes = check_export_out(out, overwrite)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    _remove_abandoned_stages(out)
    stage = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{socket.gethostname()}-{os.getpid()}-", dir=out))
    try:
        yield stage
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            with suppress(OSError):
                out.rmdir()
        if isinstance(exc, OSError):  # a full disk, a read-only folder: the export named, one line
            where = f" at {exc.filename}" if exc.filename else ""
            raise ExportError(f"{out}: the export could not be written{where} ({exc.strerror or exc}); nothing was kept, "
                              f"{'and the earlier export there is as it was' if clashes else 'the folder is as it was'}") from None
        raise
    for name in _export_files(out):
        _remove(out / name)
    for entry in sorted(stage.iterdir()):
        entry.replace(out / entry.name)
    stage.rmdir()


@paused_gc()
def export_set(db: Database, set_name: str, out: Path, *, include_pending: bool = False, allow_eval_splits: bool = False,
               data: Dataset | None = None, overwrite: bool = False, options: PromptOptions | None = None,
               progress: Callable[[int], None] | None = None, workers: int | None = None,
               replay: int = 0, replay_seed: int = 0, captioner: bool = False,
               images: ImageSource | None = None, on_total: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Write the export of ``set_name`` into ``out`` and return its manifest. With ``replay`` > 0
    it also writes ``replay.jsonl``: that many teacher demonstrations of other training-split
    instructions, seen through the corrections (`storage.demonstrations.replay_demonstrations`),
    to mix into a finetune so it does not forget the rest. With ``captioner`` it also writes
    ``captioner.jsonl`` and ``images/`` (`storage.captioner`): each corrected view's picture, from
    ``images`` (default: the dataset's own source, the renderer of a generated world), with its
    caption before and after. Prompts are laid out with ``options`` (default: as the runs the
    set's decisions come from were made; a set mixing runs with and without object details is an
    `ExportError` naming them, before anything is written). ``records.jsonl`` is
    written by ``workers`` processes (None: automatic, see `storage.record_parts`), always with
    the same bytes; ``progress(n)`` is called as the first n records reach it, and
    ``on_total(n)``, when given, once before with the number of records it will hold (a count
    over the selection, `storage.record_parts.record_total`). Python's cyclic
    garbage collector is paused meanwhile (`storage.records.paused_gc`)."""
    if replay < 0:
        raise ConfigError("replay", replay, "a number of records, 0 or more")
    reviews = ["accepted", "pending"] if include_pending else ["accepted"]
    with ExitStack() as staging:  # the export is written into a staging directory, moved into out at the end
        with db.read() as session:
            selection = in_effect(session, Selection(set_name_checked(session, set_name), ("submitted",), tuple(reviews)))
            curation = provenance_in(session, selection.set_name, reviews, selection.skip)
            options = options if options is not None else runs_prompt_options(session, selection)
            stage = staging.enter_context(_staged(out, overwrite))  # after every check: a refused export writes nothing
            with WorkerPool(pool_size(db, workers)) as pool:  # started first: the workers import while the survey runs
                found = survey(session, selection)
                if on_total:
                    on_total(record_total(session, selection))
                corrections = selection.corrections(session)  # the fixes records, caption files and train.jsonl show
                builder = RecordBuilder(session, _dataset_opener(data), db.instance_id, options, corrections)
                used = use_workers(found, workers, pool.size)
                tally = _atomic(confined(stage, "records.jsonl"), lambda path: write_records(
                    path, db, session, selection, found, builder, pool, progress, used))
            dataset = builder.dataset(min(tally.dataset_ids))[1] if tally.dataset_ids else None
        overrides = corrections.texts
        splits = training_splits(dataset, allow_eval_splits) if dataset else []
        n_train = _atomic(confined(stage, "train.jsonl"),
                          lambda path: write_jsonl(path, corrected_demonstrations(dataset, overrides, splits, options) if dataset else iter(())))
        replay_splits = training_splits(dataset) if dataset and replay else []  # none: 0 records, and the manifest says why
        n_replay = _write_replay(stage, dataset, overrides, replay, replay_seed, options) if replay_splits else 0
        caption_files = write_caption_files(dataset, overrides, stage) if dataset else []
        pairs, pictures = _write_captioner(stage, dataset, overrides, images) if captioner and dataset else (0, [])
        files = ["records.jsonl", "train.jsonl", *(["replay.jsonl"] if replay_splits else []), *caption_files,
                 *([CAPTIONER_FILE] if captioner and dataset else []), *pictures]
        manifest = _manifest(db, set_name, stage, files, tally, selection.skip, filters={
            "status": ["submitted"], "review": reviews, "allow_eval_splits": allow_eval_splits, "train_splits": splits,
            "replay": {"requested": replay, "seed": replay_seed, "splits": replay_splits}}, counts={
            "records": tally.records, "train_examples": n_train, "replay_examples": n_replay, "captioner_pairs": pairs,
            "captioner_images": len(pictures), "caption_files": len(caption_files), "corrected_views": len(overrides),
            "undone_skipped": len(selection.skip)})
        manifest["curation"] = curation.as_json()  # who wrote and who accepted what it holds
        _atomic(confined(stage, "manifest.json"),
                lambda path: path.write_text(json_text(manifest, path, indent=1, ensure_ascii=False) + "\n", encoding="utf-8"))
    return manifest


def in_effect(session: Any, selection: Selection) -> Selection:
    """``selection`` less its items whose edit was undone since (and not redone): no longer in
    effect, they are not exported (`storage.undos`); ``skip`` holds their edit ids, in order."""
    undone = undone_among(session, selection.query([CaptionEditRow.__table__.c.id]))
    return replace(selection, skip=tuple(sorted(undone)))


def _manifest(db: Database, set_name: str, stage: Path, files: list[str], tally: Tally, undone: tuple[int, ...],
              filters: dict[str, Any], counts: dict[str, Any]) -> dict[str, Any]:
    """The export's ``manifest.json``: what was selected (``filters``), how much was written
    (``counts`` plus the records' tallies by kind), which selected items were skipped
    (``skipped.undone``: the edit ids of items undone since), every file's size and digest, and
    the versions (storage and record schemas, Python, templates, captioners, models) the records
    come from."""
    return {
        "schema_version": SCHEMA_VERSION, "kind": "langnav-correction-export", "set": set_name,
        "exported_at": datetime.now(timezone.utc).isoformat(), "source_database": db.instance_id,
        "filters": filters,
        "counts": {**counts, **{f"by_{k}": dict(sorted(v.items())) for k, v in tally.counts.items()}},
        "skipped": {"undone": list(undone)},
        "files": {name: _file_entry(stage / name) for name in files},
        "versions": {"storage_schema": head_revision(), "record_schema": SCHEMA_VERSION, "python": platform.python_version(),
                     "template_revisions": sorted(tally.revisions["template"] - {None}),
                     "captioner_revisions": sorted(tally.revisions["captioner"] - {None}),
                     "models": _models(tally)},
    }


def _write_captioner(out: Path, dataset: Dataset, overrides: dict[ViewKey, str], images: ImageSource | None) -> tuple[int, list[str]]:
    """``captioner.jsonl`` and the pictures under ``images/``; returns (pairs, pictures written)."""
    source = images if images is not None else open_image_source(dataset.root)

    def save(relative: str, picture: Any) -> None:
        target = confined(out, relative)
        target.parent.mkdir(parents=True, exist_ok=True)
        _atomic(target, lambda path: picture.save(path, format="PNG"))

    pairs, pictures = captioner_pairs(dataset, overrides, source, save)
    _atomic(confined(out, CAPTIONER_FILE), lambda path: write_jsonl(path, iter(pairs)))
    return len(pairs), pictures


def _write_replay(out: Path, dataset: Dataset, overrides: dict[ViewKey, str], count: int, seed: int,
                  options: PromptOptions) -> int:
    """``replay.jsonl``, skipping the instructions already in ``train.jsonl``; returns its records."""
    corrected = {json.loads(line)["instr_id"] for line in (out / "train.jsonl").read_text(encoding="utf-8").splitlines() if line}
    return _atomic(confined(out, "replay.jsonl"), lambda path: write_jsonl(
        path, replay_demonstrations(dataset, overrides, count, seed, corrected, options)))


def runs_prompt_options(session: Any, selection: Selection) -> PromptOptions:
    """The prompt layout of the runs the selected items' decisions come from (the default when
    none records one); an `ExportError` when they differ. When every run of the database has one
    template revision (the usual case) that is the answer, without reading the set's items."""
    revisions = session.scalars(select(RunRow.template_revision).distinct()).all()
    if len(revisions) <= 1:
        run = session.scalars(select(RunRow).limit(1)).first()
        return stored_prompt_options(run.config if run else None)
    steps = StepDecisionRow.__table__.c
    episode_ids = [e for e in session.scalars(selection.query([steps.episode_id]).distinct()).all() if e is not None]
    run_ids: set[int] = set()
    for start in range(0, len(episode_ids), 500):
        run_ids.update(session.scalars(select(EpisodeResultRow.run_id).where(
            EpisodeResultRow.id.in_(episode_ids[start:start + 500])).distinct()))
    layouts: dict[PromptOptions, list[int]] = {}
    for run in session.scalars(select(RunRow).where(RunRow.id.in_(sorted(run_ids))).order_by(RunRow.id)):
        layouts.setdefault(stored_prompt_options(run.config), []).append(run.id)
    if len(layouts) > 1:
        described = "; ".join(f"runs {', '.join(map(str, ids))} with object details {'on' if o.object_details else 'off'}"
                              for o, ids in layouts.items())
        raise ExportError(f"set {selection.set_name!r} mixes prompt layouts ({described}): export them as separate sets")
    return next(iter(layouts), PromptOptions())


def _models(tally: Tally) -> list[dict[str, Any]]:
    """The distinct models of the records, in a stable order."""
    texts = {json.dumps(model, sort_keys=True) for model in tally.models.values()}
    return [json.loads(text) for text in sorted(texts)]


def set_name_checked(session: Any, set_name: str) -> str:
    from storage.corrections import _set_row

    return _set_row(session, set_name).name


def write_caption_files(dataset: Dataset, overrides: dict[ViewKey, str], out: Path) -> list[str]:
    """``captions/{scan}.json`` for every corrected scan: the base file with the corrected global
    captions swapped in (everything else kept); returns the relative paths written."""
    written = []
    for scan in sorted({key[0] for key in overrides}):
        relative = f"captions/{scan}.json"
        target = confined(out, relative)
        if target.parent != (out / "captions").resolve():
            raise ExportError(f"scan name {scan!r} is not a plain file name; refusing to write {relative!r}")
        source = dataset.root / "captions" / f"{scan}.json"
        data = read_json(source)
        for (s, viewpoint, view), text in overrides.items():
            if s != scan:
                continue
            try:
                data[viewpoint][str(view)]["global_cap"] = text
            except (KeyError, TypeError):
                raise DataError(source, "the corrected view is not in the base caption file", f"{viewpoint}.{view}") from None
        target.parent.mkdir(parents=True, exist_ok=True)
        _atomic(target, lambda path: path.write_text(json_text(data, path, ensure_ascii=False), encoding="utf-8"))
        written.append(relative)
    return written


def _atomic(target: Path, write: Callable[[Path], Any]) -> Any:
    temporary = target.with_name(target.name + ".tmp")
    try:
        result = write(temporary)
        temporary.replace(target)
    finally:
        temporary.unlink(missing_ok=True)
    return result


def _file_entry(path: Path) -> dict[str, Any]:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return {"sha256": digest.hexdigest(), "bytes": path.stat().st_size}


def verify_manifest(out: Path) -> dict[str, Any]:
    """Re-hash every file listed in ``out/manifest.json``; `DataError` on any mismatch."""
    manifest_path = Path(out) / "manifest.json"
    manifest = read_json(manifest_path)
    for name, entry in manifest.get("files", {}).items():
        path = confined(Path(out), name)
        if not path.is_file() or _file_entry(path)["sha256"] != entry["sha256"]:
            raise DataError(manifest_path, "file missing or its sha256 differs from the manifest", f"files.{name}")
    return manifest

