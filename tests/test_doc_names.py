"""The docs name only code that exists: every backticked dotted name of this repository's packages
(`core.policy.weights_identity.weights_digest`, `storage.browse.edit_marks`, ...) in README.md and
docs/**/*.md resolves to a module or an attribute of one, and every relative Markdown link
between them points at a file that is there. A rename that leaves a doc behind fails here."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DOCS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
#: a backticked dotted name in one of this repository's packages, call arguments left out
NAME = re.compile(r"`((?:core|storage|app)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")
LINK = re.compile(r"\]\(([^)\s]+)\)")


def named(docs: list[Path]) -> list[tuple[str, str]]:
    """(``file:line``, dotted name) of every package name the docs put in backticks."""
    return [(f"{doc.relative_to(REPO)}:{number}", match.group(1))
            for doc in docs for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1)
            for match in NAME.finditer(line)]


def resolves(name: str) -> bool:
    """Whether ``name`` is a module, or a chain of attributes (a dataclass field counts) under one."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attribute in parts[cut:]:
            if hasattr(target, attribute):
                target = getattr(target, attribute)
            elif attribute in getattr(target, "__dataclass_fields__", {}):
                return True  # a field without a class-level default
            else:
                return False
        return True
    return False


def test_the_docs_name_something():
    assert len(named(DOCS)) >= 10  # the pattern still finds the names


@pytest.mark.parametrize("where,name", named(DOCS))
def test_every_dotted_name_in_the_docs_exists(where, name):
    assert resolves(name), f"{where}: `{name}` is no module, function or attribute of this repository"


def test_every_relative_link_between_the_docs_resolves():
    broken = [f"{doc.relative_to(REPO)}: {target}" for doc in DOCS
              for target in LINK.findall(doc.read_text(encoding="utf-8"))
              if not re.match(r"[a-z]+:", target) and not target.startswith("#")
              and not (doc.parent / target.split("#", 1)[0]).exists()]
    assert not broken, broken
