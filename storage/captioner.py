"""Captioner pairs of an export: each corrected view's picture with its caption before and after.

``captioner.jsonl`` holds one line per corrected view, in (scan, viewpoint, view) order::

    {"scan", "viewpoint", "view", "caption_before", "caption_after", "image"}

``caption_before`` is the dataset's caption (what the captioner produced), ``caption_after`` the
accepted correction, ``image`` the export-relative path of the view's picture
(``images/{scan}/{viewpoint}_{view}.png``, written beside it) or null when the image source has
none (real R2R without an images directory). This is what fine-tuning or evaluating a captioner
on the studio's corrections needs; ``captions/`` holds the same corrections as drop-in caption
files for the agent instead.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from PIL import Image

from core.world.captions import ViewKey
from core.world.dataset import Dataset
from core.world.images import ImageSource

CAPTIONER_FILE = "captioner.jsonl"
IMAGES_DIR = "images"


def captioner_pairs(dataset: Dataset, overrides: Mapping[ViewKey, str], images: ImageSource,
                    save: Callable[[str, Image.Image], None]) -> tuple[list[dict[str, Any]], list[str]]:
    """The pairs of every corrected view, handing each available picture to ``save(relative
    path, picture)``; returns (pairs, relative paths of the pictures saved)."""
    pairs, written = [], []
    for key in sorted(overrides):
        scan, viewpoint, view = key
        picture = images.view_image(scan, viewpoint, view)
        relative = None
        if picture is not None:
            relative = f"{IMAGES_DIR}/{scan}/{viewpoint}_{view}.png"
            save(relative, picture)
            written.append(relative)
        pairs.append({"scan": scan, "viewpoint": viewpoint, "view": view,
                      "caption_before": dataset.captions.caption(scan, viewpoint, view).global_cap,
                      "caption_after": overrides[key], "image": relative})
    return pairs, written
