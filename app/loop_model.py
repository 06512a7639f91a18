"""Run A's model as `langnav loop` finds it: in the folders the run was made with or, moved since,
in ``--model`` / ``--adapter``: the weights that made run A either way (its stored weights digest,
`app.identity.weights_revision`), so that the model the loop trains further and compares as "run
A's model" is the one that made run A, not another one in its place."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from app.identity import weights_revision
from app.run_inputs import model_problem
from core.errors import ConfigError, LangNavError
from core.policy.factory import BASELINES
from storage import RunSource


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """``--model DIR`` and ``--adapter DIR``: run A's folders where they are now (`located_source`)."""
    parser.add_argument("--model", type=Path, default=None, metavar="DIR",
                        help="run A's model folder where it is now, if it moved since the run (it must hold the run's weights)")
    parser.add_argument("--adapter", type=Path, default=None, metavar="DIR",
                        help="run A's adapter folder where it is now, if it moved (a run made with an adapter; it must "
                             "hold the run's adapter weights)")


def located_source(source: RunSource, args: argparse.Namespace) -> RunSource:
    """Run A's provenance with its model where it is now: ``--model`` / ``--adapter`` (absolute)
    in place of the folders the run stored, else those. A `LangNavError` (a `ConfigError` naming
    the flag for a folder given that is not there, or an ``--adapter`` for a run made without one)
    when the folders cannot be run A's model: a baseline's run, a stored folder no longer there,
    or other weights than those that made the run (`check_moved_weights`, `check_run_weights`)."""
    run = source.run_id
    if source.model_path in BASELINES:
        raise LangNavError(f"run {run} {model_problem(source)}: the loop finetunes run A's own model, where it was made")
    if args.adapter and not source.adapter:
        raise ConfigError("--adapter", str(args.adapter), f"no adapter for run {run}: it was made without one (the loop "
                                                          "trains a new adapter over its model)")
    located = replace(source, model_path=_folder(args.model, "--model") or source.model_path,
                      adapter=_folder(args.adapter, "--adapter") or source.adapter)
    problem = None if args.model else model_problem(source)
    if problem:
        raise LangNavError(f"run {run} {problem}: the loop finetunes run A's own model; pass --model DIR (the run's "
                           "weights where they are now)")
    if source.adapter and not args.adapter and not Path(source.adapter).is_dir():
        raise LangNavError(f"run {run} was made with the adapter in {source.adapter}, a folder that is no longer there "
                           "(moved or deleted?): the loop trains run A's adapter further; pass --adapter DIR (the run's "
                           "adapter where it is now)")
    if args.model or args.adapter:
        check_moved_weights(source, located)
    else:
        check_run_weights(source)
    return located


def _folder(path: Path | None, flag: str) -> str:
    """``path`` as an absolute folder ("" for None: the run's own); a `ConfigError` naming ``flag``
    when there is no folder there."""
    if path is None:
        return ""
    if not path.expanduser().is_dir():
        raise ConfigError(flag, str(path), "a folder (there is none there)")
    return str(path.expanduser().resolve())


def _model_text(source: RunSource) -> str:
    """``MODEL`` or ``MODEL + adapter ADAPTER``: a run's (or a located run's) folders, for messages."""
    return f"{source.model_path}{' + adapter ' + source.adapter if source.adapter else ''}"


def check_moved_weights(source: RunSource, located: RunSource) -> None:
    """A `LangNavError` naming both when the folders given in place of run A's (``located``) hold
    other weights than those that made it (its stored weights digest), or when run A stored no
    digest to check them by (a run stored before runs kept one): the loop would train and compare,
    as run A's model, whatever the folders hold."""
    from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX

    run, given, made = source.run_id, _model_text(located), _model_text(source)
    if not source.model_revision.startswith(WEIGHTS_DIGEST_PREFIX):
        raise LangNavError(f"run {run} stored no weights digest (it was stored before runs kept one), so {given} cannot be "
                           f"checked to hold the weights of {made} that made it; evaluate that model (eval --record) and "
                           "loop the new run")
    if _revision_now(located) != source.model_revision:
        raise LangNavError(f"{given} holds other weights than {made}, which made run {run}: the loop finetunes and compares "
                           f"run A's own model; pass --model (and --adapter) folders holding run {run}'s weights")


def check_run_weights(source: RunSource) -> None:
    """A `LangNavError` when run A's model folders (model, adapter) no longer hold the weights that
    made it (a run that stored a weights digest): retrained in place since (``train --adapter A
    --out A --overwrite``), the loop would train that other model further and compare it, as
    "run A's model", with run A: a model change mixed with the corrections' effect."""
    from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX

    if not source.model_revision.startswith(WEIGHTS_DIGEST_PREFIX):
        return
    if _revision_now(source) != source.model_revision:
        raise LangNavError(f"run {source.run_id} was made by {_model_text(source)} with other weights than those there now "
                           f"(retrained in place, replaced or removed since): the loop would train and compare another model "
                           f"as run {source.run_id}'s; evaluate the model there now (eval --record) and loop that run")


def _revision_now(source: RunSource) -> str:
    """The weights revision of ``source``'s folders as they are now (`weights_revision`); "" when
    they cannot be read (removed, or a weights file missing)."""
    try:
        return weights_revision(Path(source.model_path), Path(source.adapter) if source.adapter else None)
    except OSError:
        return ""
