"""The suite's environment, whatever the shell that ran ``pytest`` exported: the Hub offline, no
telemetry or analytics (tests/conftest.py sets them before any test module imports the Hugging Face
libraries or Gradio)."""

from __future__ import annotations

import os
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
