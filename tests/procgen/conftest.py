"""A small generated world shared by the procgen tests (three houses, one held out as val_unseen).

Seed 1 gives houses with 2, 3 and 1 floors, so stairs up and down, multi-floor instructions and
a single-floor unseen house all occur; the error rate is raised so every kind of corruption
appears in a few hundred views.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from core.procgen.world import WorldConfig, build_world
from core.world import Dataset

SMALL = WorldConfig(seed=1, scans=3, caption_error_rate=0.3, train_paths=12, val_seen_paths=3, val_unseen_paths=8)


@pytest.fixture(scope="session")
def small_world(tmp_path_factory) -> Path:
    """The built small world (read-only for tests)."""
    return build_world(tmp_path_factory.mktemp("world") / "small", SMALL)


@pytest.fixture(scope="session")
def small_dataset(small_world: Path) -> Dataset:
    return Dataset(small_world)
