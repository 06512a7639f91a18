"""core.world, core.prompting and core.eval import without torch (DESIGN.md principle 3), and without
scipy, which the significance tests import on first use (it costs every CLI command a second)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("torch", "transformers", "peft", "gradio", "scipy")


@pytest.mark.parametrize("module", ["core.world", "core.prompting", "core.eval", "core.eval.significance", "core.policy"])
def test_imports_without_torch(module):
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"{module} imported {result.stdout.strip()}"
