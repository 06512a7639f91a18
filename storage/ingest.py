"""Importing an export's ``records.jsonl`` into another database (the round trip of `export_set`).

Each record becomes, in the target database: its dataset and model rows, a run (one per source
run, remembered by ``config.imported_from``), the episode result and the step decision, the edit
events (appended to the target's chains: parent = the chain's head at import time; texts,
authors, reasons and times kept verbatim; ``origin`` = source database id + source edit id), the
correction-set items with their status and review, and the counterfactual result. Importing the
same file twice adds nothing the second time, and an export imported into the database it came
from finds its own edits and decisions (only the set items are added). An edit whose record says
something else than the copy already imported (or than another line of the file) is refused: the
records are checked, and the edits compared, before the first is written; a bad one raises
`DataError` naming the file, the line and the key.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Sequence

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.errors import DataError, LangNavError
from core.prompting.answers import unmatchable
from core.textfiles import parse_json, read_json, text_lines
from core.world.dataset import Dataset
from core.world.views import VIEWS_PER_VIEWPOINT
from storage.database import Database
from storage.edits import chain_head, check_caption, check_name, check_view
from storage.provenance import ModelInfo, ensure_dataset, ensure_model, fingerprints
from storage.record_schema import check_record
from storage.records import EDIT_TYPES, SCHEMA_VERSION
from storage.schema import (
    CORRECTION_CHAIN, CaptionEditRow, CorrectionItemRow, CorrectionSetRow, CounterfactualEditRow, CounterfactualRow,
    EpisodeResultRow, ReviewEventRow, RunRow, StepDecisionRow, probe_chain,
)

_SCOPES = {v: k for k, v in EDIT_TYPES.items()}
RECORD_ATTEMPTS = 4  # a record's write, read again after a concurrent writer committed the same rows first


def read_records(path: Path) -> list[dict[str, Any]]:
    """Parse and validate every line of a records file (`check_record`: every key the importer
    reads, nested ones included); a `DataError` names the file, the line and the key."""
    path = Path(path)
    records = []
    for number, line in text_lines(path, missing="records file not found"):
        if not line.strip():
            continue
        where = f"line {number}"
        try:
            record = parse_json(path, line, where)
        except json.JSONDecodeError as exc:
            raise DataError(path, f"invalid JSON: {exc.msg} column {exc.colno}", where) from None
        version = record.get("schema_version") if isinstance(record, dict) else None
        if isinstance(version, int) and version != SCHEMA_VERSION:
            raise DataError(path, f"schema version {version} is not {SCHEMA_VERSION}", f"{where}.schema_version")
        check_record(path, where, record)
        if record["edit_type"] not in _SCOPES:
            raise DataError(path, f"expected one of {sorted(_SCOPES)}", f"{where}.edit_type")
        if not record["edits"]:
            raise DataError(path, "a record needs at least one edit", f"{where}.edits")
        try:
            check_name(record["set"], "set")
        except LangNavError as exc:
            raise DataError(path, str(exc), f"{where}.set") from None
        for k, edit in enumerate(record["edits"]):  # checked for every line before the first is written
            try:
                check_caption(edit["new_text"], "new_text", matchable=False)  # logged before today's rules: kept
                check_name(edit["author"], "author")
            except LangNavError as exc:
                raise DataError(path, str(exc), f"{where}.edits[{k}]") from None
            _check_origin(path, f"{where}.edits[{k}]", record, edit)
        records.append(record)
    if not records:
        raise DataError(path, "no records (an empty file): nothing to import")
    return records


class Importer:
    """Writes validated records into ``db`` (one transaction per record)."""

    def __init__(self, db: Database, datasets: dict[str, Dataset], set_name: str | None = None):
        self.db = db
        self.datasets = datasets  # by fingerprint (`record_datasets`)
        self.set_name = set_name

    def run(self, path: Path, records: list[dict[str, Any]]) -> dict[str, int]:
        with self.db.read() as session:
            self._check_same_edits(session, path, records)  # before the first record is written
        totals = {"records": 0, "edits": 0, "skipped_edits": 0}
        for number, record in enumerate(records, start=1):
            try:
                dataset = self.datasets[record["dataset"].get("fingerprint", "")]
                added, skipped = self._write_record(dataset, record)
            except LangNavError as exc:  # with the file's location, and what is in the database already
                done = (f"; the {totals['records']} records before it were imported (importing the file again skips them)"
                        if totals["records"] else "; nothing was imported")
                if isinstance(exc, DataError):
                    raise DataError(exc.file, exc.problem + done, exc.key) from None
                raise DataError(path, f"{exc}{done}", f"line {number}") from None
            totals["records"] += 1
            totals["edits"] += added
            totals["skipped_edits"] += skipped
        return totals

    def _write_record(self, dataset: Dataset, record: dict[str, Any]) -> tuple[int, int]:
        """Write one record in one transaction: (edits added, edits already present). A unique
        violation means a concurrent writer committed one of its rows first (on PostgreSQL another
        import of the same file, or an edit of the same view in a studio, can: SQLite serialises
        writers): the record is then read and written again against what that writer committed."""
        for attempt in range(RECORD_ATTEMPTS):
            try:
                return self.db.write(lambda session: self._record(session, dataset, record))
            except IntegrityError:
                if attempt == RECORD_ATTEMPTS - 1:
                    raise
        raise AssertionError("unreachable")

    def _check_same_edits(self, session: Session, path: Path, records: list[dict[str, Any]]) -> None:
        """A `DataError` naming the line and key when an edit is already in the database (or
        earlier in the file) as the same edit, exported from the same place, with other content:
        a record edited by hand would otherwise be skipped as "already present" and its change lost."""
        seen: set[str] = set()
        for number, record in enumerate(records, start=1):
            for k, edit in enumerate(record["edits"]):
                where, origin = f"line {number}.edits[{k}]", _origin(record, edit)
                if origin in seen:
                    continue  # its copies agree (`check_copies_agree`)
                seen.add(origin)
                stored = self._existing(session, origin)
                if stored is not None:
                    _check_same(path, where, edit, {key: getattr(stored, key) for key in _SAME_EDIT_KEYS},
                                f"edit {stored.id} of this database, which it was exported as")

    def _existing(self, session: Session, origin: str) -> CaptionEditRow | None:
        """The edit ``origin`` names in this database: the edit itself when it was exported from
        this database (its rows carry no origin), else the edit imported with that origin. None
        for an edit of this database it does not hold (restored from a backup older than the
        export): it is imported again."""
        source, _, number = origin.rpartition(":")
        if source == self.db.instance_id and number.isdigit():
            return session.get(CaptionEditRow, int(number))
        return session.scalar(select(CaptionEditRow).where(CaptionEditRow.origin == origin))

    def _record(self, session: Session, dataset: Dataset, record: dict[str, Any]) -> tuple[int, int]:
        dataset_id = ensure_dataset(session, dataset).id
        decision_id = self._decision(session, dataset_id, record) if record.get("decision") else None
        added = skipped = 0
        edit_ids = []
        for edit in record["edits"]:
            origin = _origin(record, edit)
            existing = self._existing(session, origin)
            if existing is None:
                existing = self._edit(session, dataset, dataset_id, decision_id, edit, origin)
                added += 1
            else:
                skipped += 1
            edit_ids.append(existing.id)
        set_row = self._set(session, self.set_name or record["set"], record["author"])  # locked after the edits, as blame's fixes
        for edit_id, edit in zip(edit_ids, record["edits"]):
            self._item(session, set_row.id, edit_id, edit)
        if decision_id is not None and record.get("flipped") is not None:
            self._counterfactual(session, decision_id, edit_ids, record, added)
        return added, skipped

    def _decision(self, session: Session, dataset_id: int, record: dict[str, Any]) -> int:
        """The step decision of ``record`` in this database: its own when the record was exported
        from here, else the imported copy of its run, episode and decision (made on first use)."""
        source = record["record_id"].split(":", 1)[0]
        own = session.get(StepDecisionRow, record["decision"].get("id")) if source == self.db.instance_id else None
        if own is not None:
            return own.id
        run_info, model = record["run"], record["model"]
        origin = f"{source}:{run_info['id']}"
        run = next((r for r in session.scalars(select(RunRow).where(RunRow.dataset_id == dataset_id, RunRow.split == run_info["split"]))
                    if r.config.get("imported_from") == origin), None)
        if run is None:
            model_row = ensure_model(session, ModelInfo(model["name"], model["path"], model["adapter"], model["revision"]))
            run = RunRow(dataset_id=dataset_id, model_id=model_row.id, split=run_info["split"], decode=run_info["decode"],
                         template_revision=record["template_revision"], created_at=datetime.fromisoformat(run_info["created_at"]),
                         config={**json.loads(run_info["config_json"]), "imported_from": origin},
                         metrics=json.loads(run_info["metrics_json"]))
            session.add(run)
            session.flush()
        episode = session.scalar(select(EpisodeResultRow).where(EpisodeResultRow.run_id == run.id,
                                                                EpisodeResultRow.instr_id == record["instr_id"]))
        if episode is None:
            e = record["episode"]
            episode = EpisodeResultRow(
                run_id=run.id, instr_id=record["instr_id"], scan=record["scan"],
                trajectory=[[p["viewpoint"], p["heading"], p["elevation"]] for p in e["trajectory"]], ne=e["ne"],
                success=e["success"], oracle_success=e["oracle_success"], spl=e["spl"], tl=e["tl"], ndtw=e["ndtw"],
                sdtw=e["sdtw"], first_wrong_step=e["first_wrong_step"], n_steps=e["n_steps"])
            session.add(episode)
            session.flush()
        decision = session.scalar(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id,
                                                                StepDecisionRow.step == record["step"]))
        if decision is None:
            decision = StepDecisionRow(
                episode_id=episode.id, step=record["step"], viewpoint=record["viewpoint"], view=record["view"],
                candidates=[{"viewpoint": c["viewpoint"], "view": c["view"], "direction": c["direction"],
                             "caption": c["original_caption"]} for c in record["candidates"]],
                probabilities=record["probabilities_before"], generated_text=record["generated_text_before"],
                choice=record["choice_before"], teacher_choice=record["teacher_action"]["choice"],
                answer=record["answer_before"], prompt_hash=record["prompt_hash"],
                details=json.loads(record["decision"]["details_json"]))
            session.add(decision)
            session.flush()
        return decision.id

    def _edit(self, session: Session, dataset: Dataset, dataset_id: int, decision_id: int | None,
              edit: dict[str, Any], origin: str) -> CaptionEditRow:
        check_view(dataset, edit["scan"], edit["viewpoint"], edit["view"])
        chain = probe_chain(decision_id) if edit["scope"] == "probe" and decision_id is not None else CORRECTION_CHAIN
        head = chain_head(session, dataset_id, edit["scan"], edit["viewpoint"], edit["view"], chain)
        row = CaptionEditRow(dataset_id=dataset_id, scan=edit["scan"], viewpoint=edit["viewpoint"], view=edit["view"],
                             scope=edit["scope"] if decision_id is not None else "correction", chain=chain,
                             action=edit["action"], old_text=edit["old_text"], new_text=edit["new_text"], author=edit["author"],
                             reason=edit.get("reason"), created_at=datetime.fromisoformat(edit["created_at"]),
                             parent_id=head.id if head else None, decision_id=decision_id, origin=origin)
        session.add(row)
        session.flush()
        return row

    def _set(self, session: Session, name: str, author: str) -> CorrectionSetRow:
        """The set called ``name``, made when there is none. Its row is locked until the record's
        transaction ends, as every writer of a set's items locks it (`storage.corrections._set_row`):
        on PostgreSQL an add of the same edit then waits for the import's items instead of meeting
        them uncommitted in the unique index (a unique violation once the import commits)."""
        row = session.scalar(select(CorrectionSetRow).where(CorrectionSetRow.name == name).with_for_update(key_share=True))
        if row is None:
            from storage.corrections import check_new_set_name

            check_new_set_name(session, check_name(name, "set"))  # not a look-alike of a set held
            row = CorrectionSetRow(name=name, author=author, notes="imported")
            session.add(row)
            session.flush()
        return row

    def _item(self, session: Session, set_id: int, edit_id: int, edit: dict[str, Any]) -> None:
        item = session.scalar(select(CorrectionItemRow).where(CorrectionItemRow.set_id == set_id, CorrectionItemRow.edit_id == edit_id))
        if item is None:
            updated_at = datetime.fromisoformat(edit["updated_at"])
            item = CorrectionItemRow(set_id=set_id, edit_id=edit_id, author=edit["author"], status=edit["status"], review=edit["review"],
                                     reviewer=edit.get("reviewer"), notes=edit.get("notes") or "", updated_at=updated_at)
            session.add(item)
            if item.review != "pending":  # the verdict the record carries, as the history's one event
                session.flush()
                session.add(ReviewEventRow(item_id=item.id, review=item.review, reviewer=item.reviewer, notes=item.notes,
                                           created_at=updated_at))

    def _counterfactual(self, session: Session, decision_id: int, edit_ids: list[int], record: dict[str, Any], added: int) -> None:
        if not added:
            return  # already imported with its edits
        probabilities = record.get("probabilities_after")
        rerollout = record.get("rerollout") or {}
        row = CounterfactualRow(
            decision_id=decision_id, choice=record.get("choice_after"), probabilities=probabilities,
            details={"choice": record.get("choice_after"), "imported_from": record["record_id"]},
            flipped=bool(record.get("flipped")),
            trajectory=[[p["viewpoint"], p["heading"], p["elevation"]] for p in rerollout["trajectory"]] if rerollout else None,
            metrics=json.loads(rerollout["metrics_json"]) if rerollout else None)
        session.add(row)
        session.flush()
        session.add_all(CounterfactualEditRow(counterfactual_id=row.id, edit_id=i) for i in sorted(set(edit_ids)))


#: what makes two copies of an edit the same edit (kept verbatim by export and import)
_SAME_EDIT_KEYS = ("scan", "viewpoint", "view", "action", "old_text", "new_text", "author", "reason")


def _origin(record: dict[str, Any], edit: dict[str, Any]) -> str:
    """An edit's identity across databases: where it was first written, and its id there."""
    return edit.get("origin") or f"{record['record_id'].split(':', 1)[0]}:{edit['id']}"


ORIGIN_CHARS = CaptionEditRow.origin.type.length


def _check_origin(path: Path, where: str, record: dict[str, Any], edit: dict[str, Any]) -> None:
    """A `DataError` when the edit's origin (its own, else made of the record id) is longer than
    the database column holding it."""
    origin = _origin(record, edit)
    if len(origin) > ORIGIN_CHARS:
        key = f"{where}.origin" if edit.get("origin") else f"{where.split('.', 1)[0]}.record_id"
        raise DataError(path, f"the edit's origin {origin[:40]!r}… is {len(origin)} characters: at most {ORIGIN_CHARS} "
                        "characters (the source database's id and the edit's id there)", key)


def check_copies_agree(path: Path, records: list[dict[str, Any]]) -> None:
    """A `DataError` naming line and key when two copies of one edit in the file disagree."""
    seen: dict[str, tuple[str, dict[str, Any]]] = {}
    for number, record in enumerate(records, start=1):
        for k, edit in enumerate(record["edits"]):
            where, origin = f"line {number}.edits[{k}]", _origin(record, edit)
            if origin in seen:
                _check_same(path, where, edit, seen[origin][1], f"the same edit at {seen[origin][0]}")
            else:
                seen[origin] = (where, edit)


def _check_same(path: Path, where: str, edit: dict[str, Any], other: dict[str, Any], what: str) -> None:
    for key in _SAME_EDIT_KEYS:
        if edit.get(key) != other.get(key):
            raise DataError(path, f"{edit.get(key)!r} differs from {what} ({other.get(key)!r}): an exported edit "
                            "cannot be changed in its record (make the change as a new edit, in the studio or with a "
                            "rule); nothing was imported", f"{where}.{key}")


def check_against_manifest(path: Path) -> None:
    """When ``path`` sits in an export folder whose ``manifest.json`` lists it, a `DataError`
    unless its bytes are the listed ones (a copy cut at a line boundary parses, and would import
    part of the set silently)."""
    manifest_path = path.parent / "manifest.json"
    if not manifest_path.is_file():
        return
    manifest = read_json(manifest_path)
    files = manifest.get("files") if isinstance(manifest, dict) else None
    entry = files.get(path.name) if isinstance(files, dict) else None
    if not isinstance(entry, dict) or "sha256" not in entry:
        return
    digest = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    if digest is not None and digest != entry["sha256"]:
        raise DataError(path, f"differs from what {manifest_path} lists ({entry.get('bytes', '?')} bytes listed, "
                        f"{path.stat().st_size} here; sha256 differs): a cut or altered copy (import the export as "
                        "written, or copy the file out of the export folder to import it as it is)")


@dataclass(frozen=True)
class PreparedImport:
    """A records file read, checked (its export manifest, every line) and with every record's
    dataset found: all an import needs before a database is opened (`prepare_import`)."""

    path: Path
    records: list[dict[str, Any]]
    datasets: dict[str, Dataset]


def prepare_import(path: Path, data: Dataset | None = None) -> PreparedImport:
    """Read and check ``path`` and find its records' datasets; nothing is written anywhere."""
    path = Path(path)
    check_against_manifest(path)
    records = read_records(path)
    check_copies_agree(path, records)
    datasets = record_datasets(path, records, data)
    for number, record in enumerate(records, start=1):  # every edit's view exists, before a database is opened
        dataset = datasets[record["dataset"].get("fingerprint", "")]
        if record.get("decision") is not None:
            check_decision_part(path, f"line {number}", dataset, record)
        for k, edit in enumerate(record["edits"]):
            try:
                check_view(dataset, edit["scan"], edit["viewpoint"], edit["view"])
            except LangNavError as exc:
                raise DataError(path, f"{exc}; nothing was imported", f"line {number}.edits[{k}]") from None
    return PreparedImport(path, records, datasets)


def check_decision_part(path: Path, where: str, dataset: Dataset, record: dict[str, Any]) -> None:
    """A `DataError` at ``where`` unless a decision record's ``split`` holds its ``instr_id``, of
    its ``scan``, and its ``step`` is a decision of its episode (1..``n_steps``) taken at its
    ``viewpoint`` (the trajectory's entry ``step - 1``) facing a ``view`` 0..35: the importer
    stores them as the run's decision, which an export, ``blame`` or the studio rebuild from the
    dataset (a step 0 failed the set's export with a KeyError traceback)."""
    try:
        episode, _ = dataset.episode(record["split"], record["instr_id"])
    except LangNavError as exc:
        raise DataError(path, f"{exc}; nothing was imported", f"{where}.instr_id") from None
    trajectory, steps = record["episode"]["trajectory"], record["episode"]["n_steps"]
    problems = [
        ("scan", episode.scan != record["scan"], f"{record['scan']!r}, but {record['instr_id']} is in scan {episode.scan}"),
        ("step", not 1 <= record["step"] <= min(steps, len(trajectory)),
         f"step {record['step']} is not a decision of the record's episode (1..{steps})"),
        ("view", not 0 <= record["view"] < VIEWS_PER_VIEWPOINT,
         f"view {record['view']} is out of range 0..{VIEWS_PER_VIEWPOINT - 1}"),
    ]
    for key, wrong, problem in problems:
        if wrong:
            raise DataError(path, f"{problem}; nothing was imported", f"{where}.{key}")
    stood = trajectory[record["step"] - 1]["viewpoint"]
    if stood != record["viewpoint"]:
        raise DataError(path, f"{record['viewpoint']!r}, but the episode's trajectory is at {stood!r} at step "
                              f"{record['step']}; nothing was imported", f"{where}.viewpoint")


def unmatchable_edits(records: list[dict[str, Any]], specials_of: Callable[[Any], Sequence[str]] = lambda model: ()
                      ) -> list[tuple[str, str, str]]:
    """``(key, text, reason)`` of every edited caption of ``records`` that the greedy reading could
    never match (`core.prompting.answers.unmatchable`: capitals, surrounding spaces, ``</s>``, and
    the texts of the special tokens ``specials_of(record["model"])`` gives, e.g. those of the
    record's model's tokenizer). An import keeps them as logged (`read_records`: an older studio
    let them through, and a log is history), where a studio edit now refuses them; the caller says so."""
    found = []
    for number, record in enumerate(records, start=1):
        for k, edit in enumerate(record["edits"]):
            reason = unmatchable(edit["new_text"], specials_of(record.get("model"))) if edit["action"] == "edit" else None
            if reason:
                found.append((f"line {number}.edits[{k}].new_text", edit["new_text"], reason))
    return found


def import_records(db: Database, path: Path | PreparedImport, *, data: Dataset | None = None,
                   set_name: str | None = None) -> dict[str, int]:
    """Import ``records.jsonl`` (or what `prepare_import` made of it) into ``db``; returns counts
    (records, edits added, edits skipped).

    The dataset of each record is ``data`` when its fingerprint matches, else the record's
    dataset path (which must hold byte-identical files): `record_datasets` finds them all, so a
    missing or changed dataset is an error before anything is written.
    """
    if set_name is not None:
        check_name(set_name, "--set")
    prepared = path if isinstance(path, PreparedImport) else prepare_import(path, data)
    return Importer(db, prepared.datasets, set_name).run(prepared.path, prepared.records)


def record_datasets(path: Path, records: list[dict[str, Any]], data: Dataset | None = None) -> dict[str, Dataset]:
    """The dataset of every record, by fingerprint: ``data`` when it matches, else the folder the
    record names, which must hold the same files; a `DataError` naming ``path`` otherwise (and
    saying that ``data``, when given, does not match either)."""
    found: dict[str, Dataset] = {}
    for record in records:
        info = record["dataset"]
        fingerprint = info.get("fingerprint", "")
        if fingerprint in found:
            continue
        if data is not None and fingerprints(data)[0] == fingerprint:
            found[fingerprint] = data
            continue
        root = Path(str(info.get("path", "")))
        given = "" if data is None else f"; --data {data.root} is no identical copy either (it holds other files)"
        if not root.is_dir():
            advice = "; pass --data with an identical copy" if data is None else given
            raise DataError(path, f"dataset {root} not found{advice}", "dataset.path")
        dataset = Dataset(root)
        if fingerprints(dataset)[0] != fingerprint:
            raise DataError(path, f"dataset at {root} differs from the one the records were made on{given}",
                            "dataset.fingerprint")
        found[fingerprint] = dataset
    return found
