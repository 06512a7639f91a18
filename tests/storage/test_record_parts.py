"""records.jsonl written in parts by worker processes: the plan, the workers' errors, the fallback.

(That the parts join into exactly the one-process bytes is pinned in test_export_pinned.py.)
"""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import ConfigError, LangNavError
from storage import add_items, create_set, episode_steps, open_database, record_edit, review_item, submit_set
from storage.export import export_set
from storage.record_parts import FIRST_PART_LEAD, Selection, Survey, WorkerPool, _jobs, plan_parts, survey, worker_count
from storage.records import RecordBuilder


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 50), max_size=40), st.integers(1, 6))
def test_parts_cover_the_episodes_in_order_without_overlap(counts, workers):
    episodes = [(3 * k + 1, n) for k, n in enumerate(counts)]  # ids with gaps
    parts = plan_parts(Survey([1], episodes), workers)
    covered = [e for e, _ in episodes if any(p.first <= e <= p.last for p in parts)]
    assert covered == [e for e, _ in episodes]
    assert all(a.last < b.first for a, b in zip(parts, parts[1:]))
    assert len(parts) <= workers and (parts or not episodes)
    sizes = [sum(n for e, n in episodes if p.first <= e <= p.last) for p in parts]
    share = sum(counts) / (workers + FIRST_PART_LEAD)  # balanced up to one episode, the first part a bit larger
    assert all(size < share * (1 + FIRST_PART_LEAD * (k == 0)) + max(counts) for k, size in enumerate(sizes))


def test_worker_count_is_one_for_small_sets_and_in_memory_databases(recorded):
    db, _, _ = recorded
    selection = Selection("s", ("submitted",), ("accepted",))
    in_memory = open_database("sqlite://")
    try:
        with db.read() as session:
            assert worker_count(db, session, selection, None) == 1  # 0 items
            assert worker_count(db, session, selection, 3) == 3
            with pytest.raises(ConfigError, match="workers"):
                worker_count(db, session, selection, 0)
        with in_memory.read() as session:
            assert worker_count(in_memory, session, selection, None) == 1
    finally:
        in_memory.close()


@pytest.fixture
def accepted(recorded):
    """(db, dataset): a set "s" with accepted fixes on two episodes' decisions."""
    db, dataset, run_id = recorded
    ids = []
    for instr_id in ("1_1", "2_0"):
        decision = episode_steps(db, run_id, instr_id)[0]
        candidate = decision["candidates"][0]
        ids.append(record_edit(db, dataset, "synth01", decision["viewpoint"], candidate["view"], f"fixed {instr_id}",
                               scope="correction", author="ann", decision_id=decision["id"]).id)
    create_set(db, "s", "ann")
    add_items(db, "s", ids)
    submit_set(db, "s")
    for edit_id in ids:
        review_item(db, "s", edit_id, "accepted", "rev")
    return db, dataset


def test_parallel_export_of_a_small_set_equals_the_serial_one(accepted, tmp_path):
    db, dataset = accepted
    with db.read() as session:
        assert len(plan_parts(survey(session, Selection("s", ("submitted",), ("accepted",))), 3)) == 2  # one worker
    serial = export_set(db, "s", tmp_path / "one", data=dataset)
    parallel = export_set(db, "s", tmp_path / "two", data=dataset, workers=3)
    assert serial["counts"]["records"] == 2
    assert (tmp_path / "one" / "records.jsonl").read_bytes() == (tmp_path / "two" / "records.jsonl").read_bytes()
    assert parallel["files"]["records.jsonl"] == serial["files"]["records.jsonl"]


def test_a_failing_worker_raises_its_error_in_the_caller_and_leaves_no_part_files(accepted, tmp_path):
    db, dataset = accepted
    selection = Selection("s", ("submitted",), ("accepted",))
    empty = tmp_path / "not-the-dataset"
    empty.mkdir()
    with db.read() as session:
        found = survey(session, selection)
        parts = plan_parts(found, 2, lead=0)
        assert len(parts) == 2
        builder = RecordBuilder(session, lambda row: dataset, db.instance_id)
        jobs = _jobs(tmp_path / "records.jsonl", db, selection, builder, found, parts[1:])
        with pytest.raises(LangNavError, match="not-the-dataset"):
            with WorkerPool(1) as pool:
                pool.submit([dataclasses.replace(job, dataset_root=str(empty)) for job in jobs])
                list(pool.results())
    assert not list(tmp_path.glob("records.jsonl.part*"))


def test_workers_started_but_not_needed_exit_quietly(capfd):
    with WorkerPool(2) as pool:
        pool.submit([])
    assert all(process.returncode == 0 for process in pool.processes)
    with WorkerPool(1):
        pass  # the caller gave up before sending a job
    assert capfd.readouterr().err == ""
