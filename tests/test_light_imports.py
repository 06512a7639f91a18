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


@pytest.mark.parametrize("names", [
    "from core.policy import load_lm_policy, LMPolicy, trained_object_details, trained_prompt_options",
    "from core.prompting import teacher_prompt",
    "from core.world import teacher_choice, teacher_viewpoint",
])
def test_the_library_s_public_names_import_from_their_package_without_torch(names):
    """What a researcher reaches for is exported by its package; the LM names of ``core.policy``
    load on first use (a module ``__getattr__``), and loading them still imports no torch."""
    code = f"import sys; {names}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"{names} imported {result.stdout.strip()}"


def test_every_name_in_all_resolves():
    import core.policy
    import core.prompting
    import core.world

    for module in (core.policy, core.prompting, core.world):
        assert all(getattr(module, name) is not None for name in module.__all__), module.__name__
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        core.policy.nope  # noqa: B018
