"""Export records: one self-contained JSON object per corrected decision point.

Items of a correction set are grouped by (decision, edit type): a caption fix (scope
``correction``) or a counterfactual probe (scope ``probe``); an edit made without a decision
forms a record of its own with the decision fields null. Every record carries what retraining or
a captioner fix needs without the database: the instruction, the candidates with original and
edited captions, the prompt before and after the edits (rebuilt from the stored candidates by
`storage.histories`, once per episode: every caption fix of the exported set changes its view
everywhere, history included, the record's own fixes winning for their views; a probe changes
only this decision's panorama, on top of the set's fixes), the probabilities and choice before
and after (the latest counterfactual result that applied the record's edits, the newest of a
re-edited view, and no edit but them and the set's fixes in effect; ``after_edit_ids`` lists its
edits), the teacher's action, the edits with their status and review, and the provenance (model,
template, captioner revisions). Nested values are typed uniformly (e.g. trajectory points are
objects, free-form dicts are JSON strings) so `datasets` can read the file.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable, Iterator

import orjson
from sqlalchemy import and_, or_, select
from sqlalchemy.orm import Session

from core.errors import DataError, LangNavError
from core.prompting.template import PromptOptions
from core.world.captions import ViewKey
from core.world.dataset import Dataset
from core.world.episodes import parse_episodes, parse_instr_id
from core.textfiles import json_text, read_json
from storage.counterfactuals import outcomes_of
from storage.database import json_value
from storage.histories import EpisodeHistory, answer_of
from storage.idranges import among
from storage.replay import replay
from storage.schema import (
    CaptionEditRow, CorrectionItemRow, CorrectionSetRow, DatasetRow, EpisodeResultRow, ModelRow, RunRow, StepDecisionRow,
    unprocessed, utc_iso,
)


class ExportError(LangNavError):
    """An export that cannot be written (unsafe path, non-empty directory, several datasets…)."""


def one_dataset(set_name: str, dataset_ids: set[int]) -> None:
    """An `ExportError` unless the edits of a set's records (``dataset_ids``) are of one dataset."""
    if len(dataset_ids) > 1:
        raise ExportError(f"correction set {set_name!r} mixes edits of {len(dataset_ids)} datasets; export one dataset per set")


SCHEMA_VERSION = 1
EDIT_TYPES = {"correction": "caption_fix", "probe": "counterfactual_probe"}
WRITE_BUFFER = 1 << 22
#: a record's ``edits`` entry: the edit event's columns (13), then its item's (``updated_at`` is the item's)
_EDIT_KEYS = ("id", "origin", "parent_id", "scan", "viewpoint", "view", "scope", "action", "old_text", "new_text", "author",
              "reason", "created_at", "status", "review", "reviewer", "notes", "updated_at")
_ITEM_KEYS = frozenset(("status", "review", "reviewer", "notes", "updated_at"))  # of the correction item, not the edit
_TIMESTAMP_KEYS = ("created_at", "updated_at")  # read `unprocessed`, written as `utc_iso` text


def _edit_column(key: str, edits: Any, items: Any) -> Any:
    """The column that ``key`` of an exported edit is read from (timestamps as stored)."""
    column = (items if key in _ITEM_KEYS else edits)[key]
    return unprocessed(column) if key in _TIMESTAMP_KEYS else column


@dataclass
class RecordGroup:
    """The items of one record: a decision (or None) and the edits of one scope made on it."""

    decision_id: int | None
    scope: str
    dataset_id: int
    #: where the decision is: (episode id, 1-based step), None without a decision
    place: tuple[int, int] | None = None
    items: list[dict[str, Any]] = field(default_factory=list)
    dataset_ids: set[int] = field(default_factory=set)


@dataclass(frozen=True)
class Part:
    """A contiguous slice of a set's records in export order: the decision records of the episodes
    with ids ``first``..``last`` (inclusive; None: unbounded on that side), or, with ``decided``
    False, the records of edits made without a decision (which come last in an export)."""

    first: int | None
    last: int | None = None
    decided: bool = True

    def covers(self, episode_id: int) -> bool:
        """Whether the decision records of episode ``episode_id`` belong to this part."""
        return self.decided and (self.first is None or self.first <= episode_id) and (self.last is None or episode_id <= self.last)

    def where(self, edits: Any, steps: Any) -> Any:
        """The SQL condition selecting this part's items (``edits``/``steps``: table columns)."""
        if not self.decided:
            return edits.decision_id.is_(None)
        bounds = [edits.decision_id.is_not(None)]
        if self.first is not None:
            bounds.append(steps.episode_id >= self.first)
        if self.last is not None:
            bounds.append(steps.episode_id <= self.last)
        return and_(*bounds)


UNDECIDED = Part(None, None, decided=False)


def item_selection(columns: list[Any], set_name: str, statuses: list[str], reviews: list[str],
                   skip: tuple[int, ...] = ()) -> Any:
    """``select(*columns)`` over a set's items passing the filters (less the items of the edits
    ``skip``: undone ones), joined to their edit events and (outer) to the edited step
    decisions. The status/review filters are written as expressions (``status || ''``) so the
    planner walks the set's own index ``(set_id, edit_id)`` instead of the (status, review) index
    over every set (SQLite, without statistics, otherwise picks the latter: 0.9 s instead of
    0.5 s for 100,000 items among 370,000)."""
    edits, items, sets = CaptionEditRow.__table__.c, CorrectionItemRow.__table__.c, CorrectionSetRow.__table__.c
    steps = StepDecisionRow.__table__.c
    query = (select(*columns)
             .select_from(CaptionEditRow.__table__)
             .join(CorrectionItemRow.__table__, items.edit_id == edits.id).join(CorrectionSetRow.__table__, items.set_id == sets.id)
             .outerjoin(StepDecisionRow.__table__, steps.id == edits.decision_id)
             .where(sets.name == set_name, items.status.concat("").in_(statuses), items.review.concat("").in_(reviews)))
    return query.where(items.edit_id.not_in(skip)) if skip else query


def load_groups(session: Session, set_name: str, statuses: list[str], reviews: list[str],
                parts: tuple[Part, ...] | None = None, skip: tuple[int, ...] = ()) -> list[RecordGroup]:
    """Items of a set passing the filters, less those of the edits ``skip``, grouped into
    records, in order of first edit (only the items of ``parts`` when given)."""
    edits, items = CaptionEditRow.__table__.c, CorrectionItemRow.__table__.c
    steps = StepDecisionRow.__table__.c
    columns = [_edit_column(k, edits, items) for k in _EDIT_KEYS] + [edits.dataset_id, edits.decision_id, steps.episode_id, steps.step]
    query = item_selection(columns, set_name, statuses, reviews, skip).order_by(items.edit_id)  # = edits.id: the index order, no sort
    if parts is not None:
        query = query.where(or_(*(part.where(edits, steps) for part in parts)))
    groups: dict[tuple[Any, ...], RecordGroup] = {}
    for row in session.connection().execute(query).all():  # one fetchall: far cheaper than row by row
        entry = dict(zip(_EDIT_KEYS, row))  # zip stops after the edit's columns
        dataset_id, decision_id, episode_id, step = row[len(_EDIT_KEYS):]
        for key in _TIMESTAMP_KEYS:  # read as stored: 0.4 s less per 100,000 items than the type's processing
            entry[key] = utc_iso(entry[key])
        key = (decision_id, entry["scope"]) if decision_id is not None else ("edit", entry["id"])
        group = groups.get(key)
        if group is None:
            place = None if decision_id is None else (episode_id, step)
            group = groups[key] = RecordGroup(decision_id, entry["scope"], dataset_id, place)
        group.items.append(entry)
        group.dataset_ids.add(dataset_id)
    return list(groups.values())



@dataclass(frozen=True)
class SetCorrections:
    """The caption fixes in effect in an export: per view, the text of the selected correction
    item with the newest edit (``texts``), and those edits' ids (``edit_ids``)."""

    texts: dict[ViewKey, str] = field(default_factory=dict)
    edit_ids: frozenset[int] = frozenset()


def load_corrections(session: Session, set_name: str, statuses: list[str], reviews: list[str],
                     skip: tuple[int, ...] = ()) -> SetCorrections:
    """The `SetCorrections` of a set's items passing the filters, less those of the edits ``skip``."""
    edits = CaptionEditRow.__table__.c
    columns = [edits.id, edits.scan, edits.viewpoint, edits.view, edits.new_text]
    query = item_selection(columns, set_name, statuses, reviews, skip).where(edits.scope == "correction").order_by(edits.id)
    newest: dict[ViewKey, tuple[int, str]] = {}
    for edit_id, scan, viewpoint, view, text in session.connection().execute(query).all():
        newest[(scan, viewpoint, view)] = (edit_id, text)
    return SetCorrections({key: text for key, (_, text) in newest.items()}, frozenset(i for i, _ in newest.values()))

_STEP_COLUMNS = (StepDecisionRow.id, StepDecisionRow.episode_id, StepDecisionRow.step, StepDecisionRow.viewpoint,
                 StepDecisionRow.view, unprocessed(StepDecisionRow.candidates), unprocessed(StepDecisionRow.probabilities),
                 StepDecisionRow.generated_text, StepDecisionRow.choice, StepDecisionRow.teacher_choice, StepDecisionRow.answer,
                 StepDecisionRow.prompt_hash, unprocessed(StepDecisionRow.details))
_EPISODE_COLUMNS = (EpisodeResultRow.id, EpisodeResultRow.run_id, EpisodeResultRow.instr_id, EpisodeResultRow.scan,
                    EpisodeResultRow.trajectory, EpisodeResultRow.ne, EpisodeResultRow.success, EpisodeResultRow.oracle_success,
                    EpisodeResultRow.spl, EpisodeResultRow.tl, EpisodeResultRow.ndtw, EpisodeResultRow.sdtw,
                    EpisodeResultRow.first_wrong_step, EpisodeResultRow.n_steps)
_EPISODES_PER_CHUNK = 1000


class RecordBuilder:
    """Builds records from stored decisions, one episode at a time (Core queries, no ORM objects
    per row, so 100,000 records take seconds)."""

    def __init__(self, session: Session, open_dataset: Callable[[DatasetRow], Dataset], source: str,
                 options: PromptOptions = PromptOptions(), corrections: SetCorrections = SetCorrections()):
        self.session = session
        self.corrections = corrections
        self.open_dataset = open_dataset
        self.source = source
        self.options = options
        self._datasets: dict[int, tuple[DatasetRow, Dataset]] = {}
        self._instructions: dict[tuple[int, str], dict[int, Any]] = {}
        self._runs: dict[int, dict[str, Any]] = {}
        self._dataset_parts: dict[int, tuple[dict[str, Any], str]] = {}

    def _run_part(self, run: RunRow) -> dict[str, Any]:
        """The record's ``run`` object (one per run, shared by its records: never mutated)."""
        if run.id not in self._runs:
            self._runs[run.id] = {"id": run.id, "split": run.split, "decode": run.decode, "created_at": run.created_at.isoformat(),
                                  "config_json": json_text(run.config, f"run {run.id}'s config", sort_keys=True),
                                  "metrics_json": json_text(run.metrics, f"run {run.id}'s metrics", sort_keys=True)}
        return self._runs[run.id]

    def _context(self, episode: Any, run: RunRow, model: ModelRow) -> tuple:
        """What every record of one episode shares: (episode, run, its ``episode``/``run``/``model`` objects)."""
        return (episode, run, {
            "episode": {"trajectory": _points(episode.trajectory), "ne": episode.ne, "success": episode.success,
                        "oracle_success": episode.oracle_success, "spl": episode.spl, "tl": episode.tl, "ndtw": episode.ndtw,
                        "sdtw": episode.sdtw, "first_wrong_step": episode.first_wrong_step, "n_steps": episode.n_steps},
            "run": self._run_part(run),
            "model": {"name": model.name, "path": model.path, "adapter": model.adapter, "revision": model.revision}})

    def _dataset_part(self, dataset_id: int) -> tuple[dict[str, Any], str]:
        """The record's ``dataset`` object and captioner revision (one per dataset, shared: never mutated)."""
        if dataset_id not in self._dataset_parts:
            row, _ = self.dataset(dataset_id)
            self._dataset_parts[dataset_id] = ({"path": row.path, "kind": row.kind, "fingerprint": row.fingerprint},
                                               row.captions_fingerprint)
        return self._dataset_parts[dataset_id]

    def dataset(self, dataset_id: int) -> tuple[DatasetRow, Dataset]:
        if dataset_id not in self._datasets:
            row = self.session.get(DatasetRow, dataset_id)
            self._datasets[dataset_id] = (row, self.open_dataset(row))
        return self._datasets[dataset_id]

    def instruction(self, dataset: Dataset, dataset_id: int, split: str, instr_id: str) -> str:
        """An instruction's text, read with core's annotation parser (no graph loading)."""
        if (dataset_id, split) not in self._instructions:
            path = dataset.root / "annotations" / f"R2R_{split}.json"
            self._instructions[(dataset_id, split)] = {e.path_id: e for e in parse_episodes(path, read_json(path))}
        path_id, index = parse_instr_id(instr_id)
        episode = self._instructions[(dataset_id, split)].get(path_id)
        if episode is None or index >= len(episode.instructions):
            raise DataError(dataset.root / "annotations" / f"R2R_{split}.json", "instruction not found", instr_id)
        return episode.instructions[index]

    def records(self, set_name: str, groups: list[RecordGroup]) -> Iterator[dict[str, Any]]:
        """One record per group: decision records ordered by (episode, step), then edit-only ones."""
        by_episode: dict[int, list[RecordGroup]] = {}
        for group in groups:
            if group.place is not None:
                by_episode.setdefault(group.place[0], []).append(group)
        runs = {r.id: r for r in self.session.scalars(select(RunRow))}
        models = {m.id: m for m in self.session.scalars(select(ModelRow))}
        episode_ids = sorted(by_episode)
        for start in range(0, len(episode_ids), _EPISODES_PER_CHUNK):
            chunk = episode_ids[start:start + _EPISODES_PER_CHUNK]
            connection = self.session.connection()
            wanted = set(chunk)
            episodes = {e.id: e for e in connection.execute(select(*_EPISODE_COLUMNS).where(among(EpisodeResultRow.id, chunk))).all()
                        if e.id in wanted}
            steps: dict[int, list[StoredStep]] = {}
            for row in connection.execute(select(*_STEP_COLUMNS).where(among(StepDecisionRow.episode_id, chunk))
                                            .order_by(StepDecisionRow.episode_id, StepDecisionRow.step)).all():
                if row[1] in wanted:
                    steps.setdefault(row[1], []).append(StoredStep.read(row))
            counterfactuals = outcomes_of(self.session, [g.decision_id for e in chunk for g in by_episode[e]])
            for episode_id in chunk:
                episode = episodes[episode_id]
                run = runs[episode.run_id]
                context = self._context(episode, run, models[run.model_id])
                ordered = sorted(by_episode[episode_id], key=lambda g: (g.place[1], g.scope))
                history = self._history(ordered[0], episode, run, steps.get(episode_id, []), ordered[-1].place[1])
                fixed = history.overlaid(self.corrections.texts)  # the set's fixes, rendered once per episode
                for group in ordered:
                    yield self.record(set_name, group, (context, fixed), history, counterfactuals.get(group.decision_id, []))
        for group in groups:
            if group.decision_id is None:
                yield self.record(set_name, group, None, None, [])

    def _history(self, group: RecordGroup, episode: Any, run: RunRow, steps: list[StoredStep], last: int) -> EpisodeHistory:
        """The episode's prompts up to step ``last`` (the latest step any of its records needs)."""
        _, dataset = self.dataset(group.dataset_id)
        instruction = self.instruction(dataset, run.dataset_id, run.split, episode.instr_id)
        steps = steps[:last]
        if [s.step for s in steps] != list(range(1, last + 1)):
            steps = self._replayed_steps(dataset, run.split, episode, steps)[:last]
        objects_of = (lambda viewpoint, view: dataset.captions.caption(episode.scan, viewpoint, view).dense_cap) \
            if self.options.object_details else None
        return EpisodeHistory.build(instruction, episode.scan, steps, self.options, objects_of)

    def _replayed_steps(self, dataset: Dataset, split: str, episode: Any, stored: list[StoredStep]) -> list[StoredStep]:
        """Steps not stored (an imported episode keeps only its corrected decisions): rebuilt by
        replaying the trajectory through core's simulator; stored steps are kept as they are."""
        ep, index = dataset.episode(split, episode.instr_id)
        replayed = replay(dataset, ep, index, choices_of(dataset, episode))
        kept = {s.step: s for s in stored}
        result = []
        for r, choice in zip(replayed, choices_of(dataset, episode)):
            if r.step in kept:
                result.append(kept[r.step])
                continue
            result.append(StoredStep(None, None, r.step, r.viewpoint, r.view, [
                {"viewpoint": p.candidate.viewpoint, "view": p.candidate.view, "direction": p.direction, "caption": p.answer}
                for p in r.panorama.candidates], choice=choice))
        return result

    def record(self, set_name: str, group: RecordGroup, context: tuple | None, history: EpisodeHistory | None,
               cfs: list[Any]) -> dict[str, Any]:
        items = group.items
        first = items[0]
        dataset_part, captioner = self._dataset_part(group.dataset_id)
        reviews = {i["review"] for i in items}
        record: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION, "record_id": f"{self.source}:{set_name}:{first['id']}",
            "set": set_name, "edit_type": EDIT_TYPES[group.scope], "scan": first["scan"], "viewpoint": first["viewpoint"],
            "status": "submitted" if all(i["status"] == "submitted" for i in items) else "draft",
            "review": reviews.pop() if len(reviews) == 1 else "pending",
            "author": first["author"], "authors": sorted({i["author"] for i in items}),
            "created_at": first["created_at"], "updated_at": max(i["updated_at"] for i in items), "edits": items,
            "dataset": dataset_part, "captioner_revision": captioner,
        }
        if context is None or history is None:
            record.update(_empty_decision())
        else:
            record.update(self._decision_part(group, context, history, cfs))
        return record

    def _decision_part(self, group: RecordGroup, context: tuple, history: EpisodeHistory, cfs: list[Any]) -> dict[str, Any]:
        """``context``: (the episode's `_context`, ``history`` with the set's fixes, `EpisodeHistory.overlaid`)."""
        (episode, run, shared), fixed = context
        number = history.numbers[group.decision_id]
        decision = history.steps[number - 1]
        scan = episode.scan
        newest = {(i["scan"], i["viewpoint"], i["view"]): i for i in group.items}  # items in edit order: a re-edit wins
        own = {key: item["new_text"] for key, item in newest.items()}
        after_panorama, after_captions = fixed.with_edits(number, own)
        in_history = own if group.scope == "correction" else {}  # a probe: this panorama only
        prompt_before, before_hash = history.base_prompt(number)
        if fixed.touches_history(number, in_history):
            prompt_after = fixed.prompt_with(number, in_history, after_panorama)
        else:
            prompt_after = fixed.prompt(number, after_panorama)
        edited = {k[2] for k in own if k[:2] == (scan, decision.viewpoint)}
        own_ids = {item["id"] for item in newest.values()}  # a superseded edit is no longer applied by a re-run
        after = _after(cfs, own_ids, self.corrections.edit_ids)
        teacher = decision.teacher_choice
        return {
            # "view": the way the agent faced at this step (its view index at the viewpoint), not an
            # edited view (those are edits[].view): storage.record_schema.DecisionRecord
            "split": run.split, "instr_id": episode.instr_id, "step": number, "view": decision.view,
            "instruction": history.instruction,
            "candidates": [{"index": i, "viewpoint": c["viewpoint"], "view": c["view"], "direction": c["direction"],
                            "original_caption": c["caption"], "edited_caption": after_captions[i],
                            "edited": c["view"] in edited} for i, c in enumerate(decision.candidates)],
            "prompt_before": prompt_before, "prompt_after": prompt_after, "prompt_hash": decision.prompt_hash,
            "prompt_before_matches_run": before_hash == decision.prompt_hash,
            "probabilities_before": decision.probabilities, "choice_before": decision.choice,
            "generated_text_before": decision.generated_text, "answer_before": decision.answer,
            "probabilities_after": after.probabilities if after else None, "choice_after": after.choice if after else None,
            "flipped": after.flipped if after else None, "after_edit_ids": sorted(after.edit_ids) if after else None,
            "rerollout": _rerollout(after),
            "teacher_action": {"choice": teacher, "viewpoint": None if teacher is None else decision.candidates[teacher]["viewpoint"],
                               "answer": answer_of(after_captions, teacher)},
            "episode": shared["episode"],
            "decision": {"id": decision.id, "details_json": decision.details_json},
            "run": shared["run"], "model": shared["model"], "template_revision": run.template_revision,
        }


@dataclass(slots=True)
class StoredStep:
    """A step decision as the builder reads it: the columns of `_STEP_COLUMNS`, the JSON ones
    parsed, ``details`` as sorted compact JSON text (``details_json``). Read in bulk by `read`,
    or rebuilt by replay where the database does not hold the step (then ``id`` is None and the
    fields only the decision's own record reads are empty)."""

    id: int | None
    episode_id: int | None
    step: int
    viewpoint: str
    view: int
    candidates: list[dict[str, Any]]
    probabilities: list[float] | None = None
    generated_text: str | None = None
    choice: int | None = None
    teacher_choice: int | None = None
    answer: str | None = None
    prompt_hash: str | None = None
    details_json: str = "{}"

    @classmethod
    def read(cls, row: Any) -> "StoredStep":
        """A row of `_STEP_COLUMNS` (JSON columns unprocessed: a stored ``{}`` costs no parsing)."""
        details = row[12]
        return cls(*row[:5], json_value(row[5]), json_value(row[6]), *row[7:12],
                   details if details == "{}" else orjson.dumps(json_value(details), option=orjson.OPT_SORT_KEYS).decode())


def choices_of(dataset: Dataset, episode: Any) -> list[int | None]:
    """The candidate index of every step of a stored episode, recovered from its trajectory
    (candidate order depends on the graph only), then None for a final stop."""
    graph = dataset.graph(episode.scan)
    path = [point[0] for point in episode.trajectory]
    choices: list[int | None] = []
    for a, b in zip(path, path[1:]):
        options = [n.viewpoint for n in graph.bearings(a)]
        if b not in options:
            raise DataError(dataset.root, f"stored trajectory moves {a} -> {b}, which is not an edge", f"{episode.instr_id}")
        choices.append(options.index(b))
    if episode.n_steps > len(choices):
        choices.append(None)
    return choices


def _after(cfs: list[Any], edit_ids: set[int], also_allowed: frozenset[int]) -> Any:
    """The newest of ``cfs`` that applied every edit of ``edit_ids`` and none but those and ``also_allowed``."""
    covering = [cf for cf in cfs if edit_ids <= cf.edit_ids and cf.edit_ids - edit_ids <= also_allowed]
    return covering[-1] if covering else None


def _points(trajectory: list[Any] | None) -> list[dict[str, Any]] | None:
    if trajectory is None:
        return None
    return [{"viewpoint": p[0], "heading": float(p[1]), "elevation": float(p[2])} for p in trajectory]


def _rerollout(after: Any) -> dict[str, Any] | None:
    if after is None or after.trajectory is None:
        return None
    return {"trajectory": _points(after.trajectory), "metrics_json": json_text(after.metrics or {}, "a re-rollout's metrics", sort_keys=True)}


def _empty_decision() -> dict[str, Any]:
    keys = ("split", "instr_id", "step", "view", "instruction", "prompt_before", "prompt_after", "prompt_hash",
            "prompt_before_matches_run", "probabilities_before", "choice_before", "generated_text_before", "answer_before",
            "probabilities_after", "choice_after", "flipped", "after_edit_ids", "rerollout", "teacher_action", "episode", "decision", "run",
            "model", "template_revision")
    return {"candidates": [], **{k: None for k in keys}}


@contextmanager
def paused_gc() -> Iterator[None]:
    """Python's cyclic garbage collector paused for the block (usable as a decorator), then
    restored as it was. Building records allocates millions of acyclic containers, all freed by
    reference counting, while the selection's items stay alive: the collector would otherwise
    run ~30 full passes over that growing live set per 100,000 records (~20 % of an export's
    CPU). Process-wide while it lasts; concurrent exports may restore it early (only slower)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def write_jsonl(path: Path, records: Iterator[dict[str, Any]]) -> int:
    """Write records one per line (compact JSON by orjson, UTF-8, unicode kept verbatim); returns
    how many. orjson would write a non-finite float as null, but none reaches a record: its floats
    come from the scorer and the decision engine (finite: `core.eval.metrics`,
    `core.policy.lm.check_finite`) or from an import, which refuses NaN and infinities in the line
    and in its ``*_json`` texts (`storage.record_schema`), and the database stores none
    (`storage.database.json_dumps`)."""
    with open(path, "wb", buffering=WRITE_BUFFER) as handle:
        return write_lines(handle, records)


def write_lines(handle: BinaryIO, records: Iterable[dict[str, Any]]) -> int:
    """`write_jsonl` into an open binary file; returns how many records."""
    count = 0
    for record in records:
        handle.write(orjson.dumps(record, option=orjson.OPT_APPEND_NEWLINE))
        count += 1
    return count
