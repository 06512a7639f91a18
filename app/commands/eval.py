"""``langnav eval``: roll a policy out over a split, write the results file, print metrics."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from app.data import (add_data_arguments, first_instructions, open_dataset, require_instructions, scans_option,
                      warn_unmatchable)
from app.output import DecisionReporter, emit, metric_intervals, metrics_table, progress
from app.model_settings import add_device_argument, add_dtype_argument, add_threads_argument, checked_threads
from app.prompt_settings import add_objects_argument, prompt_options
from core.errors import ConfigError
from core.eval import MAX_STEPS, rollout_entries, run_rollouts, score_rollouts, write_results
from core.policy.decision import DECODE_MODES
from core.policy.device import check_device
from core.policy.factory import POLICIES, make_policy
from core.world.dataset import Dataset


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="run rollouts of a policy and print its metrics")
    add_data_arguments(parser)
    parser.add_argument("--policy", default="shortest", help=f"{' | '.join(POLICIES)} (default shortest)")
    parser.add_argument("--model", type=Path, default=None, help="--policy lm: a Hugging Face causal LM directory (default: the shipped model, assets/default_model of the installed package)")
    parser.add_argument("--adapter", type=Path, default=None, help="--policy lm: a PEFT adapter directory for --model")
    parser.add_argument("--decode", choices=DECODE_MODES, default=None,
                        help="--policy lm (default greedy): greedy = generate and parse the caption (LangNav); score = most probable option")
    add_dtype_argument(parser, "auto, --policy lm only: as its weights were saved")
    add_threads_argument(parser)
    add_device_argument(parser)
    parser.add_argument("--seed", type=int, default=0, help="seed of the random policy")
    parser.add_argument("--limit", type=int, default=None, help="only the first N instructions")
    parser.add_argument("--scans", default="", help="only instructions in these comma-separated scans (e.g. your held-out houses)")
    parser.add_argument("--max-steps", type=int, default=MAX_STEPS, help=f"decisions per episode (default {MAX_STEPS})")
    add_objects_argument(parser)
    parser.add_argument("--true-captions", action="store_true",
                        help="generated worlds only: restore every caption the ledger marks as corrupted (a perfect captioner)")
    parser.add_argument("--out", type=Path, default=None, help="write the results file here (a new file)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    parser.add_argument("--record", action="store_true", help="store the run (every step's decision) in the database, for the studio and `langnav blame`")
    parser.add_argument("--db", default=None, help="--record: SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``langnav eval``; with ``--record`` into a new SQLite file, a failure leaves no file behind."""
    if not args.record:
        return _evaluate(args)
    from storage.database import new_sqlite_file_removed_on_error

    with new_sqlite_file_removed_on_error(args.db):
        return _evaluate(args)


def _evaluate(args: argparse.Namespace) -> int:
    """The evaluation `run` makes: every flag checked, then the dataset, the policy's rollouts,
    their metrics, the results file and the stored run, and what it prints."""
    _check_flags(args)
    dataset = open_dataset(args)
    instructions = _selected_instructions(args, dataset)
    captions = _true_captions(dataset, instructions) if args.true_captions else None
    options, options_from = prompt_options(args.objects, args.model, args.adapter, lm=args.policy == "lm", prefix="eval: ")
    goals = dataset.has_goals(args.split)
    _check_goals_needed(args, goals)
    database = _record_database(args, dataset, instructions) if args.record else None
    try:  # closed whatever fails (a missing view, a model that does not load), before `run` removes a file it made
        policy = _loaded_policy(args, dataset)
        unmatchable = (warn_unmatchable(dataset, {e.scan for e, _ in instructions},
                                        tokenizer=getattr(policy, "tokenizer", None)) if args.policy == "lm" else 0)
        # the bar only on a terminal: a log or a pipe then gets just the result or one error line
        with progress(len(instructions), f"eval {policy.name}", enabled=sys.stderr.isatty()) as bar:
            rollouts = run_rollouts(dataset, instructions, policy, captions, max_steps=args.max_steps, options=options,
                                    on_done=lambda _: bar.update(), on_step=DecisionReporter(bar))
        metrics, intervals = _scores(dataset, args.split, rollouts) if goals else (None, None)
        if args.out:
            write_results(args.out, rollout_entries(rollouts))
        run_id = _record(args, database, dataset, policy, rollouts, metrics, captions, options) if database else None
        payload = {"policy": policy.name, "policy_config": _described(policy), "split": args.split,
                   "data": str(dataset.root), "metrics": metrics, "intervals": intervals,
                   "out": str(args.out) if args.out else None, "run": run_id,
                   "true_captions": len(captions.overrides) if captions else None,
                   "prompt_options": options.as_dict(), "prompt_options_from": options_from,
                   "reading": reading_summary(rollouts), "has_goals": goals, "unmatchable_captions": unmatchable}
        emit(payload, args.json, _summary_text(args, policy, payload, captions, options))
        return 0
    finally:
        if database is not None:
            database.close()


def _check_flags(args: argparse.Namespace) -> None:
    """A `ConfigError` naming the flag for a --limit or --max-steps below 1, --threads or
    --device this machine cannot take, or an --out that is a directory or may not be written,
    all before the dataset is read."""
    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", args.limit, "a positive number of instructions")
    if args.max_steps < 1:
        raise ConfigError("--max-steps", args.max_steps, "at least 1")
    checked_threads(args.threads)
    check_device(args.device)
    if args.out is not None and args.out.is_dir():
        raise ConfigError("--out", str(args.out), "a results file path, not a directory")
    if args.out is not None:
        _check_out_writable(args.out, args.overwrite)  # before the evaluation, not after it


def _check_goals_needed(args: argparse.Namespace, goals: bool) -> None:
    """On a split without goals (LANGNAV_FORMAT §1), a `ConfigError` for --record and for the
    shortest-path policy, which both need them."""
    if not goals and args.record:
        raise ConfigError("--split", args.split, "a split with goals to --record a run (this one has none, LANGNAV_FORMAT §1; "
                          "the studio, blame and compare judge a run against them): drop --record to write a submission")
    if not goals and args.policy == "shortest":
        raise ConfigError("--policy", args.policy, f"a policy that needs no goal on split {args.split} (it has none, "
                          "LANGNAV_FORMAT §1; the shortest path runs to the goal): lm or random write a submission")


def _record_database(args: argparse.Namespace, dataset: Dataset, instructions: list):
    """The database --record stores the run in, opened after checking that every id fits its
    column: a long id or a bad --db fails before the evaluation, not half way through the write."""
    from storage.id_lengths import check_ids_fit

    check_ids_fit(dataset, args.split, instructions)
    return _open_record_database(args.db)


def _loaded_policy(args: argparse.Namespace, dataset: Dataset):
    """The policy the flags name (an LM loading says so on a terminal), and the sim-to-real note
    on stderr when it applies and the output is not --json."""
    if args.policy == "lm" and sys.stderr.isatty():  # a large model loads for a minute: say what is happening
        print(f"eval: loading the model {args.model or '(default)'}{' + adapter ' + str(args.adapter) if args.adapter else ''}"
              f"{' in ' + args.dtype if args.dtype else ''}", file=sys.stderr)
    policy = make_policy(args.policy, dataset, args.seed, args.model, args.adapter, args.decode, args.dtype, args.threads,
                         args.device)
    from app.identity import sim_to_real_note

    note = sim_to_real_note(policy, args.adapter, dataset)
    if note and not args.json:
        print(note, file=sys.stderr)
    return policy


def _scores(dataset: Dataset, split: str, rollouts: list) -> tuple[dict[str, float], dict[str, Any]]:
    """The rollouts' metrics on a split with goals and their 95 % path-bootstrap intervals."""
    metrics, per_episode = score_rollouts(dataset, split, rollouts)
    return metrics, metric_intervals(per_episode)


def _described(policy) -> dict[str, Any]:
    """The policy's own description (an LM's model, adapter, decode, dtype, device), else its name."""
    return policy.describe() if hasattr(policy, "describe") else {"policy": policy.name}


def _selected_instructions(args: argparse.Namespace, dataset: Dataset) -> list:
    """The split's (episode, instruction index) pairs in ``--scans`` (all scans when empty), the
    first ``--limit`` of them (`first_instructions`: a limit past them says so); a `ConfigError`
    names the flag when none are left."""
    instructions = dataset.instructions(args.split)
    scans = scans_option(dataset, args.scans, "--scans")
    if scans:
        instructions = [(e, k) for e, k in instructions if e.scan in scans]
    narrowed_by = " in --scans" if scans else ""
    require_instructions(args.split, instructions, dataset, narrowed_by)
    return first_instructions(instructions, args.limit, args.split, narrowed_by, prefix="eval: ")


def _summary_text(args: argparse.Namespace, policy, payload: dict[str, Any], captions, options) -> str:
    """What `eval` prints without --json: the policy (an LM's model and adapter), split and
    prompt layout, the metrics table (or why there is none), the reading summary, and what
    was written and stored."""
    model = getattr(policy, "model_dir", None)  # an LM: name its model, the shipped one's path included
    text = (f"{policy.name}{f' {model}' if model else ''}{f' + adapter {args.adapter}' if args.adapter else ''} on {args.split}"
            + (f" ({len(captions.overrides)} corrupted captions restored)" if captions else ""))
    if args.policy == "lm" or options.object_details:  # what the model read; a baseline's default says nothing
        text += f", object details {'on' if options.object_details else 'off'} ({payload['prompt_options_from']})"
    metrics = payload["metrics"]
    text += f"\n{metrics_table(metrics, payload['intervals']) if payload['has_goals'] else _no_metrics(args)}"
    text += reading_text(payload["reading"])
    text += (f"\nwrote {args.out}" if args.out else "") + (f"\nstored as run {payload['run']}" if payload["run"] else "")
    return text


def _no_metrics(args: argparse.Namespace) -> str:
    """What eval prints instead of metrics on a split without goals."""
    return (f"no metrics: {args.split} has no goals (LANGNAV_FORMAT §1); the results file holds the trajectories "
            "for a leaderboard submission" + ("" if args.out else " (write it with --out FILE)"))


def _true_captions(dataset, instructions):
    """The instructions' houses with their ledger corruptions restored (`core.counterfactual.true_captions`)."""
    from core.counterfactual.ledger_truth import true_captions

    return true_captions(dataset, {e.scan for e, _ in instructions})


def _open_record_database(url: str | None):
    """The ``--record`` database, opened (and migrated) and checked writable before any model work."""
    from app.databases import open_db
    from storage.database import is_in_memory

    if url is not None and is_in_memory(url.strip()):
        raise ConfigError("--db", url, "a database file or server to --record into (an in-memory database is gone when "
                          "this command exits)")
    database = open_db(url)
    try:
        database.check_writable()
    except Exception:
        database.close()
        raise
    return database


def _check_out_writable(out: Path, overwrite: bool = False) -> None:
    """`ConfigError` naming ``--out`` before the evaluation when its folder cannot take the file, or
    when it names an existing file and ``overwrite`` is not given (an earlier run's results)."""
    if out.expanduser().exists() and not overwrite:
        raise ConfigError("--out", str(out), "a new file (it exists: an earlier results file? pass --overwrite to replace it)")
    folder = out.expanduser().absolute().parent
    existing = next(f for f in (folder, *folder.parents) if f.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ConfigError("--out", str(out), f"a results file this user can write ({existing} is not a writable folder"
                          + (" or the file is read-only)" if out.exists() else ")"))


def reading_summary(rollouts) -> dict[str, int]:
    """How the model's answers read over a run: ``decisions``, ``unmatched`` greedy answers (no
    offered caption; executed as stops, LANGNAV_FORMAT §7, where the greedy reading drives the agent:
    ``unmatched_drove``; a score-decoded run moves by its scores) and ``truncated`` prompts (longer than
    the model's context; their oldest history tokens were dropped). Zero for a baseline."""
    steps = [s.details for r in rollouts for s in r.steps]
    return {"decisions": len(steps), "unmatched": sum(d.get("greedy_kind") == "unmatched" for d in steps),
            "unmatched_drove": sum(d.get("greedy_kind") == "unmatched" and d.get("mode") != "score" for d in steps),
            "truncated": sum((d.get("truncated_tokens") or 0) > 0 for d in steps),
            "truncated_tokens_max": max((d.get("truncated_tokens") or 0 for d in steps), default=0)}


def reading_text(reading: dict[str, int]) -> str:
    """The lines `eval` prints about unmatched answers and cut prompts ("" when there were none)."""
    lines = ""
    if reading["unmatched"]:
        executed = ("executed as Stop, LANGNAV_FORMAT §7" if reading["unmatched_drove"] == reading["unmatched"] else
                    "not used: this run decides by the scored reading; under --decode greedy they would be stops"
                    if not reading["unmatched_drove"] else f"{reading['unmatched_drove']} of them executed as Stop")
        lines += (f"\nunmatched: {reading['unmatched']} of {reading['decisions']} greedy answers matched no offered caption "
                  f"({executed})")
    if reading["truncated"]:
        lines += (f"\nwarning: {reading['truncated']} of {reading['decisions']} prompts were longer than the model's context: "
                  f"their oldest history tokens were dropped (up to {reading['truncated_tokens_max']} tokens)")
    return lines


def _record(args: argparse.Namespace, database, dataset, policy, rollouts, metrics, captions, options) -> int:
    """Store the run with `storage.runs.record_run` and close ``database``; returns the run's id."""
    from app.identity import policy_identity
    from storage.evaluated import dtype_config
    from storage.runs import record_run

    decode = getattr(policy, "decode", None) or args.decode or "greedy"
    config = {"source": "eval", "limit": args.limit, "scans": args.scans, "max_steps": args.max_steps, "seed": args.seed,
              "true_captions": args.true_captions, **dtype_config(policy)}
    try:
        return record_run(database, dataset, policy_identity(policy, args.adapter, args.seed),
                          args.split, decode, rollouts, metrics, captions=captions, options=options, config=config)
    finally:
        database.close()  # its connections released now (a SQLite file's write-ahead log folded back in)
