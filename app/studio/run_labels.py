"""How the studio names a stored run in its lists (Browse's run menu, Compare's two menus)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.eval.rollout import MAX_STEPS
from core.policy.factory import BASELINES
from core.policy.precision import run_precision
from storage.runs import RunSummary


def run_label(run: RunSummary) -> str:
    """``run 3 · MODEL [+ ADAPTER] · split · decode · SR x% [· how it was made] [· loop arm]
    [· trained on N of its paths]``: enough to tell runs apart in a list, to see a run made
    otherwise than the default (`made_with`), and a result that is not held out."""
    sr = run.metrics.get("sr")
    score = f" · SR {100 * sr:.1f}%" if isinstance(sr, (int, float)) else ""
    adapter = f" + {Path(run.adapter).name}" if run.adapter else ""
    made = "".join(f" · {tag}" for tag in made_with(run.config, run_precision(run.config.get("dtype"), run.model_path)))
    arm = f" · {run.config['loop']}" if run.config.get("loop") else ""
    trained = run.config.get("trained_on_split")
    leak = f" · adapter trained on {trained} of its paths" if trained else ""
    decode = "" if run.model in BASELINES else f" · {run.decode}"  # a baseline has no reading to name
    return f"run {run.id} · {run.model}{adapter} · {run.split}{decode}{score}{made}{arm}{leak}"


def made_with(config: dict[str, Any], precision: str | None = None) -> list[str]:
    """What made a run other than a default evaluation of its split, as short tags: ``true
    captions`` (``eval --true-captions``, or a loop arm of such a run), ``corrections of SET``, an
    ``at most N steps`` cap (``eval --max-steps``), ``scans A,B`` (``eval --scans``), ``object
    details`` in the prompts, ``imported``, a ``precision`` other than float32 (``bfloat16``:
    ``--dtype``; None: the config's ``dtype``, else float32; `run_label` passes
    `core.policy.precision.run_precision`, so a run stored before runs kept one is tagged with the
    precision its model's weights were saved in, as Compare names it). Two runs whose SR differ
    for one of these reasons are told apart in the list before anyone compares them."""
    tags = ["true captions"] if config.get("true_captions") else []
    if config.get("correction_set"):
        tags.append(f"corrections of {config['correction_set']}")
    steps = config.get("max_steps")
    if isinstance(steps, int) and steps != MAX_STEPS:
        tags.append(f"at most {steps} steps")
    if config.get("scans"):
        tags.append(f"scans {config['scans']}")
    if (config.get("prompt_options") or {}).get("object_details"):
        tags.append("object details")
    if config.get("imported_from"):
        tags.append("imported")
    precision = precision or config.get("dtype") or "float32"
    if precision != "float32":
        tags.append(str(precision))
    return tags


__all__ = ["made_with", "run_label"]
