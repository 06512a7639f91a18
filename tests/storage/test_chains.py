"""The edit log's fold kept between calls (`storage.chains.ChainLog`): brought up to date by the
events appended since, it answers what a fold of the whole log answers, also when an event
commits below the newest one it has folded."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from core.eval import run_rollouts, score_rollouts
from core.policy import RandomPolicy
from storage import ModelInfo, episode_steps, record_edit, record_run, undo_edit
from storage.browse import edit_marks, rows_key, run_episodes, view_offerings
from storage.chains import ChainLog, EditCount
from storage.episode_edits import episode_log_key
from storage.schema import CORRECTION_CHAIN, CaptionEditRow, RunRow, probe_chain
from tests.conftest import SyntheticWorld


def _whole_log(db, dataset_id):
    """The chains in effect read from the whole log in id order (what `edit_marks` read before
    the fold was kept): {chain: (latest text, decision of the newest edit that wrote it)}."""
    with db.read() as session:
        rows = session.execute(select(CaptionEditRow.scan, CaptionEditRow.viewpoint, CaptionEditRow.view,
                                      CaptionEditRow.chain, CaptionEditRow.action, CaptionEditRow.old_text,
                                      CaptionEditRow.new_text, CaptionEditRow.decision_id)
                               .where(CaptionEditRow.dataset_id == dataset_id).order_by(CaptionEditRow.id)).all()
    first, head, wrote = {}, {}, {}
    for scan, viewpoint, view, chain, action, old, new, decision_id in rows:
        key = (scan, viewpoint, view, chain)
        first.setdefault(key, old)
        head[key] = new
        if action == "edit":
            wrote[(key, new)] = decision_id
    return {key: (text, wrote.get((key, text))) for key, text in head.items() if text != first[key]}


def _kept_fold(db, log, dataset_id):
    with db.read() as session:
        return log.in_effect(session, dataset_id)


def _dataset_id(db, run_id):
    with db.read() as session:
        return session.scalar(select(RunRow.dataset_id).where(RunRow.id == run_id))


def test_a_kept_fold_answers_what_the_whole_log_answers_after_each_edit_and_undo(recorded):
    db, dataset, run_id = recorded
    dataset_id, log = _dataset_id(db, run_id), ChainLog()
    decision = episode_steps(db, run_id, "1_1")[1]
    views = [c["view"] for c in decision["candidates"]]
    assert _kept_fold(db, log, dataset_id) == {} and edit_marks(db, run_id, log).edited == set()
    fix = record_edit(db, dataset, "synth01", "a", views[1], "a corridor", scope="correction", author="ann")
    last = {}  # the newest event logged by the steps so far
    steps = [lambda: record_edit(db, dataset, "synth01", "a", views[1], "a long corridor", scope="correction",
                                 author="bob", parent_id=fix.id),
             lambda: record_edit(db, dataset, "synth01", "a", views[0], "a staircase", scope="probe", author="ann",
                                 decision_id=decision["id"]),
             lambda: undo_edit(db, last["event"].id, author="ann"),  # the probe undone: its chain reads its original again
             lambda: undo_edit(db, last["event"].id, author="ann"),  # ... and redone
             lambda: record_edit(db, dataset, "synth01", "a", views[2], "a lamp", scope="correction", author="ann")]
    offerings = view_offerings(db, run_id)
    for step in steps:
        assert _kept_fold(db, log, dataset_id) == _whole_log(db, dataset_id)
        last["event"] = step()
        assert edit_marks(db, run_id, log, offerings) == edit_marks(db, run_id)  # kept fold and offerings, fresh queries
    assert _kept_fold(db, log, dataset_id) == _whole_log(db, dataset_id)
    assert _kept_fold(db, log, dataset_id)[("synth01", "a", views[0], probe_chain(decision["id"]))][1] == decision["id"]
    assert "1_1" in edit_marks(db, run_id, log, offerings).corrected  # it offers the corrected views


def test_an_event_committed_below_the_newest_folded_makes_the_fold_start_over(recorded):
    """PostgreSQL hands out ids before commit: an edit begun earlier can commit a lower id after a
    higher one was folded. The fold sees the count not add up and reads the whole log again."""
    db, dataset, run_id = recorded
    dataset_id, log = _dataset_id(db, run_id), ChainLog()
    first = record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")

    def insert(event_id, view, text):
        db.write(lambda s: s.add(CaptionEditRow(id=event_id, dataset_id=dataset_id, scan="synth01", viewpoint="a", view=view,
                                                scope="correction", chain=CORRECTION_CHAIN, action="edit",
                                                old_text=f"a view {view}", new_text=text, author="bob")))

    insert(first.id + 10, 13, "a red door")
    assert set(_kept_fold(db, log, dataset_id)) == {("synth01", "a", 12, CORRECTION_CHAIN), ("synth01", "a", 13, CORRECTION_CHAIN)}
    insert(first.id + 5, 14, "a late staircase")  # committed after id first.id + 10 was read
    with db.read() as session:
        assert session.scalar(select(func.count()).select_from(CaptionEditRow)) == 3
    assert _kept_fold(db, log, dataset_id) == _whole_log(db, dataset_id)
    assert _kept_fold(db, log, dataset_id)[("synth01", "a", 14, CORRECTION_CHAIN)] == ("a late staircase", None)


def test_view_offerings_are_the_episodes_whose_steps_offer_each_view(recorded):
    db, _, run_id = recorded
    expected: dict = {}
    for episode in run_episodes(db, run_id):
        for step in episode_steps(db, run_id, episode.instr_id):
            for candidate in step["candidates"]:
                expected.setdefault((episode.scan, step["viewpoint"], candidate["view"]), set()).add(episode.instr_id)
    assert view_offerings(db, run_id) == {view: frozenset(ids) for view, ids in expected.items()} and expected


def test_rows_key_changes_with_every_event_logged_also_one_committed_below_the_newest(recorded):
    """`rows_key` (what the studio keeps Browse's rows by) and `episode_log_key` (Replay's poll's
    mark) are the same between calls while nothing is logged, and change after an edit, an undo,
    and an event that commits an id below the newest one already read (PostgreSQL's late commit),
    whichever dataset it is of (an episode's: of its scan); a kept `EditCount` gives the same keys."""
    db, dataset, run_id = recorded
    episode = run_episodes(db, run_id)[0].instr_id
    kept, few = EditCount(), EditCount()  # kept counts: the same keys, read from the ids logged since
    few.MAX_GAPS = 3  # ... or, past that many missing ids, counted every time

    def key():
        found = rows_key(db, run_id)
        assert rows_key(db, run_id, kept) == found and rows_key(db, run_id, few) == found
        return found

    def log_key():
        return episode_log_key(db, run_id, episode)
    keys, log_keys = [key()], [log_key()]
    assert key() == keys[-1] and log_key() == log_keys[-1] and log_keys[-1] == (0, 0)
    edit = record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")
    keys.append(key())
    log_keys.append(log_key())
    undo_edit(db, edit.id, author="ann")
    keys.append(key())
    log_keys.append(log_key())
    dataset_id = _dataset_id(db, run_id)

    def insert(event_id, view, scan="synth01"):
        db.write(lambda s: s.add(CaptionEditRow(id=event_id, dataset_id=dataset_id, scan=scan, viewpoint="a", view=view,
                                                scope="correction", chain=CORRECTION_CHAIN, action="edit",
                                                old_text=f"a view {view}", new_text="a red door", author="bob")))
    insert(edit.id + 10, 13)
    keys.append(key())
    log_keys.append(log_key())
    insert(edit.id + 5, 14)  # committed after id edit.id + 10 was read
    keys.append(key())
    log_keys.append(log_key())
    insert(edit.id + 2, 15)  # another below the newest, where an id was missing
    keys.append(key())
    log_keys.append(log_key())
    assert len(set(keys)) == len(keys) and key() == keys[-1] and kept.newest == edit.id + 10
    assert len(set(log_keys)) == len(log_keys) and log_key() == log_keys[-1]
    insert(edit.id + 20, 13, scan="another_scan")  # an event of another scan: the episode's key stays
    assert key() != keys[-1] and log_key() == log_keys[-1]
    assert episode_log_key(db, run_id, "no such episode") == (0, 0)


def test_another_datasets_edits_leave_the_runs_edit_marks_as_they_are(recorded, tmp_path):
    """A database may hold runs of several datasets: another dataset's correction of the same
    scan, viewpoint and view, its probe on a decision of its own run and that probe's undo leave
    the run's `edit_marks` as they are (they read the run's dataset's chains and the edits made on
    the run's decisions; an edit on a decision is of that decision's dataset); the same correction
    on the run's dataset marks its episodes. `rows_key` changes for both (the whole log's count)."""
    db, dataset, run_id = recorded
    world = SyntheticWorld(tmp_path / "other").write()
    annotations = world.load("annotations/R2R_val_seen.json")
    annotations[0]["instructions"][0] = "Another dataset's words."
    world.save("annotations/R2R_val_seen.json", annotations)
    other = world.dataset()
    rollouts = run_rollouts(other, other.instructions("val_seen"), RandomPolicy(3))
    other_run = record_run(db, other, ModelInfo("random"), "val_seen", "greedy", rollouts, score_rollouts(other, "val_seen", rollouts)[0])
    assert _dataset_id(db, other_run) != _dataset_id(db, run_id)
    before, key = edit_marks(db, run_id, ChainLog()), rows_key(db, run_id)
    decision = episode_steps(db, other_run, "1_1")[0]
    record_edit(db, other, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")
    probe = record_edit(db, other, "synth01", decision["viewpoint"], decision["candidates"][0]["view"], "a lamp",
                        scope="probe", author="ann", decision_id=decision["id"])
    undo_edit(db, probe.id, author="ann")
    assert edit_marks(db, run_id, ChainLog()) == before and rows_key(db, run_id) != key
    record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")
    assert edit_marks(db, run_id, ChainLog()).corrected and not before.corrected


def test_edit_marks_name_the_episodes_edits_were_made_on_once_however_many_edits_each_decision_has(recorded):
    """`edit_marks`' ``edited`` and ``undone`` against the log read back event by event: a decision
    probed three times (one chain, each edit on the last), another episode's probe undone, and a
    correction made outside a decision (which marks no episode as edited)."""
    db, dataset, run_id = recorded
    first, other = episode_steps(db, run_id, "1_1")[0], episode_steps(db, run_id, "1_0")[0]
    head = None
    for text in ("a red door", "a blue door", "a green door"):
        head = record_edit(db, dataset, "synth01", first["viewpoint"], first["candidates"][0]["view"], text, scope="probe",
                           author="ann", parent_id=head and head.id, decision_id=first["id"])
    probe = record_edit(db, dataset, "synth01", other["viewpoint"], other["candidates"][0]["view"], "a lamp", scope="probe",
                        author="ann", decision_id=other["id"])
    undo_edit(db, probe.id, author="ann")
    record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="bob")
    with db.read() as session:
        logged = set(session.scalars(select(CaptionEditRow.decision_id)))
    made = {e.instr_id for e in run_episodes(db, run_id)
            if any(step["id"] in logged for step in episode_steps(db, run_id, e.instr_id))}
    marks = edit_marks(db, run_id, ChainLog(), view_offerings(db, run_id))
    assert made == {"1_0", "1_1"} and marks.edited == {"1_1"} and marks.undone == {"1_0"}
    assert marks == edit_marks(db, run_id)


@pytest.mark.parametrize("db_url", ["postgresql"], indirect=True)  # SQLite's one writer at a time commits ids in order
def test_a_kept_edit_count_sees_an_id_its_sequence_handed_out_before_a_higher_one_committed(recorded):
    """PostgreSQL: one transaction inserts an event (its id from the sequence) and waits; another
    logs an edit (a higher id) and commits; the kept count reads the log; the first commits. The
    kept key then changes and equals the whole log's count, as every key on the way did."""
    from sqlalchemy import insert

    db, dataset, run_id = recorded
    kept, dataset_id = EditCount(), _dataset_id(db, run_id)
    assert rows_key(db, run_id, kept) == rows_key(db, run_id)
    with db.engine.connect() as connection:
        pending = connection.begin()
        connection.execute(insert(CaptionEditRow).values(dataset_id=dataset_id, scan="synth01", viewpoint="a", view=13,
                                                         scope="correction", chain=CORRECTION_CHAIN, action="edit",
                                                         old_text="a view 13", new_text="a red door", author="bob"))
        later = record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")
        before = rows_key(db, run_id, kept)
        assert before == rows_key(db, run_id) and kept.newest == later.id
        pending.commit()
    assert rows_key(db, run_id, kept) == rows_key(db, run_id) != before
