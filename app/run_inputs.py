"""What the counterfactual commands work on: a stored run, its dataset, rollouts and model.

Everything that can be wrong with the input is checked before the model is loaded and before
anything is written: an unknown run, a dataset other than the run's, malformed rules, a run
without failures, a run of a policy that cannot re-decide (a baseline).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.model_settings import add_device_argument, add_dtype_argument, add_threads_argument, checked_threads
from core.counterfactual import NoFailuresError, Rule, RuleError, failed_rollouts, parse_rules, read_rules
from core.errors import ConfigError, LangNavError
from core.eval.rollout import EpisodeRollout
from core.prompting.template import PromptOptions
from core.policy.factory import BASELINES
from core.world import Dataset
from core.world.captions import CaptionSource
from storage import Database, RunSource, check_run_dataset, run_rollouts, run_source

def add_run_arguments(parser: argparse.ArgumentParser, rules: bool = True, limited: str = "episodes") -> None:
    parser.add_argument("--run", type=int, required=True, help="id of a stored run (see the studio's run list)")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--data", default=None, help="the run's dataset directory, if it moved since the run")
    parser.add_argument("--model", type=Path, default=None, help="model directory (default: the run's model)")
    parser.add_argument("--adapter", type=Path, default=None, help="PEFT adapter directory (default: the run's adapter)")
    add_dtype_argument(parser, "the run's: the precision its model computed in")
    add_threads_argument(parser)
    add_device_argument(parser)
    parser.add_argument("--limit", type=int, default=None, help=f"only the first N {limited} of the run")
    if rules:
        parser.add_argument("--rule", action="append", default=[], metavar="RULE",
                            help="a rewrite rule: 'OLD -> NEW', 'drop-details' or 'truncate' (repeatable)")
        parser.add_argument("--rules", type=Path, default=None, help="a file of rules, one per line (# comments)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def parse_rule_arguments(args: argparse.Namespace) -> list[Rule]:
    """Rules from ``--rule`` and ``--rules`` (a `RuleError` names the bad one; an empty ``--rule``
    is one: on the command line it is a mistake, not a blank line to skip)."""
    empty = [i for i, text in enumerate(args.rule, 1) if not text.strip()]
    if empty:
        raise RuleError(f"rule {empty[0]} '': an empty --rule; give 'OLD -> NEW', drop-details or truncate")
    rules = parse_rules(args.rule)
    if args.rules is not None:
        rules += read_rules(args.rules)
    return rules


@dataclass
class RunInputs:
    source: RunSource
    dataset: Dataset
    rollouts: list[EpisodeRollout]

    @property
    def split(self) -> str:
        return self.source.split

    @property
    def captions(self) -> CaptionSource | None:
        """The captions the run read (None: the dataset's own)."""
        return self.source.captions(self.dataset)

    @property
    def options(self) -> PromptOptions:
        """The prompt layout the run was made with (object details or not)."""
        return self.source.options()

    def failures(self) -> list[EpisodeRollout]:
        return failed_rollouts(self.dataset, self.split, self.rollouts)


def open_run(db: Database, args: argparse.Namespace, need_failures: bool = False) -> RunInputs:
    """The run's provenance, its dataset (checked to be the run's) and its stored rollouts."""
    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", args.limit, "a positive number of episodes")
    source = run_source(db, args.run)
    dataset = Dataset(args.data or source.dataset_path)
    check_run_dataset(db, args.run, dataset)
    inputs = RunInputs(source, dataset, run_rollouts(db, args.run, dataset=dataset))
    if need_failures and not inputs.failures():
        raise NoFailuresError(f"run {args.run} has no failed episode among its {len(inputs.rollouts)}: nothing to blame")
    return inputs


def model_problem(source: RunSource) -> str | None:
    """Why run ``source``'s own model cannot re-decide its steps, as a phrase after "run N": a
    baseline's run (no model), or a model folder no longer there (moved or deleted); None when
    the folder is there."""
    if source.model_path in BASELINES:
        return f"was made by {source.model_path!r}, which cannot re-decide a step"
    if not Path(source.model_path).is_dir():
        return f"was made by the model in {source.model_path}, a folder that is no longer there (moved or deleted?)"
    return None


def load_policy(source: RunSource, args: argparse.Namespace) -> Any:
    """The run's LM policy (or ``--model``/``--adapter``/``--dtype``), decoding as the run did,
    in the precision its model computed in (`RunSource.dtype`), on ``--threads`` CPU threads
    (default: `core.policy.lm.set_threads`' rule) and ``--device`` (default cpu)."""
    from core.policy.lm import load_lm_policy

    threads = checked_threads(getattr(args, "threads", None))  # named as typed, before any weights load
    model = args.model or source.model_path
    problem = None if args.model else model_problem(source)
    if problem:
        hint = ("(a causal LM directory) or blame an LM run" if source.model_path in BASELINES
                else "(a causal LM directory: the run's weights where they are now)")
        raise LangNavError(f"run {source.run_id} {problem}; pass --model DIR {hint}")
    adapter = args.adapter or (source.adapter or None)
    decode = source.decode if source.decode in ("greedy", "score") else "greedy"
    requested = getattr(args, "dtype", None)
    policy = load_lm_policy(model, adapter, decode=decode, dtype=requested or source.dtype(), threads=threads,
                            device=getattr(args, "device", None))
    warning = precision_warning(source, policy.dtype, requested)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    return policy


def redecision_record(model: Any, adapter: Any, dtype: str | None, limit: int | None, max_steps: int) -> dict[str, Any]:
    """How a blame or sweep re-decides, as its stored report keeps it (the CLI's and the
    studio's alike): model and adapter folders as absolute paths ("" for none: a folder typed
    relative to where the command ran is read back from anywhere), precision, episode limit and
    the step cap its re-rollouts keep."""
    def folder(path: Any) -> str:
        return str(Path(path).expanduser().resolve()) if path else ""

    return {"model": folder(model), "adapter": folder(adapter), "dtype": dtype, "limit": limit, "max_steps": max_steps}


def redecision_config(args: argparse.Namespace, source: RunSource, policy: Any) -> dict[str, Any]:
    """`redecision_record` of a blame or sweep of run ``source``: the model and adapter
    (``--model``/``--adapter``, else the run's), the precision ``policy`` computes in, the
    episode ``--limit`` and the run's step cap."""
    return redecision_record(args.model or source.model_path, args.adapter or source.adapter, policy.dtype, args.limit,
                             source.max_steps())


def precision_warning(source: RunSource, dtype: str, requested: str | None = None) -> str | None:
    """Why re-deciding run ``source`` with a model computing in ``dtype`` (``requested`` by
    ``--dtype``, or None) mixes the precision into every difference from the run (it computed in
    `RunSource.precision`; for a run stored without one, the precision its weights were saved in),
    or None when both agree, or when the run stored none and none was requested (both loaded the
    weights as saved)."""
    if source.dtype() is None and requested is None:
        return None
    made_in = source.precision()
    if dtype == made_in:
        return None
    return (f"run {source.run_id} was made computing in {made_in}; this loads the model in {dtype} (--dtype): "
            f"probabilities differ from the run's by the precision alone too, so a flip or a change may not be the edit's")
