"""The suite's environment, whatever the shell that ran ``pytest`` exported: the Hub offline, no
telemetry or analytics (tests/conftest.py sets them before any test module imports the Hugging Face
libraries or Gradio), and Hypothesis derandomized in CI."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
SET_BY_CONFTEST = ("HF_HUB_OFFLINE", "HF_HUB_DISABLE_TELEMETRY", "GRADIO_ANALYTICS_ENABLED")


def test_the_hub_is_offline_and_quiet_in_every_test():
    from huggingface_hub import constants

    assert constants.HF_HUB_OFFLINE is True and constants.HF_HUB_DISABLE_TELEMETRY is True
    assert os.environ["GRADIO_ANALYTICS_ENABLED"] == "False"


def test_a_pytest_from_a_bare_shell_is_offline():
    """The README's plain ``pytest`` from a shell that exported none of .ci/run's variables: the
    test above passes there too."""
    env = {k: v for k, v in os.environ.items() if k not in SET_BY_CONFTEST}
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__,
                             "-k", "every_test"], cwd=REPO_ROOT, env=env, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0 and "1 passed" in result.stdout, result.stdout + result.stderr


def _profile_under(**ci: str) -> str:
    """Hypothesis' default settings once tests/conftest.py is imported, with only the CI variables given."""
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "LANGNAV_CI")} | ci
    code = ("import tests.conftest; from hypothesis import settings; d = settings.default; "
            "print(d.derandomize, d.database is None, d.print_blob, d.deadline)")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_in_ci_hypothesis_is_derandomized_so_a_failure_reproduces():
    """In CI (``CI=true``, as CI services set it, or ``LANGNAV_CI=1``, as .ci/run exports it) the
    examples are the same every run, no example database is kept and a failure prints its
    reproduction blob; locally (neither, or ``CI=false``) examples are random and remembered. No
    deadline either way."""
    assert re.search(r"^export LANGNAV_CI=1$", (REPO_ROOT / ".ci" / "run").read_text(encoding="utf-8"), re.M)
    for ci in ({"CI": "true"}, {"LANGNAV_CI": "1"}):
        assert _profile_under(**ci) == "True True True None", ci
    for local in ({}, {"CI": "false"}):
        assert _profile_under(**local) == "False False False None", local
