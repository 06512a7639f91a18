"""``--objects`` / ``--no-objects``: whether view descriptions carry object details.

A model must see prompts laid out as it was trained. Commands that evaluate a model take the
layout from its manifest (``langnav train --objects`` records it) unless told otherwise, and say
which it used; stored runs keep theirs (`storage.RunSource.options`), so everything that replays
a run reads what it read.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core.prompting.template import PromptOptions


def add_objects_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objects", action=argparse.BooleanOptionalAction, default=None,
                        help="object details in the view descriptions (default: as the model's manifest says it was "
                             "trained; off when it does not say)")


def prompt_options(objects: bool | None, model_dir: Path | str | None = None, adapter_dir: Path | str | None = None,
                   lm: bool = True) -> tuple[PromptOptions, str]:
    """The prompt layout to evaluate with and where it came from (``"--objects"``, ``"model
    manifest"`` or ``"default"``): the flag when given, else the LM's manifest, else off."""
    if objects is not None:
        return PromptOptions(object_details=objects), "--objects" if objects else "--no-objects"
    if lm:  # the layout `load_lm_policy` gives the policy (`LMPolicy.prompt_options`), read without loading it
        from core.policy.checkpoint import trained_prompt_options
        from core.policy.lm import resolve_model_dir

        trained = trained_prompt_options(resolve_model_dir(model_dir), adapter_dir)
        if trained is not None:
            return trained, "model manifest"
    return PromptOptions(), "default"
