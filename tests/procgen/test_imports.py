"""The world generator, renderer and image sources import without torch (the studio and the
CLI build and show the world before any model is loaded)."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import REPO_ROOT


def test_procgen_and_images_import_without_torch():
    code = ("import sys; import core.procgen, core.procgen.render, core.procgen.census, core.world.images, "
            "app.commands.world; print('torch' in sys.modules, 'transformers' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "False"]
