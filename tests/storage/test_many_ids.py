"""Queries over lists that grow with the edit log (edit ids, corrected viewpoints) stay within
the database's limit on bound parameters: SQLite's ``SQLITE_MAX_VARIABLE_NUMBER`` (32,766 since
3.32), PostgreSQL's protocol 65,535. An ``IN`` list of one parameter per value failed with "too
many SQL variables" once a log held more; they are chunked (`storage.undos.CHUNK`) or joined."""

from __future__ import annotations

from sqlalchemy import select, update

from storage import add_items, ensure_set, record_edit
from storage.browse import edit_marks, live_edit_ids, probes_among
from storage.set_provenance import Provenance, set_provenance
from storage.schema import CorrectionItemRow, EpisodeResultRow, RunRow, StepDecisionRow
from tests.storage.many_rows import MANY, many_corrections, stock_limit


def test_edit_marks_sets_and_probe_counts_take_more_ids_than_bound_parameters(recorded):
    db, dataset, run_id = recorded
    with db.read() as session:
        dataset_id = session.scalar(select(RunRow.dataset_id).where(RunRow.id == run_id))
        instr_id, viewpoint, candidates = session.execute(
            select(EpisodeResultRow.instr_id, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
            .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
            .where(EpisodeResultRow.run_id == run_id).order_by(StepDecisionRow.id)).first()
    real = record_edit(db, dataset, "synth01", viewpoint, int(candidates[0]["view"]), "a hallway with a rug",
                       scope="correction", author="me")
    many = MANY[db.dialect]
    many_corrections(db, dataset_id, many)
    stock_limit(db)
    ids = live_edit_ids(db)
    assert len(ids) == many + 1
    assert instr_id in edit_marks(db, run_id).corrected  # the corrected viewpoints read without a view map
    assert probes_among(db, ids) == 0
    ensure_set(db, "everything", "me")
    assert add_items(db, "everything", ids) == many + 1
    assert add_items(db, "everything", ids) == 0  # all present already
    db.write(lambda session: session.execute(update(CorrectionItemRow).values(  # as review --accept all leaves them, faster
        status="submitted", review="accepted", reviewer="me")))
    assert set_provenance(db, "everything") == Provenance({"bulk": many, "me": 1}, {"me": many + 1}, many + 1, 1)
    assert real.id in ids
