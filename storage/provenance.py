"""Where a run's inputs came from: dataset fingerprints, model identity, template revision.

A dataset is identified by the sha256 of its files (connectivity, annotations, captions), so
edits made against one copy of the data apply to any byte-identical copy; the captions alone get
their own fingerprint (the "captioner revision" of exports). Fingerprints are cached per
`Dataset` object (hashing the real R2R files takes a fraction of a second).
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TypeVar

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.prompting.template import HEAD, PromptOptions
from core.world.dataset import Dataset
from storage.schema import DatasetRow, ModelRow

T = TypeVar("T")

_FOLDERS = ("connectivity", "annotations", "captions")
_cache: "weakref.WeakKeyDictionary[Dataset, tuple[str, str]]" = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class ModelInfo:
    """A policy's identity: checkpoint directory (or a baseline's name), optional adapter, and a
    revision (any stable string; a ``sha256:`` digest of the weights' whole content,
    `core.policy.weights_identity.weights_digest`, identifies them wherever they were loaded from).
    ``older_revision``: the revision runs of the same model stored by an earlier langnav carry
    (the sampled `base_fingerprint`), matched at the same path only; it is never stored."""

    name: str
    path: str = ""
    adapter: str = ""
    revision: str = ""
    older_revision: str = ""


def _hash_folder(digest: "hashlib._Hash", root: Path, folder: str) -> None:
    for path in sorted((root / folder).rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode("utf-8") + b"\0")
            with open(path, "rb") as handle:
                for block in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(block)
            digest.update(b"\0")


def fingerprints(dataset: Dataset) -> tuple[str, str]:
    """(dataset fingerprint, captions fingerprint): sha256 hex digests of the files' content."""
    if dataset not in _cache:
        everything, captions = hashlib.sha256(), hashlib.sha256()
        for folder in _FOLDERS:
            _hash_folder(everything, dataset.root, folder)
        _hash_folder(captions, dataset.root, "captions")
        _cache[dataset] = (everything.hexdigest(), captions.hexdigest())
    return _cache[dataset]


def dataset_kind(dataset: Dataset) -> str:
    """``embedded`` for a generated world (it has ``world.json``), else ``real``."""
    return "embedded" if (dataset.root / "world.json").is_file() else "real"


def ensure_dataset(session: Session, dataset: Dataset) -> DatasetRow:
    """The row of ``dataset`` (created on first sight; its path follows the latest copy seen)."""
    fingerprint, captions = fingerprints(dataset)
    row = get_or_create(session, select(DatasetRow).where(DatasetRow.fingerprint == fingerprint), lambda: DatasetRow(
        path=str(dataset.root.resolve()), kind=dataset_kind(dataset), fingerprint=fingerprint, captions_fingerprint=captions))
    if row.path != str(dataset.root.resolve()):
        row.path = str(dataset.root.resolve())
    return row


def find_dataset(session: Session, dataset: Dataset) -> DatasetRow | None:
    """The row of ``dataset`` if this database has seen it (nothing is written)."""
    return session.scalar(select(DatasetRow).where(DatasetRow.fingerprint == fingerprints(dataset)[0]))


MODEL_NAME_CHARS = ModelRow.name.type.length


def model_label(name: str) -> str:
    """A model's name as stored: a label (its folder's name, up to 255 bytes on Linux) of at most
    `MODEL_NAME_CHARS` characters, a longer one cut to its first 199 and "…" (the same on every
    backend: PostgreSQL refuses a longer value, SQLite would keep it whole)."""
    return name if len(name) <= MODEL_NAME_CHARS else name[:MODEL_NAME_CHARS - 1] + "…"


def ensure_model(session: Session, model: ModelInfo) -> ModelRow:
    """The row of ``model`` keyed by (path, adapter, revision); its name is `model_label`'s."""
    path = model.path or model.name
    query = select(ModelRow).where(ModelRow.path == path, ModelRow.adapter == model.adapter, ModelRow.revision == model.revision)
    return get_or_create(session, query, lambda: ModelRow(name=model_label(model.name), path=path, adapter=model.adapter,
                                                          revision=model.revision))


def get_or_create(session: Session, query: Any, make: Callable[[], T]) -> T:
    """The row ``query`` finds, else ``make()`` inserted. The insert runs in a savepoint: when a
    concurrent writer inserted the same unique row first (PostgreSQL lets two transactions try),
    its row is read back instead of the unique violation ending this transaction."""
    row = session.scalar(query)
    if row is not None:
        return row
    try:
        with session.begin_nested():
            row = make()
            session.add(row)
        return row
    except IntegrityError:
        found = session.scalar(query)
        if found is None:
            raise
        return found


def template_revision(options: PromptOptions = PromptOptions()) -> str:
    """A short hash naming the prompt template in use (HEAD text + view-description options)."""
    spec = f"{HEAD}|history-first|details={options.object_details}|fields={','.join(options.object_fields)}"
    return "langnav-" + hashlib.sha256(spec.encode("utf-8")).hexdigest()[:12]
