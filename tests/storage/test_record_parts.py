"""records.jsonl written in parts by worker processes: the plan, the workers' errors, the fallback.

(That the parts join into exactly the one-process bytes is pinned in test_export_pinned.py.)
"""

from __future__ import annotations

import dataclasses
import gc
import signal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import ConfigError, LangNavError
from sqlalchemy import select

from core.eval import run_rollouts, score_rollouts
from core.policy import RandomPolicy
from core.prompting.template import PromptOptions
from storage import ModelInfo, episode_steps, open_database, record_edit, record_run
from storage.export import ExportError, export_set
from storage.record_parts import (
    FIRST_PART_LEAD, MAX_WORKERS, PARALLEL_MIN_ITEMS, PartJob, Selection, Survey, WorkerPool, _jobs, plan_parts, pool_size, survey,
    use_workers, write_part, write_records,
)
from storage.records import Part, RecordBuilder, paused_gc
from storage.schema import RunRow
from tests.conftest import SyntheticWorld
from tests.storage.sets import accepted_set


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 50), max_size=40), st.integers(1, 6))
def test_parts_cover_the_episodes_in_order_without_overlap(counts, workers):
    episodes = [(3 * k + 1, n) for k, n in enumerate(counts)]  # ids with gaps
    parts = plan_parts(Survey([1], episodes), workers)
    if parts:  # every episode id, surveyed or not, in exactly one part, the parts in id order
        assert all(sum(p.covers(e) for p in parts) == 1 for e in range(0, 3 * len(counts) + 5))
        assert parts[0].first is None and parts[-1].last is None
        assert all(a.last + 1 == b.first for a, b in zip(parts, parts[1:]))
    assert len(parts) <= workers and (parts or not episodes)
    sizes = [sum(n for e, n in episodes if p.covers(e)) for p in parts]
    share = sum(counts) / (workers + FIRST_PART_LEAD)  # balanced up to one episode, the first part a bit larger
    assert all(size < share * (1 + FIRST_PART_LEAD * (k == 0)) + max(counts) for k, size in enumerate(sizes))


def test_workers_start_for_shared_databases_and_work_for_large_sets(recorded, monkeypatch):
    db, _, _ = recorded
    selection = Selection("s", ("submitted",), ("accepted",))
    in_memory = open_database("sqlite://")
    try:
        monkeypatch.setattr("os.cpu_count", lambda: 8)
        assert pool_size(db, None) == MAX_WORKERS - 1 and pool_size(db, 3) == 2 and pool_size(db, 1) == 0
        assert pool_size(in_memory, None) == 0  # no other process can open it
        with pytest.raises(ConfigError, match="workers"):
            pool_size(db, 0)
        monkeypatch.setattr("os.cpu_count", lambda: 1)
        assert pool_size(db, None) == 0
    finally:
        in_memory.close()
    with db.read() as session:
        empty = survey(session, selection)  # no such set: nothing selected
    assert empty.items == 0 and use_workers(empty, None, 3) == 0 and use_workers(empty, 3, 2) == 2
    large = Survey([1], [(1, PARALLEL_MIN_ITEMS)], PARALLEL_MIN_ITEMS)
    assert use_workers(large, None, 3) == 3 and use_workers(dataclasses.replace(large, items=PARALLEL_MIN_ITEMS - 1), None, 3) == 0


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
    accepted_set(db, "s", ids)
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


def test_workers_started_but_not_needed_go_away_quietly(capfd):
    with WorkerPool(2) as pool:
        pool.submit([])
    stopped = (0, -signal.SIGKILL)  # exited on its empty job, or stopped while still importing; never an error
    assert all(process.returncode in stopped for process in pool.processes)
    with WorkerPool(1) as unused:
        pass  # the caller gave up before sending a job
    assert unused.processes[0].returncode in stopped
    assert capfd.readouterr().err == ""


@pytest.fixture
def mixed(accepted, tmp_path):
    """(db, dataset, other): set "s" of `accepted` plus set "mixed" with a fix on a decision of
    each of two datasets (``other``: a copy of the world with one caption changed, run later)."""
    db, dataset = accepted
    other_world = SyntheticWorld(tmp_path / "other").write()
    captions = other_world.load(other_world.captions_file)
    viewpoint = next(iter(captions))
    captions[viewpoint]["0"]["global_cap"] = "a changed caption"
    other_world.save(other_world.captions_file, captions)
    other = other_world.dataset()
    rollouts = run_rollouts(other, other.instructions("val_seen"), RandomPolicy(3))
    other_run = record_run(db, other, ModelInfo("random"), "val_seen", "greedy", rollouts, score_rollouts(other, "val_seen", rollouts)[0])
    with db.read() as session:
        first_run = min(session.scalars(select(RunRow.id)))
    ids = []
    for data, run_id in ((dataset, first_run), (other, other_run)):
        decision = episode_steps(db, run_id, "2_1")[0]  # at b, like 2_0: the other candidate (set "s" fixed the first)
        ids.append(record_edit(db, data, "synth01", decision["viewpoint"], decision["candidates"][-1]["view"], "mixed fix",
                               scope="correction", author="ann", decision_id=decision["id"]).id)
    accepted_set(db, "mixed", ids)
    return db, dataset, other


@pytest.mark.parametrize("workers", [1, 2])
def test_an_export_of_a_set_mixing_datasets_is_refused(mixed, tmp_path, workers):
    db, dataset, _ = mixed
    with pytest.raises(ExportError, match="mixes edits of 2 datasets"):
        export_set(db, "mixed", tmp_path / "out", data=dataset, workers=workers)
    assert not (tmp_path / "out" / "records.jsonl").exists()


def test_every_process_checks_the_datasets_of_its_own_records(mixed, tmp_path):
    """A survey samples the items, so it may miss a dataset: the caller and each worker refuse
    records of a dataset other than the one they were given."""
    db, dataset, _ = mixed
    selection = Selection("mixed", ("submitted",), ("accepted",))
    with db.read() as session:
        full = survey(session, selection)
        assert len(full.dataset_ids) == 2
        missed = Survey(full.dataset_ids[:1], full.episodes[:1])  # what a sample that missed the second edit finds
        builder = RecordBuilder(session, lambda row: dataset, db.instance_id)
        with WorkerPool(0) as pool, pytest.raises(ExportError, match="mixes edits of 2 datasets"):
            write_records(tmp_path / "records.jsonl", db, session, selection, missed, builder, pool)
    url = db.engine.url.render_as_string(hide_password=False)
    job = PartJob(url, selection, Part(None, None), full.dataset_ids[0], str(dataset.root), db.instance_id,
                  PromptOptions(), str(tmp_path / "part1"))
    with pytest.raises(ExportError, match="mixes edits of 2 datasets"):
        write_part(job)


def test_a_sampled_survey_may_miss_episodes_but_the_parts_still_cover_them(accepted, tmp_path):
    db, dataset = accepted
    selection = Selection("s", ("submitted",), ("accepted",))
    with db.read() as session:
        full = survey(session, selection)
        odd = survey(session, selection, sample=2, min_sampled=0)  # the items with even edit ids only
        assert len(full.episodes) == 2 and len(odd.episodes) == 1
        assert len(survey(session, selection, sample=2, min_sampled=3).episodes) == 2  # too small a sample: all items
        parts = plan_parts(odd, 2)
        assert all(sum(p.covers(e) for p in parts) == 1 for e, _ in full.episodes)
        builder = RecordBuilder(session, lambda row: dataset, db.instance_id)
        with WorkerPool(1) as pool:
            tally = write_records(tmp_path / "records.jsonl", db, session, selection, odd, builder, pool)
    assert tally.records == 2
    export_set(db, "s", tmp_path / "serial", data=dataset)
    assert (tmp_path / "records.jsonl").read_bytes() == (tmp_path / "serial" / "records.jsonl").read_bytes()


@pytest.mark.parametrize("enabled", [True, False])
def test_paused_gc_restores_the_collector_as_it_was_even_after_an_error(enabled):
    was = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    try:
        with pytest.raises(RuntimeError):
            with paused_gc():
                assert not gc.isenabled()
                raise RuntimeError("inside")
        assert gc.isenabled() is enabled

        @paused_gc()
        def inside() -> bool:
            return gc.isenabled()

        assert inside() is False and gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()
