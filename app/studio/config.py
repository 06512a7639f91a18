"""What a studio is built from: the dataset, the database, a policy factory, an image source.

Everything a running studio uses comes in through `StudioConfig`; `build_app(config)` creates the
policy (once) and the interface, so nothing lives at module level and tests can inject a tiny
real model, a temporary SQLite file and a small world.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from core.world.dataset import Dataset

if TYPE_CHECKING:  # annotations only: importing the config stays free of SQLAlchemy
    from core.policy.base import Policy
    from core.world.images import ImageSource
    from storage.database import Database


@dataclass
class StudioConfig:
    """Inputs of `build_app`.

    * ``policy_factory``: returns the policy the studio re-decides and re-rolls with; it must
      have ``act`` (the Policy protocol) and, for re-decisions and explanations, ``decide(prompt,
      panorama)`` (`core.policy.lm.LMPolicy` has both). Called once, when the app is built.
    * ``images``: an ``ImageSource`` (``view_image(scan, viewpoint, view)``) or None for caption cards.
    * ``author``: the name edits are logged under when no login names the user.
    * ``export_dir``: where export bundles are written before they are offered as downloads.
    * ``launch_run``: the run Browse opens on (None: the newest run of the dataset).
    """

    dataset: Dataset
    database: Database
    policy_factory: Callable[[], Policy]
    images: ImageSource | None = None
    author: str = "studio"
    export_dir: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="langnav-exports-")))
    title: str = "LangNav Studio"
    launch_run: int | None = None  # the run `langnav studio` evaluated or reused: Browse opens on it
