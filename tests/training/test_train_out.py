"""What ``langnav train --overwrite`` may replace: only a folder that is a checkpoint, and never
one that holds the demonstrations it is given. Every refusal comes before any work and leaves
the folder as it was."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from app.cli import main  # noqa: E402
from core.errors import ConfigError  # noqa: E402
from core.training.demonstrations import write_demos  # noqa: E402
from core.training.recipe import MANIFEST_FORMAT, check_out_replaceable  # noqa: E402
from core.training.trainer import TrainConfig  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def _tree(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(root.iterdir())}


def _folder(root: Path, files: dict[str, str]) -> Path:
    root.mkdir(parents=True)
    for name, text in files.items():
        (root / name).write_text(text, encoding="utf-8")
    return root


def test_only_a_checkpoint_is_replaced(tmp_path, synthetic_world, capsys, monkeypatch):
    """A project's own config.json (no ``model_type``) beside its notes is no model: ``--overwrite``
    replaced it whole all the same. The error names the folder and what it lacks."""
    import app.commands.train as train_command

    monkeypatch.setattr(train_command, "_data_info", lambda args: pytest.fail("demonstrations made before --out was checked"))
    notes = "notes.txt"
    refused = {
        "project": ({"config.json": '{"name": "my app"}', notes: "mine"},
                    "its config.json has no model_type (not a Hugging Face model config)"),
        "broken": ({"config.json": "{not json", notes: "mine"}, "its config.json cannot be read as JSON (Expecting"),
        "export": ({"manifest.json": '{"format": "langnav-export/1"}', notes: "mine"},
                   f"its manifest.json has format 'langnav-export/1', not '{MANIFEST_FORMAT}'"),
    }
    for name, (files, problem) in refused.items():
        out = _folder(tmp_path / name, files)
        before = _tree(out)
        assert main(["train", "--data", str(synthetic_world.root), "--out", str(out), "--overwrite", "--preset", "tiny"]) == 2
        err = capsys.readouterr().err
        assert f"error: --out='{out}': a new, empty or model folder" in err and problem in err, (name, err)
        assert _tree(out) == before, name  # untouched
    marked = ({"config.json": '{"model_type": "llama"}'}, {"adapter_config.json": "{}"},
              {"manifest.json": json.dumps({"format": MANIFEST_FORMAT}), "config.json": '{"name": "x"}'})
    for number, files in enumerate(marked):  # a checkpoint, with a stray file of an earlier one: replaceable
        check_out_replaceable(_folder(tmp_path / f"checkpoint{number}", {**files, notes: "old"}), TrainConfig())


def test_the_demonstrations_trained_on_are_not_deleted_with_the_old_checkpoint(tmp_path, capsys):
    """``train --demos DIR/demos.jsonl --out DIR --overwrite`` read the file, then saving replaced
    DIR and the user's demonstrations with it; ``--tokenizer-demos`` the same."""
    out = _folder(tmp_path / "model", {"config.json": '{"model_type": "llama"}'})
    inside, outside = out / "demos.jsonl", tmp_path / "demos.jsonl"
    for path in (inside, outside):
        write_demos(path, lm_fixtures.records())
    before = _tree(out)
    train = ["train", "--out", str(out), "--overwrite", "--preset", "tiny", "--vocab-size", "300", "--epochs", "1"]
    for flags, flag in ((["--demos", str(inside)], "--demos"),
                        (["--demos", str(outside), "--tokenizer-demos", str(inside)], "--tokenizer-demos")):
        assert main([*train, *flags]) == 2
        err = capsys.readouterr().err
        assert err.strip() == (f"error: {flag}='{inside}': a file outside --out {out}: saving the new checkpoint replaces "
                               "that folder and every file in it, this one too; move the file out of it first")
        assert _tree(out) == before


def test_a_link_in_the_checkpoint_to_demonstrations_elsewhere_is_fine(tmp_path):
    """Only the link is removed with the folder, not the file it points to."""
    import argparse

    from app.commands.train import _check_demos_outside

    out = _folder(tmp_path / "model", {"config.json": '{"model_type": "llama"}'})
    (tmp_path / "demos.jsonl").write_text("", encoding="utf-8")
    (out / "demos.jsonl").symlink_to(tmp_path / "demos.jsonl")
    _check_demos_outside(argparse.Namespace(out=out, demos=out / "demos.jsonl", tokenizer_demos=[out / "demos.jsonl"]))
    with pytest.raises(ConfigError, match="--demos"):
        _check_demos_outside(argparse.Namespace(out=tmp_path, demos=out / "demos.jsonl", tokenizer_demos=[]))
