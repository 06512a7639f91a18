"""Test helper: the correction set most export and import tests start from (the ``curated``
fixture of ``conftest.py``) and reading an export's records back."""

from __future__ import annotations

import json
from pathlib import Path

from storage import add_items, create_set, episode_steps, record_counterfactual, record_edit, review_item, submit_set

FIX_TEXT = "a dining table <b>with</b> chairs — café"


def curated_set(recorded):
    """(db, dataset, decision, edits) of set ``fixes``: an accepted caption fix + counterfactual,
    an accepted probe, a pending fix and a draft, at step 2 of 1_1 of ``recorded``'s run."""
    db, dataset, run_id = recorded
    decision = episode_steps(db, run_id, "1_1")[1]  # at a, candidates b/f (view 12), c (14), e (18)
    fix = record_edit(db, dataset, "synth01", "a", 12, FIX_TEXT, scope="correction", author="ann", decision_id=decision["id"],
                      reason="wrong room")
    probe = record_edit(db, dataset, "synth01", "a", 14, "stairs going up", scope="probe", author="bob", decision_id=decision["id"])
    pending = record_edit(db, dataset, "synth01", "c", 0, "a blue sofa", scope="correction", author="cat")
    draft = record_edit(db, dataset, "synth01", "c", 1, "a lamp", scope="correction", author="cat")
    flipped_to = 2 if decision["choice"] != 2 else 0
    record_counterfactual(db, decision["id"], [fix.id], {"choice": flipped_to, "scores": [{"probability": 0.1}] * 4 + [{"probability": 0.6}]},
                          trajectory=[["a", 0.0, 0.0], ["c", 1.0, 0.0]], metrics={"sr": 1.0})
    create_set(db, "fixes", "ann")
    add_items(db, "fixes", [fix.id, probe.id, pending.id])
    submit_set(db, "fixes")
    add_items(db, "fixes", [draft.id])
    review_item(db, "fixes", fix.id, "accepted", "rev")
    review_item(db, "fixes", probe.id, "accepted", "rev")
    return db, dataset, decision, {"fix": fix, "probe": probe, "pending": pending, "draft": draft, "flipped_to": flipped_to}


def records_of(out: Path) -> list[dict]:
    """The records of the export in folder ``out``."""
    return [json.loads(line) for line in (out / "records.jsonl").read_text(encoding="utf-8").splitlines()]
