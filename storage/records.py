"""Export records: one self-contained JSON object per corrected decision point.

Items of a correction set are grouped by (decision, edit type): a caption fix (scope
``correction``) or a counterfactual probe (scope ``probe``); an edit made without a decision
forms a record of its own with the decision fields null. Every record carries what retraining or
a captioner fix needs without the database: the instruction, the candidates with original and
edited captions, the prompt before and after the edits (rebuilt with core's templater: a caption
fix changes the view everywhere, history included; a probe only this decision's panorama), the
probabilities and choice before and after (the latest counterfactual result whose edit set
covers the record's edits), the teacher's action, the edits with their status and review, and
the provenance (model, template, captioner revisions). Nested values are typed uniformly (e.g.
trajectory points are objects, free-form dicts are JSON strings) so `datasets` can read the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from sqlalchemy import select
from sqlalchemy.orm import Session

from core.errors import DataError
from core.prompting.template import PromptOptions, answer_text
from core.world.captions import CaptionOverlay
from core.world.dataset import Dataset
from storage.counterfactuals import counterfactuals_of
from storage.replay import ReplayedStep, panorama_with, replay
from storage.schema import (
    CaptionEditRow, CorrectionItemRow, CorrectionSetRow, DatasetRow, EpisodeResultRow, ModelRow, RunRow, StepDecisionRow,
)

SCHEMA_VERSION = 1
EDIT_TYPES = {"correction": "caption_fix", "probe": "counterfactual_probe"}
_CHUNK = 5000


@dataclass
class RecordGroup:
    """The items of one record: a decision (or None) and the edits of one scope made on it."""

    decision_id: int | None
    scope: str
    items: list[dict[str, Any]] = field(default_factory=list)


def load_groups(session: Session, set_name: str, statuses: list[str], reviews: list[str]) -> list[RecordGroup]:
    """Items of a set passing the filters, grouped into records, in order of first edit."""
    query = (select(CaptionEditRow, CorrectionItemRow).join(CorrectionItemRow, CorrectionItemRow.edit_id == CaptionEditRow.id)
             .join(CorrectionSetRow, CorrectionItemRow.set_id == CorrectionSetRow.id)
             .where(CorrectionSetRow.name == set_name, CorrectionItemRow.status.in_(statuses),
                    CorrectionItemRow.review.in_(reviews)).order_by(CaptionEditRow.id))
    groups: dict[tuple[Any, ...], RecordGroup] = {}
    for edit, item in session.execute(query):
        key = (edit.decision_id, edit.scope) if edit.decision_id is not None else ("edit", edit.id)
        group = groups.setdefault(key, RecordGroup(edit.decision_id, edit.scope))
        group.items.append(_edit_entry(edit, item))
    return list(groups.values())


def _edit_entry(edit: CaptionEditRow, item: CorrectionItemRow) -> dict[str, Any]:
    return {"id": edit.id, "origin": edit.origin, "parent_id": edit.parent_id, "scan": edit.scan, "viewpoint": edit.viewpoint,
            "view": edit.view, "scope": edit.scope, "action": edit.action, "old_text": edit.old_text, "new_text": edit.new_text,
            "author": edit.author, "reason": edit.reason, "created_at": edit.created_at.isoformat(), "status": item.status,
            "review": item.review, "reviewer": item.reviewer, "notes": item.notes, "updated_at": item.updated_at.isoformat(),
            "dataset_id": edit.dataset_id}


def _chunks(values: list[int]) -> Iterator[list[int]]:
    for start in range(0, len(values), _CHUNK):
        yield values[start:start + _CHUNK]


@dataclass
class DecisionContext:
    decision: StepDecisionRow
    episode: EpisodeResultRow
    run: RunRow
    model: ModelRow


def load_contexts(session: Session, decision_ids: list[int]) -> dict[int, DecisionContext]:
    """Decisions with their episode, run and model."""
    contexts: dict[int, DecisionContext] = {}
    for chunk in _chunks(decision_ids):
        query = (select(StepDecisionRow, EpisodeResultRow, RunRow, ModelRow)
                 .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
                 .join(RunRow, EpisodeResultRow.run_id == RunRow.id).join(ModelRow, RunRow.model_id == ModelRow.id)
                 .where(StepDecisionRow.id.in_(chunk)))
        for decision, episode, run, model in session.execute(query):
            contexts[decision.id] = DecisionContext(decision, episode, run, model)
    return contexts


class RecordBuilder:
    """Builds records; caches datasets and each episode's replay with the base captions."""

    def __init__(self, session: Session, open_dataset: Callable[[DatasetRow], Dataset], source: str,
                 options: PromptOptions = PromptOptions()):
        self.session = session
        self.open_dataset = open_dataset
        self.source = source
        self.options = options
        self._datasets: dict[int, tuple[DatasetRow, Dataset]] = {}
        self._replays: dict[int, list[ReplayedStep]] = {}

    def dataset(self, dataset_id: int) -> tuple[DatasetRow, Dataset]:
        if dataset_id not in self._datasets:
            row = self.session.get(DatasetRow, dataset_id)
            self._datasets[dataset_id] = (row, self.open_dataset(row))
        return self._datasets[dataset_id]

    def records(self, set_name: str, groups: list[RecordGroup]) -> Iterator[dict[str, Any]]:
        """One record per group, in the groups' order."""
        ids = [g.decision_id for g in groups if g.decision_id is not None]
        contexts = load_contexts(self.session, ids)
        counterfactuals = counterfactuals_of(self.session, ids)
        for group in groups:
            context = contexts.get(group.decision_id) if group.decision_id is not None else None
            yield self.record(set_name, group, context, counterfactuals.get(group.decision_id or -1, []))

    def record(self, set_name: str, group: RecordGroup, context: DecisionContext | None, cfs: list[Any]) -> dict[str, Any]:
        items = group.items
        first = items[0]
        row, dataset = self.dataset(first["dataset_id"])
        edits = [{k: v for k, v in item.items() if k != "dataset_id"} for item in items]
        reviews = {i["review"] for i in items}
        record: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION, "record_id": f"{self.source}:{set_name}:{first['id']}",
            "set": set_name, "edit_type": EDIT_TYPES[group.scope], "scan": first["scan"], "viewpoint": first["viewpoint"],
            "status": "submitted" if all(i["status"] == "submitted" for i in items) else "draft",
            "review": reviews.pop() if len(reviews) == 1 else "pending",
            "author": first["author"], "authors": sorted({i["author"] for i in items}),
            "created_at": first["created_at"], "updated_at": max(i["updated_at"] for i in items), "edits": edits,
            "dataset": {"path": row.path, "kind": row.kind, "fingerprint": row.fingerprint},
            "captioner_revision": row.captions_fingerprint,
        }
        record.update(self._decision_part(dataset, group, context, cfs))
        return record

    def _decision_part(self, dataset: Dataset, group: RecordGroup, context: DecisionContext | None, cfs: list[Any]) -> dict[str, Any]:
        if context is None:
            return _empty_decision()
        decision, episode, run, model = context.decision, context.episode, context.run, context.model
        try:
            ep, index = dataset.episode(run.split, episode.instr_id)
        except Exception as exc:
            raise DataError(dataset.root, f"cannot rebuild the prompt ({exc})", f"{run.split}/{episode.instr_id}") from None
        choices = choices_of(dataset, episode)
        replayed = self._replay(dataset, episode.id, ep, index, choices)
        at = replayed[decision.step - 1]
        latest = {(i["scan"], i["viewpoint"], i["view"]): i["new_text"] for i in group.items}
        overlay = CaptionOverlay(dataset.captions, latest)
        after_panorama = panorama_with(dataset, ep.scan, at, overlay, self.options)
        if group.scope == "probe" or not _touches_history(replayed[: decision.step - 1], ep.scan, latest):
            prompt_after = at.prompt_with(after_panorama, ep.instructions[index])
        else:
            prompt_after = replay(dataset, ep, index, choices[: decision.step], overlay, self.options)[-1].prompt
        edited = {k[2] for k in latest if k[:2] == (ep.scan, decision.viewpoint)}
        after = _after(cfs, {i["id"] for i in group.items})
        teacher = decision.teacher_choice
        return {
            "split": run.split, "instr_id": episode.instr_id, "step": decision.step, "view": decision.view,
            "instruction": ep.instructions[index],
            "candidates": [{"index": i, "viewpoint": c["viewpoint"], "view": c["view"], "direction": c["direction"],
                            "original_caption": c["caption"], "edited_caption": after_panorama.candidates[i].answer,
                            "edited": c["view"] in edited} for i, c in enumerate(decision.candidates)],
            "prompt_before": at.prompt, "prompt_after": prompt_after, "prompt_hash": decision.prompt_hash,
            "prompt_before_matches_run": at.prompt_hash_matches(decision.prompt_hash),
            "probabilities_before": decision.probabilities, "choice_before": decision.choice,
            "generated_text_before": decision.generated_text, "answer_before": decision.answer,
            "probabilities_after": after.probabilities if after else None, "choice_after": after.choice if after else None,
            "flipped": after.flipped if after else None,
            "rerollout": _rerollout(after),
            "teacher_action": {"choice": teacher, "viewpoint": None if teacher is None else decision.candidates[teacher]["viewpoint"],
                               "answer": answer_text(after_panorama, teacher)},
            "episode": {"trajectory": _points(episode.trajectory), "ne": episode.ne, "success": episode.success,
                        "oracle_success": episode.oracle_success, "spl": episode.spl, "tl": episode.tl, "ndtw": episode.ndtw,
                        "sdtw": episode.sdtw, "first_wrong_step": episode.first_wrong_step, "n_steps": episode.n_steps},
            "decision": {"id": decision.id, "details_json": json.dumps(decision.details, sort_keys=True)},
            "run": {"id": run.id, "split": run.split, "decode": run.decode, "created_at": run.created_at.isoformat(),
                    "config_json": json.dumps(run.config, sort_keys=True), "metrics_json": json.dumps(run.metrics, sort_keys=True)},
            "model": {"name": model.name, "path": model.path, "adapter": model.adapter, "revision": model.revision},
            "template_revision": run.template_revision,
        }

    def _replay(self, dataset: Dataset, episode_id: int, episode: Any, index: int, choices: list[int | None]) -> list[ReplayedStep]:
        if episode_id not in self._replays:
            self._replays[episode_id] = replay(dataset, episode, index, choices, None, self.options)
        return self._replays[episode_id]


def choices_of(dataset: Dataset, episode: EpisodeResultRow) -> list[int | None]:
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


def _touches_history(steps: list[ReplayedStep], scan: str, keys: dict[tuple[str, str, int], str]) -> bool:
    return any((scan, s.viewpoint, p.candidate.view) in keys for s in steps for p in s.panorama.candidates)


def _after(cfs: list[Any], edit_ids: set[int]) -> Any:
    covering = [cf for cf in cfs if edit_ids <= set(cf.edit_ids)]
    return covering[-1] if covering else None


def _points(trajectory: list[Any] | None) -> list[dict[str, Any]] | None:
    if trajectory is None:
        return None
    return [{"viewpoint": p[0], "heading": float(p[1]), "elevation": float(p[2])} for p in trajectory]


def _rerollout(after: Any) -> dict[str, Any] | None:
    if after is None or after.trajectory is None:
        return None
    return {"trajectory": _points(after.trajectory), "metrics_json": json.dumps(after.metrics or {}, sort_keys=True)}


def _empty_decision() -> dict[str, Any]:
    keys = ("split", "instr_id", "step", "view", "instruction", "prompt_before", "prompt_after", "prompt_hash",
            "prompt_before_matches_run", "probabilities_before", "choice_before", "generated_text_before", "answer_before",
            "probabilities_after", "choice_after", "flipped", "rerollout", "teacher_action", "episode", "decision", "run",
            "model", "template_revision")
    return {"candidates": [], **{k: None for k in keys}}


def write_jsonl(path: Path, records: Iterator[dict[str, Any]]) -> int:
    """Write records one per line (UTF-8, unicode kept verbatim); returns how many."""
    count = 0
    with open(path, "w", encoding="utf-8") as handle:
        for record in records:
            handle.write(json.dumps(record, ensure_ascii=False) + "\n")
            count += 1
    return count
