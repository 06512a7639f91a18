"""The export's bytes are pinned: a deterministic database on the real R2R data (two scans, random
runs on train and val_seen, probe and correction chains with undos, multi-edit records, edits
without a decision, counterfactuals with and without a re-rollout, pending items, items undone
since) must export exactly the ``records.jsonl`` / ``train.jsonl`` it exported before the export
was optimised (less the undone items, skipped since).

The digests were taken from the straightforward implementation (one full prompt rebuild per
record); the database's instance id and the dataset path are replaced by placeholders first.
The same bytes must come out when worker processes write parts of ``records.jsonl``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import random
from datetime import datetime, timedelta, timezone

import pytest
from sqlalchemy import select, update

from core.counterfactual import edited_context, step_context
from core.eval import run_rollouts, score_rollouts
from core.policy import RandomPolicy
import storage.export
from storage import ModelInfo, record_parts, record_run
from storage.browse import stored_episode
from storage.export import export_set
from storage.overlay import accepted_corrections
from storage.schema import (
    CaptionEditRow, CorrectionItemRow, CorrectionSetRow, CounterfactualEditRow, CounterfactualRow, EpisodeResultRow,
    RunRow, StepDecisionRow,
)

pytestmark = pytest.mark.real_data

#: since 17 Dec (third change): a record holding an edit and its re-edit of one view takes its "after" from a re-run of
#: the newest edit (5 of the 215 records had none; nothing else changed; before: records bad93658…)
#: since 17 Dec (second change): a record's prompt_after shows every fix of the set in effect (its own winning), a
#: probe record's probes on its panorama only, "after" comes from a re-run within those edits (after_edit_ids), and
#: the caption files / train.jsonl take each view's newest fix, not the last exported record's; the next test checks
#: every prompt against core's re-run prompt (before: records 6739e178…, train 9b4bfede…; before undone items were
#: skipped: records d31e3b95…, train 9eb09814…)
PINNED = {
    "records.jsonl": "8ef6e54b2665a8ec99818aecfc2123f71e0deffe1e7dcb7c76be9cee37655441",
    "train.jsonl": "aaf4ee1f61e8554f7b45bbbd261024bda0b3aa6818a67146202d8a945bc99cde",
}
T0 = datetime(2026, 3, 1, tzinfo=timezone.utc)
WORDS = ("a", "kitchen", "hallway", "with", "white", "table", "stairs", "door", "café", "<b>rug</b>", "🙂")


def _runs(db, dataset) -> None:
    scans = sorted({e.scan for e in dataset.episodes("val_seen")})[:2]
    for split, seed in (("train", 0), ("val_seen", 1)):
        instructions = [(e, k) for e, k in dataset.instructions(split) if e.scan in scans][:25]
        rollouts = run_rollouts(dataset, instructions, RandomPolicy(seed))
        metrics, _ = score_rollouts(dataset, split, rollouts)
        record_run(db, dataset, ModelInfo("random", revision=str(seed)), split, "greedy", rollouts, metrics)
    db.write(lambda session: session.execute(update(RunRow).values(created_at=T0)))


def _edits(db, rng: random.Random) -> list[dict]:
    with db.read() as session:
        dataset_id = session.scalar(select(RunRow.dataset_id))
        pool = session.execute(select(StepDecisionRow.id, EpisodeResultRow.scan, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
                               .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
                               .order_by(StepDecisionRow.id)).all()
    heads, rows = {}, []
    for edit_id in range(1, 601):
        decision, scan, viewpoint, candidates = rng.choice(pool)
        candidate = rng.choice(candidates)
        scope = "probe" if rng.random() < 0.5 else "correction"
        chain = f"probe:{decision}" if scope == "probe" else "correction"
        key = (scan, viewpoint, candidate["view"], chain)
        parent, old = heads.get(key, (None, candidate["caption"]))
        undo = parent is not None and rng.random() < 0.2
        new = old + " (undone)" if undo else " ".join(rng.choice(WORDS) for _ in range(rng.randint(3, 9)))
        rows.append({"id": edit_id, "dataset_id": dataset_id, "scan": scan, "viewpoint": viewpoint, "view": candidate["view"],
                     "scope": scope, "chain": chain, "action": "undo" if undo else "edit", "old_text": old, "new_text": new,
                     "author": f"author{rng.randrange(5)}", "reason": rng.choice(("wrong room", None)),
                     "created_at": T0 + timedelta(seconds=edit_id), "parent_id": parent,
                     "decision_id": None if edit_id % 50 == 0 else decision, "origin": None})
        heads[key] = (edit_id, new)
    db.write(lambda session: session.connection().execute(CaptionEditRow.__table__.insert(), rows))
    return rows


def _curation(db, rows: list[dict], rng: random.Random) -> None:
    chosen = rng.sample(rows, 300)
    items = [{"set_id": 1, "edit_id": r["id"], "author": r["author"], "status": "submitted",
              "review": "pending" if n % 7 == 0 else "accepted", "reviewer": "rev", "notes": "n" * (n % 3),
              "created_at": T0, "updated_at": T0 + timedelta(minutes=n)} for n, r in enumerate(chosen)]
    with_decision = [r for r in chosen if r["decision_id"] is not None]
    cfs = [{"id": n, "decision_id": r["decision_id"], "choice": rng.choice((None, 0, 1)), "probabilities": [0.25, 0.75],
            "details": {}, "flipped": n % 2 == 0, "trajectory": [["x", 0.5, 0.0]] if n % 3 == 0 else None,
            "metrics": {"sr": 1.0} if n % 3 == 0 else None, "created_at": T0}
           for n, r in enumerate(with_decision[:120], start=1)]
    links = [{"counterfactual_id": n, "edit_id": r["id"]} for n, r in enumerate(with_decision[:120], start=1)]

    def write(session) -> None:
        session.execute(CorrectionSetRow.__table__.insert(), [{"id": 1, "name": "pinned", "author": "a", "notes": "", "created_at": T0}])
        session.connection().execute(CorrectionItemRow.__table__.insert(), items)
        session.connection().execute(CounterfactualRow.__table__.insert(), cfs)
        session.connection().execute(CounterfactualEditRow.__table__.insert(), links)

    db.write(write)


def _digest(path, db, dataset) -> str:
    data = path.read_bytes().replace(db.instance_id.encode(), b"<db>")
    for root in sorted({str(dataset.root.resolve()), str(dataset.root)}, key=len, reverse=True):  # stored resolved
        data = data.replace(root.encode(), b"<data>")
    return hashlib.sha256(data).hexdigest()


@pytest.mark.slow
def test_export_bytes_are_pinned(db, r2r_dataset, tmp_path, monkeypatch):
    rng = random.Random(11)
    _runs(db, r2r_dataset)
    _curation(db, _edits(db, rng), rng)
    manifest = export_set(db, "pinned", tmp_path / "out", include_pending=True, data=r2r_dataset)
    assert manifest["counts"]["records"] > 200 and manifest["counts"]["train_examples"] > 0
    assert manifest["counts"]["undone_skipped"] == len(manifest["skipped"]["undone"]) == 17
    assert {name: _digest(tmp_path / "out" / name, db, r2r_dataset) for name in PINNED} == PINNED
    # the same bytes from three processes (two worker processes write parts of records.jsonl)
    parallel = export_set(db, "pinned", tmp_path / "parallel", include_pending=True, data=r2r_dataset, workers=3)
    assert {name: _digest(tmp_path / "parallel" / name, db, r2r_dataset) for name in PINNED} == PINNED
    assert parallel["counts"] == manifest["counts"] and parallel["versions"] == manifest["versions"]
    assert sorted(p.name for p in (tmp_path / "parallel").iterdir()) == ["captions", "manifest.json", "records.jsonl", "train.jsonl"]
    # and when the survey that balances the parts sees only every 4th item (as for large sets)
    monkeypatch.setattr(storage.export, "survey", functools.partial(record_parts.survey, sample=4, min_sampled=1))
    with db.read() as session:
        sampled = record_parts.survey(session, record_parts.Selection("pinned", ("submitted",), ("accepted", "pending")), 4, 1)
    assert 0 < sum(n for _, n in sampled.episodes) < manifest["counts"]["records"] / 2
    export_set(db, "pinned", tmp_path / "sampled", include_pending=True, data=r2r_dataset, workers=3)
    assert {name: _digest(tmp_path / "sampled" / name, db, r2r_dataset) for name in PINNED} == PINNED


@pytest.mark.slow
def test_every_record_prompt_after_is_the_studios_re_run_prompt_under_the_sets_fixes(db, r2r_dataset, tmp_path):
    """Each decision record's ``prompt_after`` is what core builds for a re-run of that step
    (`edited_context` over the stored rollout): every fix of the set in effect (the overlay `loop`
    sees, `accepted_corrections`) everywhere, the record's own fixes winning, and a probe
    record's probes on its panorama only; the caption files hold the same fixes."""
    rng = random.Random(11)
    _runs(db, r2r_dataset)
    _curation(db, _edits(db, rng), rng)
    export_set(db, "pinned", tmp_path / "out", include_pending=True, data=r2r_dataset)
    with db.read() as session:
        fixes = accepted_corrections(session, session.scalar(select(RunRow.dataset_id)), include_pending=True, set_names=["pinned"])
        runs = {run.split: run.id for run in session.scalars(select(RunRow))}
    records = [json.loads(line) for line in (tmp_path / "out" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    checked = 0
    for record in records:
        if record["step"] is None:
            continue
        episode, k = r2r_dataset.episode(record["split"], record["instr_id"])
        context = step_context(r2r_dataset, episode, k, stored_episode(db, runs[record["split"]], record["instr_id"]).rollout,
                               record["step"])
        scan_fixes = {key: text for key, text in fixes.items() if key[0] == episode.scan}
        own = {(e["scan"], e["viewpoint"], e["view"]): e["new_text"] for e in record["edits"]}
        if record["edit_type"] == "caption_fix":
            expected = edited_context(context, {**scan_fixes, **own}, "episode")
        else:
            expected = edited_context(context, scan_fixes, "episode", probes=own)
        assert record["prompt_after"] == expected.prompt, (record["record_id"], record["edit_type"])
        assert record["prompt_before"] == context.prompt
        checked += 1
    assert checked > 200
    written = {}
    for path in (tmp_path / "out" / "captions").glob("*.json"):
        for viewpoint, views in json.loads(path.read_text(encoding="utf-8")).items():
            for view, caption in views.items():
                written[(path.stem, viewpoint, int(view))] = caption["global_cap"] if isinstance(caption, dict) else caption
    assert all(written[key] == text for key, text in fixes.items())
