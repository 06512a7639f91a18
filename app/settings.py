"""User-facing settings, declared once (name, environment variable, default, help) and reused by
the CLI's help text, the studio and the README."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Setting:
    name: str
    env: str
    default: str
    help: str

    def value(self) -> str:
        return os.environ.get(self.env) or self.default


HOME = Setting("home", "LANGNAV_HOME", "~/.langnav", "where the database, the built default world and caches live")
DATA = Setting("data", "LANGNAV_DATA", "", "dataset directory in the R2R layout (default: the embedded world under LANGNAV_HOME)")
SETTINGS = (HOME, DATA)


def home_dir() -> Path:
    """``$LANGNAV_HOME`` (default ``~/.langnav``), created on first use."""
    path = Path(HOME.value()).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    return path


def embedded_world_dir() -> Path:
    """Where the embedded default world is built (``$LANGNAV_HOME/world``)."""
    return home_dir() / "world"
