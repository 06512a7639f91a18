"""Whether a run was made by the studio's model: the note a re-run shows when it was not."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from app.identity import policy_identity
from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX
from core.policy.factory import BASELINES
from storage.blames import RunSource


def policy_digest(policy: Any) -> str:
    """``policy``'s weights digest (its adapter's included) as runs store it
    (`app.identity.policy_identity`), "" when it has no model or its files cannot be read."""
    adapter_dir = getattr(policy, "adapter_dir", None)
    try:
        return policy_identity(policy, Path(adapter_dir) if adapter_dir else None).revision
    except OSError:
        return ""


def _sampled_fingerprint(model_dir: str) -> str:
    """`base_fingerprint` of ``model_dir`` (what runs of an earlier langnav stored), "" when unreadable."""
    from core.policy.weights_identity import base_fingerprint

    try:
        return base_fingerprint(model_dir)
    except OSError:
        return ""


def model_note(run_id: int, source: RunSource, policy: Any, policy_weights: Callable[[], str],
               what: str = "this re-run", command: str | None = None) -> str:
    """A warning when ``policy`` is not the model that made run ``run_id`` (``source``): then a
    re-decision mixes the model change with the edit's effect; also when it is, but computes in
    another precision (`_precision_note`). "" when they agree — for a run
    that stored a weights digest, the same digest (``policy_weights()``, which covers the adapter
    too) wherever model and adapter were loaded from (weights replaced in the same folder are
    another model, as `find_run` sees them); for a run an earlier langnav stored under the sampled
    `base_fingerprint`, the same folder without an adapter and the same fingerprint of the weights
    there now (`find_run`'s ``older_revision``) — or cannot be compared (no model on either side)."""
    model_dir = getattr(policy, "model_dir", None)
    if not model_dir or not source.model_path:
        return ""
    if source.model_path in BASELINES:  # no model of its own: "before" is the studio model's, not the run's choice
        return (f"run {run_id} was made by the {source.model_path} policy, which has no model; {what} decided with the "
                f"studio's model {model_dir}, so its 'before' is that model's choice on the unedited step, not the run's")
    adapter_dir = getattr(policy, "adapter_dir", None)
    adapter = str(Path(adapter_dir).resolve()) if adapter_dir else ""
    if _made_the_run(source, model_dir, adapter, policy_weights):
        return _precision_note(run_id, source, getattr(policy, "dtype", None), what)
    return _other_model_note(run_id, source, model_dir, adapter, what, command)


def _precision_note(run_id: int, source: RunSource, dtype: str | None, what: str) -> str:
    """A warning when the studio's model has the run's weights but computes in another precision
    (``--dtype``) than the run's did (`RunSource.precision`: for a run stored without one, the
    precision its model's weights were saved in)."""
    made_in = source.precision()
    if not dtype or dtype == made_in:
        return ""
    return (f"run {run_id} was made by this model computing in {made_in}; {what} decided in {dtype} (--dtype): "
            f"probabilities differ by the precision alone too (a few hundredths in log p), so a small change may not be the edit's")


def _made_the_run(source: RunSource, model_dir: str, adapter: str, policy_weights: Callable[[], str]) -> bool:
    """Whether the studio's model (``model_dir`` + ``adapter``) made the run, as `find_run`
    decides it: the same weights digest, or for a run an earlier langnav stored, its own folder
    without an adapter whose sampled fingerprint still matches (or cannot be read: then the
    folder is all there is to compare)."""
    if source.model_revision.startswith(WEIGHTS_DIGEST_PREFIX):  # the run's exact weights, its adapter's included
        return policy_weights() == source.model_revision
    if adapter or source.adapter or Path(model_dir).resolve() != Path(source.model_path).resolve():
        return False
    sampled = _sampled_fingerprint(model_dir)
    return not sampled or sampled == source.model_revision


def _other_model_note(run_id: int, source: RunSource, model_dir: str, adapter: str, what: str, command: str | None) -> str:
    """`model_note`'s warning for a run the studio's model did not make."""
    run_model = f"{source.model_path}{' + ' + source.adapter if source.adapter else ''}"
    studio_model = f"{model_dir}{' + ' + adapter if adapter else ''}"
    in_place = Path(model_dir).resolve() == Path(source.model_path).resolve() and adapter == (source.adapter or "")
    if in_place and adapter and not source.model_revision.startswith(WEIGHTS_DIGEST_PREFIX):
        # stored by an earlier langnav, whose revision never identified the adapter's weights
        return (f"run {run_id} was made by {run_model} as an earlier langnav stored it, without the adapter's weights: "
                f"they may differ from those there now (retrained in place since); {what} decided with the studio's "
                f"model's current weights: differences may mix a model change with the edits")
    if in_place:  # the same folders, other weights: the run's own model is gone from there
        return (f"run {run_id} was made by {run_model} with other weights than those there now (retrained or replaced "
                f"in place since); {what} decided with the studio's model's current weights: differences mix the model "
                f"change with the edits")
    own = f" (use `{command}` for the run's own model)" if command else \
        f" (start the studio with --model {source.model_path}{' --adapter ' + source.adapter if source.adapter else ''} " \
        f"for the run's own model)"
    return (f"run {run_id} was made by {run_model}; "
            f"{what} decided with the studio's model {studio_model}: differences mix the model change with the edits{own}")
