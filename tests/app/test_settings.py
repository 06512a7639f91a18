"""User-facing settings are declared once (`app.settings.SETTINGS`) and shown where users look:
the top-level ``langnav --help`` and the README's settings table."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.settings import SETTINGS

README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.mark.parametrize("setting", SETTINGS, ids=lambda s: s.env)
def test_each_setting_is_in_the_help_and_the_readme(setting, capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    shown = capsys.readouterr().out
    assert f"{setting.env}" in shown and setting.help in " ".join(shown.split())
    assert f"| {setting.name} | `{setting.env}` |" in README.read_text(encoding="utf-8")
