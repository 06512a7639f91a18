"""Evaluate a policy on a split once and keep the run: later calls with the same dataset, model,
precision, split, decode mode, prompt layout and limit return the stored run instead of evaluating
again.

What the studio does on launch ("evaluate the default model on val_unseen once"). The policy is
any `Policy`; its identity is the `ModelInfo` passed in (checkpoint path, adapter, revision).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from sqlalchemy import and_, or_, select

from core.eval.rollout import MAX_STEPS, EpisodeRollout, StepResult, run_rollouts
from core.eval.results import score_rollouts
from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX
from core.policy.precision import run_precision
from core.prompting.template import PromptOptions
from core.world.dataset import Dataset
from storage.database import Database
from storage.id_lengths import check_ids_fit
from storage.provenance import ModelInfo, find_dataset, template_revision
from storage.runs import record_run
from storage.schema import ModelRow, RunRow


def find_run(db: Database, dataset: Dataset, model: ModelInfo, split: str, decode: str, limit: int | None,
             options: PromptOptions = PromptOptions(), dtype: str = "float32", max_steps: int = MAX_STEPS) -> int | None:
    """The newest stored run of exactly this dataset (by content), model identity, split,
    decode mode and prompt layout (``options``) that evaluated the split's first ``limit``
    instructions on the dataset's own captions with at most ``max_steps`` decisions per episode
    (`_evaluates`), its model computing in ``dtype`` (`dtype_config`; a run stored without one:
    the precision the model's weights were saved in, `core.policy.precision.run_precision`), or None. A
    model whose revision is a digest of its weights' whole content (``sha256:…``,
    `core.policy.weights_identity.weights_digest`; with an adapter, of both) is found by it wherever
    model and adapter were loaded from (the shipped model after a reinstall, a checkpoint copied to
    another machine of the team); any other revision, and ``older_revision`` (a run an earlier
    langnav stored under the sampled fingerprint), only at the same path (a baseline: its name)."""
    with db.read() as session:
        row = find_dataset(session, dataset)
        if row is None:
            return None
        runs = session.scalars(
            select(RunRow).join(ModelRow, RunRow.model_id == ModelRow.id).where(
                RunRow.dataset_id == row.id, RunRow.split == split, RunRow.decode == decode,
                RunRow.template_revision == template_revision(options),
                _same_weights(model),
            ).order_by(RunRow.id.desc())).all()
        count = len(dataset.instructions(split))
        return next((run.id for run in runs if _evaluates(run.config or {}, whole_split(limit, count), count, max_steps)
                     and run_precision((run.config or {}).get("dtype"), model.path) == dtype), None)


def whole_split(limit: Any, count: int) -> Any:
    """``limit`` as `find_run` compares it: None (the whole split) for an int limit that reaches the
    split's ``count`` instructions or past them (``eval --limit 5000`` of 1,021), else as given."""
    return None if type(limit) is int and limit >= count else limit


def dtype_config(policy: Any) -> dict[str, str]:
    """``{"dtype": name}``, the precision an LM policy's model computes in
    (`core.policy.lm.LMPolicy.dtype`: ``float32``, or e.g. ``bfloat16`` with ``--dtype``); ``{}``
    for a baseline. What a run keeps in its config so that `find_run` tells runs of one model's
    weights in two precisions apart, and a re-decision reloads the model as the run had it
    (`RunSource.dtype`). A run stored without it (before ``--dtype`` existed) loaded its weights
    as saved: float32 for every model langnav trains."""
    dtype = getattr(policy, "dtype", None)
    return {"dtype": dtype} if isinstance(dtype, str) else {}


def _evaluates(config: dict[str, Any], limit: int | None, count: int, max_steps: int = MAX_STEPS) -> bool:
    """Whether a run of this ``config`` is the evaluation of the split's first ``limit``
    instructions (all: None; a stored limit of ``count`` or more, the split's size, is all of them:
    `whole_split`) under the dataset's captions, capped at ``max_steps``: not a run under
    other captions (``eval --true-captions``, a loop's corrected-captions arms), an imported copy
    (only the imported records' episodes), a run of some scans or another step cap (``eval
    --scans/--max-steps``), or
    a run that stores no limit (a loop arm of other instructions than a split's first N, or one
    an earlier langnav stored: see `limit_config`)."""
    return ("limit" in config and whole_split(config["limit"], count) == limit and "caption_overrides" not in config
            and "imported_from" not in config and not config.get("scans") and config.get("max_steps", MAX_STEPS) == max_steps)


def limit_config(dataset: Dataset, split: str, instr_ids: Sequence[str], like: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``{"limit": L}`` when ``instr_ids`` (a run's instructions, in any order) are exactly the
    first L instructions of ``split`` (all of them: L None), else ``{}``: what a run evaluated on
    them keeps in its config so that `find_run` finds it as the split's evaluation, as it finds
    ``eval --record``'s (`_evaluates`). ``like``'s limit (the config of the run they were taken
    from) is preferred when it names the same instructions, so that a call asking for that limit
    (e.g. 50 of a split of 40: all of them) finds it too."""
    wanted = sorted(instr_ids)
    first = [episode.instr_id(k) for episode, k in dataset.instructions(split)]
    stated = (like or {}).get("limit", 0)  # 0: none stated
    limits = [stated] if stated is None or (type(stated) is int and stated > 0) else []
    limits.append(None if len(wanted) >= len(first) else len(wanted))
    return next(({"limit": n} for n in limits if wanted and sorted(first[:n]) == wanted), {})


def _same_weights(model: ModelInfo) -> Any:
    """The SQL condition on `ModelRow` of a stored model with ``model``'s weights (`find_run`): a
    digest alone (it covers an adapter's weights too), else the revision, path and adapter path."""
    here = and_(ModelRow.path == (model.path or model.name), ModelRow.adapter == model.adapter)
    anywhere = model.revision.startswith(WEIGHTS_DIGEST_PREFIX) and bool(model.path)
    same = [ModelRow.revision == model.revision if anywhere else and_(ModelRow.revision == model.revision, here)]
    if model.older_revision:
        same.append(and_(ModelRow.revision == model.older_revision, here))
    return or_(*same)


def ensure_run(db: Database, dataset: Dataset, policy: Any, model: ModelInfo, split: str, decode: str,
               limit: int | None = None, on_done: Callable[[EpisodeRollout], None] | None = None,
               config: dict[str, Any] | None = None, options: PromptOptions = PromptOptions(),
               max_steps: int = MAX_STEPS, on_step: Callable[[StepResult], None] | None = None) -> tuple[int, bool]:
    """(run id, whether it was evaluated now). Evaluates ``policy`` on the first ``limit``
    instructions of ``split`` (all when None), prompts laid out with ``options``, at most
    ``max_steps`` decisions per episode (kept as ``max_steps``), only when no matching run is
    stored (`find_run`, in the precision ``policy`` computes in); ``on_done`` and ``on_step``
    as `core.eval.run_rollouts` takes them (after each episode, after each decision)."""
    precision = dtype_config(policy)
    found = find_run(db, dataset, model, split, decode, limit, options, precision.get("dtype", "float32"), max_steps)
    if found is not None:
        return found, False
    instructions = dataset.instructions(split)[:limit]
    check_ids_fit(dataset, split, instructions)  # before the evaluation, not after it
    rollouts = run_rollouts(dataset, instructions, policy, options=options, on_done=on_done, max_steps=max_steps,
                            on_step=on_step)
    metrics, _ = score_rollouts(dataset, split, rollouts)
    settings = {**(config or {}), **precision, "limit": limit, "max_steps": max_steps}
    return record_run(db, dataset, model, split, decode, rollouts, metrics, options=options, config=settings), True
