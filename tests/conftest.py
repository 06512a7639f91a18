"""Shared fixtures.

* ``r2r_dir`` / ``r2r_dataset``: the real R2R data (``$LANGNAV_R2R_DIR``, default
  ``<repo>/../shared/data/r2r``); tests that use them skip with a clear message where it is absent.
  Never copy any of that data (or excerpts) into the repository.
* ``synthetic_world``: a tiny dataset in the R2R layout written into ``tmp_path`` (hand-set
  poses, captions for all 36 views, annotation files), for unit and bad-input tests. Tests may
  break its files with ``world.load`` / ``world.save`` and then open ``world.dataset()``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

# What .ci/run exports, for the README's plain `pytest` too, set here before any test module imports
# huggingface_hub, transformers or gradio (each reads these once, at its import; `langnav`'s `main`
# sets them only when first called): the Hub offline, no telemetry, no analytics.
for _key, _value in (("HF_HUB_OFFLINE", "1"), ("HF_HUB_DISABLE_TELEMETRY", "1"), ("GRADIO_ANALYTICS_ENABLED", "False")):
    os.environ.setdefault(_key, _value)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

from core.world import Dataset  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent

# Hypothesis' default 200 ms deadline per example failed a property test whenever one example met
# a pause of the process (a full collection of the suite's large heap, a starved CPU): "Unreliable
# test timings" (FlakyFailure). No property here is about speed; the tests' own `settings` keep
# their other choices and inherit this. In CI (`CI`, which CI services set, or `LANGNAV_CI`, which
# .ci/run exports, set and not "false"/"0"/"no") the examples are derandomized, with no example
# database and each failure's reproduction blob printed, so that a CI failure fails again on the
# next run and on any machine; a local run keeps exploring new examples. Both build on Hypothesis'
# "default" profile, not on the one it loaded itself (its "ci" whenever a CI variable exists at all,
# CI=false too).
_HYPOTHESIS_DEFAULT = settings.get_profile("default")
settings.register_profile("langnav", _HYPOTHESIS_DEFAULT, deadline=None)
settings.register_profile("langnav-ci", _HYPOTHESIS_DEFAULT, deadline=None, derandomize=True, database=None,
                          print_blob=True)
IN_CI = any(os.environ.get(key, "").strip().lower() not in ("", "0", "false", "no") for key in ("CI", "LANGNAV_CI"))
settings.load_profile("langnav-ci" if IN_CI else "langnav")
R2R_ENV = "LANGNAV_R2R_DIR"


def r2r_path() -> Path:
    """Where the real R2R data is expected (it may be absent)."""
    return Path(os.environ.get(R2R_ENV) or REPO_ROOT.parent / "shared" / "data" / "r2r").expanduser()


@pytest.fixture(scope="session")
def r2r_dir() -> Path:
    """The real R2R dataset directory; skips the test when it is not there."""
    path = r2r_path()
    if not (path / "connectivity").is_dir() or not (path / "annotations").is_dir():
        pytest.skip(f"real R2R data not found at {path} (set {R2R_ENV} to a directory in the R2R layout)")
    return path


@pytest.fixture(scope="session")
def r2r_dataset(r2r_dir: Path) -> Dataset:
    """One `Dataset` on the real data, shared by the session (its caches fill as tests read)."""
    return Dataset(r2r_dir)


# --------------------------------------------------------------------------- synthetic world


class SyntheticWorld:
    """A six-viewpoint scan ``synth01`` in the R2R layout, written under ``root``.

    Positions (metres, z up) and edges are chosen so every candidate geometry case appears::

        f (0.3, 4, 0)       d (2.5, 4.5, 2)   <- up a "staircase" from c (elevation 38.7°)
        b (0, 2, 0) ------- c (2.5, 2, 0)
        a (0, 0, 0)  (a-c is an edge too)
        e (0, -3, 0)        x: excluded viewpoint (no edges)

    From ``a``: b and f share view 12 (straight ahead on the horizon), c is view 14, e view 18;
    views 14 and 18 of ``a`` carry the same caption (identical-caption ambiguity). Captions read
    ``"{viewpoint} view {n}"`` except where `CAPTION_OVERRIDES` says otherwise.
    """

    SCAN = "synth01"
    POSITIONS: dict[str, tuple[float, float, float]] = {
        "a": (0.0, 0.0, 0.0), "b": (0.0, 2.0, 0.0), "c": (2.5, 2.0, 0.0),
        "d": (2.5, 4.5, 2.0), "e": (0.0, -3.0, 0.0), "f": (0.3, 4.0, 0.0), "x": (9.0, 9.0, 0.0),
    }
    EXCLUDED = ("x",)
    EDGES = (("a", "b"), ("b", "c"), ("a", "c"), ("c", "d"), ("a", "e"), ("a", "f"))
    CAPTION_OVERRIDES = {("a", 14): "a hallway with a door", ("a", 18): "a hallway with a door"}
    #: objects of view 12 of ``a``: one kept, one small *and* unconfident (dropped), one duplicate
    OBJECTS_A12 = [
        {"obj_class": "table", "coordinates": "10 10 110 60", "confidence": "0.91", "caption": "a wooden table"},
        {"obj_class": "cup", "coordinates": "5 5 10 10", "confidence": "0.20", "caption": "a small cup"},
        {"obj_class": "table", "coordinates": "10 10 110 60", "confidence": "0.91", "caption": "a wooden table"},
        {"obj_class": "lamp", "coordinates": "0 0 5 5", "confidence": "0.80", "caption": "a bright lamp"},
    ]
    EPISODES = {
        "val_seen": [
            {"path_id": 1, "scan": SCAN, "path": ["e", "a", "c", "d"], "heading": math.pi, "distance": 11.0,
             "instructions": ["Walk north and climb the stairs. ", "Go up.", "Climb past the hallway."]},
            {"path_id": 2, "scan": SCAN, "path": ["b", "c"], "heading": math.pi / 2, "distance": 2.5,
             "instructions": ["Turn right and stop.", "Step right.", "Go east."]},
        ],
        "train": [
            {"path_id": 3, "scan": SCAN, "path": ["a", "f"], "heading": 0.0, "distance": 4.0,
             "instructions": ["Go straight.", "Walk ahead.", "Forward."]},
        ],
    }

    def __init__(self, root: Path):
        self.root = Path(root)

    # -- files -------------------------------------------------------------------------------
    def write(self) -> "SyntheticWorld":
        for folder in ("connectivity", "annotations", "captions"):
            (self.root / folder).mkdir(parents=True, exist_ok=True)
        (self.root / "connectivity" / "scans.txt").write_text(self.SCAN + "\n", encoding="utf-8")
        self.save(self.connectivity_file, self.connectivity())
        self.save(self.captions_file, self.captions())
        for split, episodes in self.EPISODES.items():
            self.save(f"annotations/R2R_{split}.json", episodes)
        return self

    @property
    def connectivity_file(self) -> str:
        return f"connectivity/{self.SCAN}_connectivity.json"

    @property
    def captions_file(self) -> str:
        return f"captions/{self.SCAN}.json"

    def load(self, relative: str) -> Any:
        return json.loads((self.root / relative).read_text(encoding="utf-8"))

    def save(self, relative: str, data: Any) -> None:
        (self.root / relative).write_text(json.dumps(data), encoding="utf-8")

    def dataset(self) -> Dataset:
        return Dataset(self.root)

    # -- content -----------------------------------------------------------------------------
    def connectivity(self) -> list[dict[str, Any]]:
        ids = list(self.POSITIONS)
        edges = {frozenset(e) for e in self.EDGES}
        entries = []
        for vp in ids:
            x, y, z = self.POSITIONS[vp]
            entries.append({
                "image_id": vp,
                "pose": [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0],
                "included": vp not in self.EXCLUDED,
                "unobstructed": [frozenset((vp, other)) in edges for other in ids],
                "visible": [other != vp for other in ids],
                "height": 1.5,
            })
        return entries

    def caption_text(self, viewpoint: str, view: int) -> str:
        return self.CAPTION_OVERRIDES.get((viewpoint, view), f"{viewpoint} view {view}")

    def captions(self) -> dict[str, dict[str, Any]]:
        result = {}
        for vp in self.POSITIONS:
            if vp in self.EXCLUDED:
                continue
            result[vp] = {
                str(v): {"global_cap": self.caption_text(vp, v),
                         "dense_cap": self.OBJECTS_A12 if (vp, v) == ("a", 12) else []}
                for v in range(36)
            }
        return result


@pytest.fixture
def synthetic_world(tmp_path: Path) -> SyntheticWorld:
    """A freshly written `SyntheticWorld` under ``tmp_path/r2r`` (safe to break per test)."""
    return SyntheticWorld(tmp_path / "r2r").write()
