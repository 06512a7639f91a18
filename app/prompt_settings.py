"""``--objects`` / ``--no-objects``: whether view descriptions carry object details.

A model must see prompts laid out as it was trained. Commands that evaluate a model take the
layout from its manifest (``langnav train --objects`` records it) unless told otherwise, and say
which it used; stored runs keep theirs (`storage.RunSource.options`), so everything that replays
a run reads what it read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.prompting.template import PromptOptions


def add_objects_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objects", action=argparse.BooleanOptionalAction, default=None,
                        help="object details in the view descriptions (default: as the model's manifest says it was "
                             "trained; off when it does not say)")


def prompt_options(objects: bool | None, model_dir: Path | str | None = None, adapter_dir: Path | str | None = None,
                   lm: bool = True, prefix: str = "") -> tuple[PromptOptions, str]:
    """The prompt layout to evaluate with and where it came from (``"--objects"``, ``"model
    manifest"`` or ``"default"``): the flag when given, else the LM's manifest, else off. A flag
    an LM's manifest contradicts is still followed, with `layout_warning` on stderr (after ``prefix``)."""
    if objects is not None:
        warning = layout_warning(objects, model_dir, adapter_dir) if lm else None
        if warning:
            print(prefix + warning, file=sys.stderr)
        return PromptOptions(object_details=objects), "--objects" if objects else "--no-objects"
    if lm:  # the layout `load_lm_policy` gives the policy (`LMPolicy.prompt_options`), read without loading it
        from core.policy.checkpoint import trained_prompt_options
        from core.policy.lm import resolve_model_dir

        trained = trained_prompt_options(resolve_model_dir(model_dir), adapter_dir)
        if trained is not None:
            return trained, "model manifest"
    return PromptOptions(), "default"


def layout_warning(objects: bool, model_dir: Path | str | None = None, adapter_dir: Path | str | None = None) -> str | None:
    """The warning for ``--objects`` (``objects`` True) or ``--no-objects`` given for an LM whose
    manifest says it was trained the other way, naming that manifest; None when none says or it agrees."""
    from core.policy.checkpoint import object_details_manifest
    from core.policy.lm import resolve_model_dir

    said = object_details_manifest(resolve_model_dir(model_dir), adapter_dir)
    if said is None or said[0] == objects:
        return None
    trained, manifest = said
    return (f"warning: --{'' if objects else 'no-'}objects, but {manifest} says the model was trained "
            f"{'with' if trained else 'without'} object details (data.objects: {json.dumps(trained)}): it reads a prompt "
            "layout it was not trained on")
