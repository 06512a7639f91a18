"""`app.studio.launch.keep_loaded_out_of_collections`: what is alive when the studio is loaded is
kept out of the full collections that come while it serves (`gc.freeze`), garbage is not."""

from __future__ import annotations

import gc
import weakref

from app.studio.launch import keep_loaded_out_of_collections


class Loaded:
    """Stands for a long-lived object of a loaded studio (a caption, a graph node)."""


def test_what_is_alive_at_launch_is_frozen_and_garbage_is_collected_first() -> None:
    alive = [Loaded() for _ in range(3)]
    cycle = [Loaded()]
    cycle.append(cycle)  # garbage only a collection frees
    gone = weakref.ref(cycle[0])
    del cycle
    try:
        frozen = keep_loaded_out_of_collections()
        # Frozen objects are still freed by reference counting, and in a suite other threads
        # (servers of earlier tests) free some between the freeze and this line: the count
        # can only have fallen since.
        assert len(alive) <= gc.get_freeze_count() <= frozen
        tracked = {id(o) for o in gc.get_objects()}
        assert not tracked & {id(o) for o in alive}  # a full collection walks none of them
        assert gone() is None  # collected before the freeze, not kept for ever
        made_after = [Loaded()]
        assert id(made_after) in {id(o) for o in gc.get_objects()}  # new objects are collected as before
    finally:
        gc.unfreeze()
