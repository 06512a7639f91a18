"""``app.run_inputs``: what a blame or sweep report keeps of how it re-decided."""

from __future__ import annotations

from pathlib import Path

from app.run_inputs import redecision_record


def test_a_redecision_record_keeps_folders_as_absolute_paths_whatever_was_typed(tmp_path, monkeypatch):
    (tmp_path / "model").mkdir()
    monkeypatch.chdir(tmp_path)
    record = redecision_record("model", None, "bfloat16", 5, 30)
    assert record == {"model": str((tmp_path / "model").resolve()), "adapter": "", "dtype": "bfloat16", "limit": 5,
                      "max_steps": 30}
    assert redecision_record(None, Path("adapter"), None, None, 30)["adapter"] == str(tmp_path.resolve() / "adapter")
