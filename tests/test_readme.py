"""README's "Using the library from Python" snippet runs as written: on a small generated world
(in place of ``~/.langnav/world``) with the shipped model, evaluating a few instructions."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("torch")

README = Path(__file__).resolve().parent.parent / "README.md"
WORLD_PATH = '"~/.langnav/world"'


def library_snippet() -> str:
    """The first ```python block of the README's library section."""
    section = README.read_text(encoding="utf-8").split("## Using the library from Python", 1)[1]
    match = re.search(r"```python\n(.*?)```", section.split("\n## ", 1)[0], re.S)
    assert match, "README: no ```python block under 'Using the library from Python'"
    return match.group(1)


def test_the_library_snippet_runs(tmp_path, capsys):
    from core.procgen.world import WorldConfig, build_world

    world = build_world(tmp_path / "world", WorldConfig(seed=1, scans=3, train_paths=4, val_seen_paths=2, val_unseen_paths=2))
    code = library_snippet()
    assert WORLD_PATH in code and 10 <= len(code.splitlines()) <= 25
    exec(compile(code.replace(WORLD_PATH, repr(str(world))), str(README), "exec"), {"__name__": "readme"})
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 3 and re.search(r"-> .* (flipped|unchanged)$", printed[1]), printed
