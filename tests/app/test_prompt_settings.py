"""``--objects`` / ``--no-objects`` against what the model's manifest says it was trained on."""

from __future__ import annotations

from app.prompt_settings import prompt_options
from core.policy.lm import default_model_dir


def test_a_flag_the_manifest_contradicts_is_followed_with_a_warning_naming_it(capsys):
    """The shipped model was trained without object details: ``--objects`` gave it a layout it
    never saw without a word."""
    options, source = prompt_options(True, prefix="eval: ")
    assert options.object_details is True and source == "--objects"
    manifest = default_model_dir() / "manifest.json"
    assert capsys.readouterr().err == (f"eval: warning: --objects, but {manifest} says the model was trained without object "
                                       "details (data.objects: false): it reads a prompt layout it was not trained on\n")
    assert prompt_options(False) == (options.__class__(object_details=False), "--no-objects")
    assert prompt_options(True, lm=False)[1] == "--objects"  # a baseline reads no model's manifest
    assert capsys.readouterr().err == ""
