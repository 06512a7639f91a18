"""storage imports without torch, transformers, peft or gradio (DESIGN.md principle 3)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "transformers", "peft", "gradio")


def test_storage_and_its_commands_import_without_heavy_libraries():
    modules = "storage, storage.export, storage.ingest, app.commands.export, app.commands.import_"
    code = f"import sys, {modules}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""
