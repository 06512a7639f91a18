"""Writing ``records.jsonl`` from several processes, byte-identical to one process.

An export's records come in a fixed order: decision records by episode id (then step and edit
type), then the records of edits made without a decision. `plan_parts` cuts the episode ids
into contiguous ranges (`Part`) of about equal item counts, one per worker. The calling process
writes the first range straight into the target file; each other range is written by a worker
process (``python -m storage.record_parts``: a fresh interpreter that opens its own connection,
never an inherited one, and needs no ``__main__`` guard in the caller's script) into a part
file next to the target; the parts are then appended in order and the records
without a decision written last. Every record depends only on its own episode's rows, so the
file is the one a single process writes (``tests/storage/test_export_pinned.py`` checks it).

Workers trust the dataset directory the caller has verified against the stored fingerprint
(they do not hash it again). Each process reads in its own transaction: an export taken while
others curate the same set reflects each part's moment of reading (the parts start within a
second of each other).
"""

from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable, Iterator

from sqlalchemy import case, func, select
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from core.errors import ConfigError, LangNavError
from core.prompting.template import PromptOptions
from core.world.dataset import Dataset
from storage.database import Database, make_engine
from storage.records import (
    UNDECIDED, WRITE_BUFFER, Part, RecordBuilder, SetCorrections, item_selection, load_corrections, load_groups, one_dataset,
    paused_gc, write_lines,
)
from storage.schema import CaptionEditRow, CorrectionItemRow, StepDecisionRow

#: below this many items an automatic export stays in one process (starting a worker costs ~1 s)
PARALLEL_MIN_ITEMS = 20_000
#: the most worker processes an automatic export starts (one per CPU up to this)
MAX_WORKERS = 4
#: how much larger the calling process's part is than a worker's (measured: with it 10 % larger the worker, which
#: starts ~0.3 s later and opens its own connection and dataset, finished 0.2–1.1 s after the caller)
FIRST_PART_LEAD = 0.2
COUNTED = ("edit_type", "status", "review", "split")
#: the survey reads the items whose edit id is a multiple of this (its counts only balance the parts)
SURVEY_SAMPLE = 16
#: a sample smaller than this is not trusted for balancing: the survey then reads every item (a small set: milliseconds)
SURVEY_MIN_SAMPLED = 1000
#: what precedes a worker's answer on its stdout (whatever a library printed before is skipped)
ANSWER_MARK = b"\0langnav-record-part-answer\0"


@dataclass(frozen=True)
class Selection:
    """Which items of which set an export writes: those passing the status and review filters,
    less the items of the edits ``skip`` (the export's undone ones)."""

    set_name: str
    statuses: tuple[str, ...]
    reviews: tuple[str, ...]
    skip: tuple[int, ...] = ()

    def query(self, columns: list[Any]) -> Any:
        return item_selection(columns, self.set_name, list(self.statuses), list(self.reviews), self.skip)

    def corrections(self, session: Session) -> SetCorrections:
        """The selected caption fixes in effect, newest edit per view (`storage.records.load_corrections`)."""
        return load_corrections(session, self.set_name, list(self.statuses), list(self.reviews), self.skip)

    def groups(self, session: Session, parts: tuple[Part, ...] | None = None) -> list[Any]:
        """The selected items grouped into records (`storage.records.load_groups`)."""
        return load_groups(session, self.set_name, list(self.statuses), list(self.reviews), parts, self.skip)


@dataclass
class Tally:
    """What the manifest needs from the records written: how many, counts by type/status/review/
    split, template and captioner revisions and models."""

    records: int = 0
    counts: dict[str, Counter] = field(default_factory=lambda: {key: Counter() for key in COUNTED})
    revisions: dict[str, set] = field(default_factory=lambda: {"template": set(), "captioner": set()})
    models: dict[tuple, dict[str, Any]] = field(default_factory=dict)
    dataset_ids: set[int] = field(default_factory=set)

    def counted(self, records: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """``records`` passed through, each one tallied."""
        for record in records:
            self.records += 1
            for key in COUNTED:
                self.counts[key][str(record[key])] += 1
            self.revisions["template"].add(record["template_revision"])
            self.revisions["captioner"].add(record["captioner_revision"])
            if record["model"]:
                self.models.setdefault(tuple(record["model"].items()), record["model"])
            yield record

    def merge(self, later: "Tally") -> None:
        """Add the tally of records written after this one's."""
        self.records += later.records
        for key in COUNTED:
            self.counts[key].update(later.counts[key])
        for key in self.revisions:
            self.revisions[key] |= later.revisions[key]
        for key, model in later.models.items():
            self.models.setdefault(key, model)
        self.dataset_ids |= later.dataset_ids


@dataclass(frozen=True)
class Survey:
    """A look at the selected items: the datasets of the edits it met and, in id order, the
    episodes of their decisions with (estimated) item counts, which only balance the parts."""

    dataset_ids: list[int]
    episodes: list[tuple[int, int]]
    #: how many items are selected (estimated from the sample: sampled items × the sample step)
    items: int = 0


def survey(session: Session, selection: Selection, sample: int = SURVEY_SAMPLE, min_sampled: int = SURVEY_MIN_SAMPLED) -> Survey:
    """The `Survey` of ``selection`` from the items whose edit id is a multiple of ``sample`` (one
    grouped query over that share of the set: 0.05 s instead of 0.6 s for 100,000 items), or from
    every item where that finds fewer than ``min_sampled``. A sample may miss episodes and
    datasets: `plan_parts` covers every episode id whatever the sample, and every process checks
    the datasets of the records it writes (`one_dataset`)."""
    rows = _survey_rows(session, selection, sample) if sample > 1 else []
    if sum(n for *_, n in rows) < min_sampled:
        rows, sample = _survey_rows(session, selection, 1), 1
    per_episode: Counter = Counter()
    for _, episode_id, n in rows:
        if episode_id is not None:
            per_episode[episode_id] += n
    return Survey(sorted({r[0] for r in rows}), sorted(per_episode.items()), sample * sum(n for *_, n in rows))


def _survey_rows(session: Session, selection: Selection, sample: int) -> list[Any]:
    """(dataset id, episode id or None, item count) of the items whose edit id ``% sample == 0``."""
    edits, steps, items = CaptionEditRow.__table__.c, StepDecisionRow.__table__.c, CorrectionItemRow.__table__.c
    query = selection.query([edits.dataset_id, steps.episode_id, func.count()]).group_by(edits.dataset_id, steps.episode_id)
    if sample > 1:
        query = query.where(items.edit_id % sample == 0)
    return session.execute(query).all()


def record_total(session: Session, selection: Selection) -> int:
    """How many records ``selection`` makes (`storage.records.load_groups`: one per decision and
    edit scope, one per edit on no decision), counted by the database in one query over the
    selected items, without reading them."""
    edits = CaptionEditRow.__table__.c
    own_record = case((edits.decision_id.is_(None), edits.id), else_=None)
    keys = selection.query([edits.decision_id, edits.scope, own_record]).distinct().subquery()
    return session.scalar(select(func.count()).select_from(keys))


def plan_parts(found: Survey, workers: int, lead: float = FIRST_PART_LEAD) -> list[Part]:
    """Up to ``workers`` contiguous episode ranges that tile every episode id (the first unbounded
    below, the last above, so episodes the survey missed are covered too), cut where the surveyed
    item counts are about equal except the first part's, ``1 + lead`` times as large (the calling
    process writes it and starts on it while the workers are still starting up); an empty list
    for a survey without decisions."""
    total = sum(n for _, n in found.episodes)
    parts: list[Part] = []
    first, running = None, 0
    for k, (episode_id, n) in enumerate(found.episodes):
        running += n
        if running * (workers + lead) >= total * (len(parts) + 1 + lead) or k == len(found.episodes) - 1:
            parts.append(Part(first, episode_id))
            first = episode_id + 1
    if parts:
        parts[-1] = Part(parts[-1].first, None)
    return parts


def pool_size(db: Database, workers: int | None) -> int:
    """How many worker processes an export starts before its survey (they import while it runs):
    ``workers - 1`` as given, or automatically one per CPU after the first (at most
    `MAX_WORKERS` processes in all) for a database other processes can open, else none. Whether
    an automatic export then uses them is `use_workers`' call, once the survey has counted."""
    if workers is not None:
        if workers < 1:
            raise ConfigError("workers", workers, "a positive number of processes")
        return workers - 1
    cpus = min(os.cpu_count() or 1, MAX_WORKERS)
    return cpus - 1 if cpus > 1 and _shared(db) else 0


def use_workers(found: Survey, workers: int | None, started: int) -> int:
    """How many of the ``started`` workers write a part: all of them when ``workers`` was given,
    automatically all for at least `PARALLEL_MIN_ITEMS` selected items and none below (a worker
    costs ~1 s of CPU to start; a small export is faster alone)."""
    if workers is not None or found.items >= PARALLEL_MIN_ITEMS:
        return started
    return 0


def _shared(db: Database) -> bool:
    """Whether another process can open the same database (not an in-memory SQLite one)."""
    if db.dialect != "sqlite":
        return True
    database = make_url(db.engine.url).database
    return bool(database) and database != ":memory:" and not database.startswith("file::memory:")


@dataclass(frozen=True)
class PartJob:
    """Everything a worker process needs to write one part (picklable)."""

    url: str
    selection: Selection
    part: Part
    dataset_id: int
    dataset_root: str
    source: str
    options: PromptOptions
    path: str
    corrections: SetCorrections = SetCorrections()


@paused_gc()
def write_part(job: PartJob) -> Tally:
    """Write the records of ``job.part`` to ``job.path`` (in a worker); return their tally."""
    engine = make_engine(job.url)
    try:
        with Database(engine).read() as session:
            groups = job.selection.groups(session, (job.part,))
            tally = Tally(dataset_ids={job.dataset_id}.union(*(g.dataset_ids for g in groups)))
            one_dataset(job.selection.set_name, tally.dataset_ids)
            builder = RecordBuilder(session, lambda row: Dataset(job.dataset_root), job.source, job.options, job.corrections)
            with open(job.path, "wb", buffering=WRITE_BUFFER) as handle:
                write_lines(handle, tally.counted(builder.records(job.selection.set_name, groups)))
    finally:
        engine.dispose()
    return tally


def worker_main() -> int:
    """``python -m storage.record_parts``: read a pickled `PartJob` from stdin (None: nothing to
    do), write the part and answer on stdout, after `ANSWER_MARK`, with a pickled ``("ok", Tally)``
    or ``("error", exception)`` (anything else printed goes to stderr)."""
    data = sys.stdin.buffer.read()
    job = pickle.loads(data) if data else None
    if job is None:  # started early, then not needed (or the caller gave up before sending a job)
        return 0
    answer_to, sys.stdout = sys.stdout, sys.stderr
    try:
        answer: tuple[str, Any] = ("ok", write_part(job))
    except Exception as exc:  # handed to the caller, which raises it
        answer = ("error", _portable(exc))
    answer_to.buffer.write(ANSWER_MARK + pickle.dumps(answer))
    answer_to.flush()
    return 0


def _portable(exc: Exception) -> Exception:
    """``exc`` if it survives pickling, else an equivalent the caller can raise."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        kind = LangNavError if isinstance(exc, LangNavError) else RuntimeError
        return kind(str(exc) if kind is LangNavError else "".join(traceback.format_exception(exc)))


def write_records(path: Path, db: Database, session: Session, selection: Selection, found: Survey,
                  builder: RecordBuilder, pool: "WorkerPool", progress: Callable[[int], None] | None = None,
                  workers: int | None = None) -> Tally:
    """Write the records of ``selection`` (of one dataset: ``found``, its survey) to ``path`` in order,
    with this process and ``workers`` processes of ``pool`` (None: all of them), and return their
    tally; ``progress(n)`` is called as records reach the file."""
    used = pool.size if workers is None else workers
    parts = plan_parts(found, used + 1) if found.dataset_ids else []
    pool.submit(_jobs(path, db, selection, builder, found, parts[1:]))
    tally = Tally()
    reported = _reporter(tally, progress)
    with open(path, "wb", buffering=WRITE_BUFFER) as handle:
        groups = selection.groups(session, (parts[0], UNDECIDED) if parts else None)
        tally.dataset_ids = set(found.dataset_ids).union(*(g.dataset_ids for g in groups))
        one_dataset(selection.set_name, tally.dataset_ids)
        decided = [g for g in groups if g.decision_id is not None]
        write_lines(handle, reported(builder.records(selection.set_name, decided)))
        for part_path, later in pool.results():
            _append(handle, part_path)
            tally.merge(later)
            if progress:
                progress(tally.records)
        undecided = [g for g in groups if g.decision_id is None]
        write_lines(handle, reported(builder.records(selection.set_name, undecided)))
    return tally


def _jobs(path: Path, db: Database, selection: Selection, builder: RecordBuilder, found: Survey,
          parts: list[Part]) -> list[PartJob]:
    if not parts:
        return []
    dataset = builder.dataset(found.dataset_ids[0])[1]  # verified against the stored fingerprint here, once
    url = db.engine.url.render_as_string(hide_password=False)
    return [PartJob(url, selection, part, found.dataset_ids[0], str(dataset.root), builder.source, builder.options,
                    str(path.with_name(f"{path.name}.part{k}")), builder.corrections) for k, part in enumerate(parts, start=1)]


def _reporter(tally: Tally, progress: Callable[[int], None] | None) -> Callable[[Iterable[dict]], Iterator[dict]]:
    def reported(records: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        for record in tally.counted(records):
            if progress:
                progress(tally.records)
            yield record
    return reported


class WorkerPool:
    """``size`` worker processes (``python -m storage.record_parts``), started on entry so they
    import while the caller surveys the set; `submit` hands each a job on stdin (or None: exit),
    `results` gives each job's part file with its tally, in order. On exit the workers are gone
    and the part files removed."""

    def __init__(self, size: int):
        self.size = size
        self.processes: list[subprocess.Popen] = []
        self.jobs: list[PartJob] = []

    def __enter__(self) -> "WorkerPool":
        source_root = str(Path(__file__).resolve().parents[1])  # the workers import this same source tree
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [source_root, os.environ.get("PYTHONPATH")]))}
        for _ in range(self.size):
            self.processes.append(subprocess.Popen([sys.executable, "-m", "storage.record_parts"], stdin=subprocess.PIPE,
                                                   stdout=subprocess.PIPE, env=env))
        return self

    def submit(self, jobs: list[PartJob]) -> None:
        """Send ``jobs`` to the first workers (at most one each) and None to the rest."""
        if len(jobs) > self.size:
            raise ValueError(f"{len(jobs)} jobs for {self.size} workers")
        self.jobs = jobs
        for k, process in enumerate(self.processes):
            process.stdin.write(pickle.dumps(jobs[k] if k < len(jobs) else None))
            process.stdin.close()

    def results(self) -> Iterator[tuple[str, Tally]]:
        for job, process in zip(self.jobs, self.processes):
            answer = process.stdout.read()
            process.wait()
            try:
                status, value = pickle.loads(answer[answer.index(ANSWER_MARK) + len(ANSWER_MARK):])
            except Exception:
                raise LangNavError(f"the export worker for episodes {job.part.first}-{job.part.last} failed "
                                   f"(exit status {process.returncode}; its error is on stderr above)") from None
            if status != "ok":
                raise value
            yield job.path, value

    def __exit__(self, *exc: Any) -> None:
        for process in self.processes:
            if not process.stdin.closed:
                process.stdin.close()
            if process.poll() is None:  # an idle worker (no job: still importing, or it failed): nothing to wait for
                process.kill()
            process.wait()
            process.stdout.close()
        for job in self.jobs:
            Path(job.path).unlink(missing_ok=True)


def _append(handle: BinaryIO, part_path: str) -> None:
    """Append the file at ``part_path`` to ``handle`` (in the kernel where it can)."""
    handle.flush()
    start = handle.tell()
    with open(part_path, "rb") as source:
        size, offset = os.fstat(source.fileno()).st_size, 0
        try:
            while offset < size:
                sent = os.sendfile(handle.fileno(), source.fileno(), offset, size - offset)
                if sent == 0:
                    raise OSError("sendfile wrote nothing")
                offset += sent
            handle.seek(start + size)
        except OSError:  # e.g. a file system without sendfile: copy through user space
            handle.seek(start)
            handle.truncate()
            source.seek(0)
            shutil.copyfileobj(source, handle, WRITE_BUFFER)


if __name__ == "__main__":  # run as a worker: use the importable module, so the tally pickles by its real name
    from storage.record_parts import worker_main as _worker_main

    sys.exit(_worker_main())
