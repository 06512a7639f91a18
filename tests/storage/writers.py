"""Writer processes for the concurrency tests (run in child processes; real SQLite files).

``python -m tests.storage.writers hold URL DATA N``: commit N correction edits (printing each id
as it commits), then open a write transaction with one more uncommitted edit row, print
``HOLDING`` and sleep until killed.
"""

from __future__ import annotations

import sys
import time

from core.world import Dataset
from storage import open_database, record_edit
from storage.schema import CaptionEditRow

VIEWPOINTS = ("a", "b", "c", "d")


def write_many(url: str, data: str, worker: int, count: int) -> list[int]:
    """Append ``count`` edits, cycling over the 36 views of this worker's viewpoint; each edit's
    parent is this worker's previous edit of that view. Returns the ids."""
    db = open_database(url)
    dataset = Dataset(data)
    heads: dict[int, int | None] = {}
    ids = []
    viewpoint = VIEWPOINTS[worker]
    for n in range(count):
        view = n % 36
        event = record_edit(db, dataset, "synth01", viewpoint, view, f"worker {worker} edit {n}", scope="correction",
                            author=f"worker-{worker}", parent_id=heads.get(view))
        heads[view] = event.id
        ids.append(event.id)
    db.close()
    return ids


def hold(url: str, data: str, count: int) -> None:
    db = open_database(url)
    dataset = Dataset(data)
    parent = None
    for n in range(count):
        parent = record_edit(db, dataset, "synth01", "e", 0, f"committed {n}", scope="correction", author="killed",
                             parent_id=parent).id
        print(parent, flush=True)

    def never_commit(session):
        session.add(CaptionEditRow(dataset_id=1, scan="synth01", viewpoint="e", view=1, scope="correction",
                                   chain="correction", action="edit", old_text="x", new_text="uncommitted",
                                   author="killed"))
        session.flush()
        print("HOLDING", flush=True)
        time.sleep(600)

    db.write(never_commit)


if __name__ == "__main__":
    if sys.argv[1] == "hold":
        hold(sys.argv[2], sys.argv[3], int(sys.argv[4]))
