"""``langnav loop``: accepted corrections → LoRA finetune → re-evaluate → compare (A vs B).

1. export the correction set (`storage.export.export_set`: submitted + accepted items) to
   ``OUT/export`` — its ``train.jsonl`` holds teacher demonstrations rebuilt with the corrected
   captions;
2. train a LoRA adapter on it over run A's model, loaded in its precision (`core.training.recipe.train_from_records`)
   into ``OUT/adapter`` (run A made with an adapter: that adapter, trained further; its folders
   where they are now, ``--model`` / ``--adapter``, holding run A's weights: `app.loop_model`) — with
   ``--replay N``, on the corrected records plus N teacher demonstrations of other
   training-split instructions (the export's ``replay.jsonl``) so the finetune rehearses what
   the model already did rather than only the corrected paths;
3. re-evaluate run A's instructions with base + adapter and store run B — every arm as run A was
   made: its decode mode, prompt layout, step cap (``eval --max-steps``) and captions (`app.loop_captions`);
4. compare A vs B (sorted by difference); with ``--corrected-captions``, also run A's
   instructions read through the set's accepted corrections — what a fixed captioner would show —
   with run A's model (run C) and with the adapter (run D), each compared with A; with
   ``--disjoint-split``, evaluate run A's model and the adapter on that split too (first
   ``--limit`` instructions), store both runs and compare them.

With ``--allow-eval-splits`` the demonstrations may come from evaluation splits: then the same-split
figure measures training on those very paths, and only the disjoint split is held out.
"""

from __future__ import annotations

import argparse
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.data import require_empty_dir
from app.databases import open_db
from app.errors import settings_as_flags
from app.export_notes import PROBES_ONLY, probes_only
from app.identity import policy_identity
from app.loop_captions import arm_captions, arm_config, captions_read, check_run_captions
from app.loop_model import add_model_arguments, located_source
from app.model_settings import DECIDING_THREADS, add_device_argument, add_threads_argument
from app.output import DecisionReporter, emit, progress, training_reporter
from core.errors import ConfigError, LangNavError, first_few
from core.eval import MAX_STEPS, run_rollouts, score_rollouts
from core.eval.significance import SCOPE_NOTE, PairedDifference, path_of
from core.policy.device import check_device
from core.training.demonstrations import read_demos
from core.training.trainer import TrainConfig
from core.world import Dataset
from storage import RunSource, accepted_overlay, check_run_dataset, record_run, run_source, set_items
from storage.browse import compare_stored_runs, run_episodes
from storage.corrections import items_datasets
from storage.evaluated import dtype_config, limit_config
from storage.export import export_set


#: the LoRA rank of the adapter the loop trains over a model run without one
DEFAULT_RANK = 8


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("loop", help="corrections -> LoRA finetune -> re-evaluate -> compare with the original run")
    parser.add_argument("--set", dest="set_name", required=True, help="correction set to learn from (submitted + accepted items)")
    parser.add_argument("--run", type=int, required=True, help="run A: the model (and adapter) and split to re-evaluate")
    parser.add_argument("--out", type=Path, required=True, help="directory for the export and the adapter (must be new or empty)")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--data", default=None, help="run A's dataset directory, if it moved")
    add_model_arguments(parser)
    parser.add_argument("--lora", type=int, default=None, metavar="RANK",
                        help=f"LoRA rank of the new adapter (default {DEFAULT_RANK}); a run made with an adapter trains "
                             "that adapter further, at its own rank")
    parser.add_argument("--epochs", type=float, default=2.0, help="passes over the corrected demonstrations (default 2)")
    parser.add_argument("--lr", type=float, default=1e-3, help="learning rate (default 0.001)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop training after this many minutes")
    add_threads_argument(parser, "while training and evaluating (default: training on 1, as train; evaluating as eval does: "
                                 f"{DECIDING_THREADS})")
    add_device_argument(parser, "trains and decides")
    parser.add_argument("--replay", type=int, default=0, metavar="N",
                        help="also train on N teacher demonstrations of other training-split instructions (rehearsal; default 0)")
    parser.add_argument("--corrected-captions", action="store_true",
                        help="also re-evaluate run A's instructions on the corrected captions (a fixed captioner): "
                             "run A's model and the new adapter")
    parser.add_argument("--allow-eval-splits", action="store_true", help="let the demonstrations come from val/test splits")
    parser.add_argument("--disjoint-split", default=None, help="also compare run A's model vs the new adapter on this split")
    parser.add_argument("--limit", type=int, default=None, help="--disjoint-split: only its first N instructions")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


class _Models:
    """The models the loop's arms evaluate — run A's (its base, + its adapter if any) and its base +
    the new adapter —, each loaded once per loop: `policy` hands out a policy over the loaded weights
    with a new engine (`LMPolicy.fresh`), so each arm decides exactly as over a freshly loaded model."""

    def __init__(self, source: RunSource, threads: int | None = None, device: str | None = None):
        self.source, self.threads, self.device, self._loaded = source, threads, device, {}

    def policy(self, adapter: str | None) -> Any:
        """Run A's base + ``adapter`` (None: none) as run A decoded, in its precision, loaded on
        first use, on ``threads`` CPU threads (None: `core.policy.lm.set_threads`' choice), on
        ``device`` (None: the CPU)."""
        from core.policy.lm import load_lm_policy

        if adapter not in self._loaded:
            self._loaded[adapter] = load_lm_policy(self.source.model_path, adapter, decode=self.source.decode,
                                                   threads=self.threads, dtype=self.source.dtype(),
                                                   device=self.device)
        return self._loaded[adapter].fresh()


def _evaluate(db, dataset: Dataset, split: str, instructions, models: _Models, adapter: str | None, label: str,
              correction_set: str | None = None, trained_paths: int = 0, like: dict[str, Any] | None = None) -> int:
    """Evaluate run A's model (+ ``adapter``) as run A was made (decode mode, prompt layout, step
    cap: `RunSource.max_steps`, kept as ``max_steps``, so an arm of a run A of ``eval --max-steps 5``
    is no default-cap run, nor found as one) on the captions run A read (`app.loop_captions.arm_captions`:
    the dataset's, or ``eval --true-captions``' over these instructions) with, given ``correction_set``,
    its accepted corrections on top (kept as ``true_captions`` / ``correction_set``); store
    it, its config saying which arm it is (``loop``), for an adapter how many of the
    paths it walks it was trained on (``trained_on_split``: not a held-out result there) and, for an arm
    on the dataset's own captions of a split's first N instructions, that ``limit`` (preferring
    ``like``'s, `storage.evaluated.limit_config`), so that the studio opening that model finds
    this run (`storage.evaluated.find_run`) instead of evaluating it again."""
    source, policy = models.source, models.policy(adapter)
    options, max_steps = source.options(), source.max_steps()
    captions = arm_captions(dataset, source, instructions)
    if correction_set:
        captions = accepted_overlay(db, dataset, captions, set_names=[correction_set])
    with progress(len(instructions), label) as bar:
        rollouts = run_rollouts(dataset, instructions, policy, captions, max_steps=max_steps, options=options,
                                on_done=lambda _: bar.update(), on_step=DecisionReporter(bar))
    metrics, _ = score_rollouts(dataset, split, rollouts)
    identity = policy_identity(policy, Path(adapter) if adapter else None)
    config: dict[str, Any] = {"loop": label, "max_steps": max_steps, **arm_config(source, correction_set), **dtype_config(policy),
                              **({"trained_on_split": trained_paths} if adapter and trained_paths else {})}
    if captions is None:  # an arm that read other captions (corrected, true): never a plain run of its model
        config |= limit_config(dataset, split, [r.instr_id for r in rollouts], like)
    return record_run(db, dataset, identity, split, source.decode, rollouts, metrics, captions=captions, options=options,
                      config=config)


def trained_paths_on(records, split: str, instructions) -> int:
    """How many of the paths of ``instructions`` (the (episode, index) pairs an arm evaluates on
    ``split``) the training examples (demonstration records) come from: not held out there. A
    trained path of ``split`` the arm does not walk (past a run A's or ``--limit``'s first N) is
    not counted."""
    compared = {path_of(episode.instr_id(index)) for episode, index in instructions}
    return len({path_of(r.instr_id) for r in records if r.split == split} & compared)


def _caption_arms(db, dataset: Dataset, models: _Models, instructions, adapter: str, set_name: str, run_a: int,
                  trained_paths: int = 0) -> dict[str, Any]:
    """Run A's instructions read through the set's accepted corrections on top of what run A read
    (what a fixed captioner would show): run A's model (run C) and the new adapter (run D), each
    compared with run A."""
    source = models.source
    run_c = _evaluate(db, dataset, source.split, instructions, models, source.adapter or None, "captions fixed", set_name)
    run_d = _evaluate(db, dataset, source.split, instructions, models, adapter, "captions fixed + adapter", set_name,
                      trained_paths)
    return {"corrected_captions_runs": [run_c, run_d],
            "captions_fixed": compare_stored_runs(db, run_a, run_c)[0].as_dict(10),
            "captions_fixed_adapter": compare_stored_runs(db, run_a, run_d)[0].as_dict(10)}


def _disjoint_arm(db, dataset: Dataset, split: str, instructions, models: _Models, adapter: str, trained_paths: int = 0,
                  like: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run A's model vs the new adapter on another split (both stored); ``trained_paths`` says
    how many of its paths the training examples came from all the same (0 for a held-out split);
    ``like`` holds the ``limit`` its instructions were cut to (`_evaluate`). Run A's model's arm is
    labelled "base disjoint", or "base + run N's adapter disjoint" when run A was made with one."""
    source = models.source
    model = f"base + run {source.run_id}'s adapter" if source.adapter else "base"
    base = _evaluate(db, dataset, split, instructions, models, source.adapter or None, f"{model} disjoint", like=like)
    tuned = _evaluate(db, dataset, split, instructions, models, adapter, "loop disjoint", trained_paths=trained_paths, like=like)
    return {"disjoint_runs": [base, tuned], "disjoint": compare_stored_runs(db, base, tuned)[0].as_dict(10)}


def _export(db, args: argparse.Namespace, dataset: Dataset, source: RunSource) -> tuple[dict[str, Any], list, list]:
    """Export the set into ``OUT/export``: (manifest, corrected records, replay records). Refuses a
    set with nothing accepted or with corrections of another dataset than run A's (before
    writing anything) and one whose corrections feed no record."""
    accepted = set_items(db, args.set_name, ["submitted"], ["accepted"])
    if not accepted:
        raise LangNavError(f"correction set {args.set_name!r} has no submitted and accepted items to learn from "
                           "(submit the set and accept its items in the studio's Corrections view)")
    check_set_dataset(db, args.set_name, accepted, source)
    manifest = export_set(db, args.set_name, args.out / "export", allow_eval_splits=args.allow_eval_splits, data=dataset,
                          replay=args.replay, options=source.options())
    if not manifest["counts"]["train_examples"]:
        shutil.rmtree(args.out / "export")  # nothing to learn from: leave --out as it was, so a retry can use it
        if probes_only(manifest):
            raise LangNavError(f"correction set {args.set_name!r} gives no training examples: {PROBES_ONLY}")
        hint = "" if args.allow_eval_splits else "; pass --allow-eval-splits to use val/test paths"
        raise LangNavError(f"correction set {args.set_name!r} gives no training examples (its corrected views lie on no path of "
                           f"the splits {manifest['filters']['train_splits']}){hint}")
    records = read_demos(args.out / "export" / "train.jsonl")
    replayed = read_demos(args.out / "export" / "replay.jsonl") if manifest["counts"]["replay_examples"] else []
    return manifest, records, replayed


def check_set_dataset(db, set_name: str, accepted: list, source: RunSource) -> None:
    """A `LangNavError` when any of the set's ``accepted`` items corrects a view of another
    dataset than run A's: the loop would train on that dataset's paths and evaluate run A's,
    and call what it measured the corrections' effect (and a result on trained paths)."""
    others = {fingerprint: path for fingerprint, path in items_datasets(db, accepted).items()
              if fingerprint != source.dataset_fingerprint}
    if others:
        raise LangNavError(f"correction set {set_name!r} corrects views of {first_few(sorted(others.values()))}, not of run "
                           f"{source.run_id}'s dataset ({source.dataset_path}): the loop trains on the set's paths and "
                           "re-evaluates the run's, so both must be one dataset's; correct that dataset's views in a set of "
                           "their own, or loop over a run made on the set's dataset")


def _train_config(config: TrainConfig, args: argparse.Namespace, source: RunSource) -> TrainConfig:
    """The finetune over run A's model, its base loaded as run A had it (`RunSource.dtype`; a run
    stored without one: as saved): a new LoRA of ``--lora``'s rank, or, when run A was made
    with an adapter, that adapter trained further (so every arm keeps it: a new adapter over the
    bare base would drop it, mixing that loss with the corrections' effect)."""
    dtype = source.dtype() or "auto"
    if not source.adapter:
        return replace(config, base=source.model_path, dtype=dtype)
    if args.lora is not None:
        raise ConfigError("--lora", args.lora, f"no rank for run {args.run}: it was made with adapter {source.adapter}, "
                                               "which the loop trains further at its own rank")
    return replace(config, base=source.model_path, adapter=source.adapter, lora_rank=None, dtype=dtype)


def run(args: argparse.Namespace) -> int:
    from core.training.recipe import train_from_records

    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", args.limit, "a positive number of instructions")
    args.out = args.out.expanduser().resolve()  # the runs store the adapter's path: absolute, valid from anywhere
    require_empty_dir(args.out, "--out", "the loop writes export/ and adapter/ into it")
    with settings_as_flags():  # validated before any work
        config = TrainConfig(epochs=args.epochs, lr=args.lr, base="?", lora_rank=args.lora or DEFAULT_RANK, val_fraction=0.0,
                             max_minutes=args.max_minutes, threads=TrainConfig.threads if args.threads is None else args.threads,
                             device=check_device(args.device))
    db = open_db(args.db, must_exist=True)
    created_out = not args.out.exists()
    try:
        source = run_source(db, args.run)
        dataset = Dataset(args.data or source.dataset_path)
        check_run_dataset(db, args.run, dataset)
        source = located_source(source, args)  # its model where it is now (--model, --adapter), the run's weights
        check_run_captions(dataset, source)
        config = _train_config(config, args, source)
        if args.disjoint_split == source.split:
            raise ConfigError("--disjoint-split", args.disjoint_split, f"a split other than run {args.run}'s ({source.split})")
        disjoint = dataset.instructions(args.disjoint_split)[: args.limit] if args.disjoint_split else []
        manifest, records, replayed = _export(db, args, dataset, source)
        with progress(1, "loop: LoRA") as bar:
            trained = train_from_records([*records, *replayed], args.out / "adapter", config,
                                         progress=training_reporter(bar),
                                         data={"correction_set": args.set_name, "corrected_records": len(records),
                                               "replay_records": len(replayed), "objects": source.options().object_details})
        adapter = str(args.out / "adapter")
        instructions = [dataset.episode(source.split, e.instr_id) for e in run_episodes(db, args.run)]
        paths_on = {split: trained_paths_on([*records, *replayed], split, walked)
                    for split, walked in ((source.split, instructions), (args.disjoint_split, disjoint)) if split}
        models = _Models(source, args.threads, args.device)  # each model loaded once, for every arm that evaluates it
        run_b = _evaluate(db, dataset, source.split, instructions, models, adapter, f"loop {source.split}",
                          trained_paths=paths_on[source.split], like=source.config)
        result: dict[str, Any] = {"set": args.set_name, "train_examples": len(records), "adapter": adapter,
                                  "trained_further": source.adapter or None,
                                  "train_steps": trained["training"]["steps"], "trained_paths_on": paths_on,
                                  "train_planned_steps": trained["training"]["planned_steps"],
                                  "stopped_early": trained["training"]["stopped_early"], "max_minutes": args.max_minutes,
                                  "replay_examples": len(replayed), "replay_requested": args.replay,
                                  "replay_splits": manifest["filters"]["replay"]["splits"],
                                  "train_metrics": trained.get("metrics"), "run_a": args.run, "run_b": run_b,
                                  "max_steps": source.max_steps(), "captions": captions_read(source),
                                  **_coverage(dataset, source, instructions),
                                  "same_split": compare_stored_runs(db, args.run, run_b)[0].as_dict(10)}
        if args.corrected_captions:
            result |= _caption_arms(db, dataset, models, instructions, adapter, args.set_name, args.run,
                                    paths_on[source.split])
        if disjoint:
            result |= _disjoint_arm(db, dataset, args.disjoint_split, disjoint, models, adapter,
                                    paths_on[args.disjoint_split], {"limit": args.limit})
    except LangNavError:
        if created_out and args.out.is_dir() and not any(args.out.iterdir()):
            args.out.rmdir()  # a refused loop leaves no empty --out behind
        raise
    finally:
        db.close()
    emit(result, args.json, summary_text(result, source.split, args.disjoint_split))
    return 0


def comparison_line(label: str, c: dict[str, Any]) -> str:
    """One comparison (`RunComparison.as_dict`) as a line: SR with its paired test, SPL, and how
    many episodes improved and worsened."""
    sr = PairedDifference.from_dict(c["significance"]["sr"])
    return (f"  {label}: SR {100 * c['means_a']['sr']:.1f} -> {100 * c['means_b']['sr']:.1f} "
            f"({sr.describe(100, 1)}), SPL {100 * c['means_a']['spl']:.1f} -> {100 * c['means_b']['spl']:.1f}; "
            f"{c['improved']} improved, {c['worsened']} worsened of {c['shared']}")


def summary_text(result: dict[str, Any], split: str, disjoint: str | None) -> str:
    """What `langnav loop` prints without --json: one comparison line per evaluated arm, then
    what the paired tests do not cover."""
    replay, true = _replay_text(result), result.get("captions") == "true"
    read = ", true captions" if true else ""
    steps = f", {result['train_steps']} optimizer step(s)" if "train_steps" in result else ""
    lines = [f"loop on set {result['set']!r}: {result['train_examples']} training example(s){replay}{steps}, "
             f"adapter {result['adapter']}{_further_text(result)}",
             comparison_line(f"run {result['run_a']} vs run {result['run_b']} ({split}{read})", result["same_split"])]
    if "captions_fixed" in result:
        c, d = result["corrected_captions_runs"]
        fixed = f"{'true + ' if true else ''}corrected captions"
        lines += [comparison_line(f"run {result['run_a']} vs run {c} ({split}, {fixed}, run {result['run_a']}'s model)", result["captions_fixed"]),
                  comparison_line(f"run {result['run_a']} vs run {d} ({split}, {fixed} + adapter)",
                                  result["captions_fixed_adapter"])]
    if disjoint and "disjoint" in result:
        a, b = result["disjoint_runs"]
        lines.append(comparison_line(f"run {a} vs run {b} ({disjoint}, disjoint{read})", result["disjoint"]))
    lines += [f"  ({SCOPE_NOTE}; the adapter is one training run)", *_made_like_text(result), *_coverage_text(result, split)]
    return "\n".join(lines + loop_warnings(result, split, disjoint))


#: fewer optimizer steps than this and a LoRA adapter has barely left its zero start
FEW_STEPS = 20


def loop_warnings(result: dict[str, Any], split: str, disjoint: str | None) -> list[str]:
    """What would make the loop's comparisons misleading: an adapter trained on the evaluated
    split's own paths (not a held-out result), one whose training ``--max-minutes`` stopped before
    its planned steps, or one trained for too few steps to move."""
    warnings = []
    for name in (split, disjoint):
        paths = result.get("trained_paths_on", {}).get(name) if name else 0
        if paths:
            if name == disjoint:
                hint = "choose a --disjoint-split whose paths the corrections do not touch"
            elif disjoint and not result.get("trained_paths_on", {}).get(disjoint):
                hint = f"the {disjoint} comparison (--disjoint-split) is the held-out one"
            else:
                hint = "compare on another split with --disjoint-split"
            warnings.append(f"warning: the adapter was trained on {paths} path(s) of {name}, the split compared on: "
                            f"its gains there are not held-out results ({hint})")
    steps = result.get("train_steps")
    if result.get("stopped_early"):
        warnings.append(f"warning: training stopped at --max-minutes {result.get('max_minutes')} after {steps} of "
                        f"{result.get('train_planned_steps')} planned optimizer step(s): the adapter is not what the loop "
                        "was asked to train; raise --max-minutes")
    elif steps is not None and steps < FEW_STEPS:
        warnings.append(f"warning: only {steps} optimizer step(s): the adapter has barely moved from where it started, "
                        "so the comparisons say little; raise --epochs")
    return warnings


def _coverage(dataset: Dataset, source: RunSource, instructions: list) -> dict[str, Any]:
    """How much of its split run A's comparisons cover: ``episodes_compared`` (run A's episodes, what
    every arm on its split re-evaluates), ``split_episodes`` (the split's) and ``run_a_imported``
    (an imported run keeps only its records' episodes, `storage.ingest`)."""
    return {"episodes_compared": len(instructions), "split_episodes": len(dataset.instructions(source.split)),
            "run_a_imported": "imported_from" in (source.config or {})}


def _coverage_text(result: dict[str, Any], split: str) -> list[str]:
    """The line saying the comparisons on run A's split cover only part of it (none: all of it, or
    a result stored before langnav counted it)."""
    compared, total = result.get("episodes_compared"), result.get("split_episodes")
    if compared is None or total is None or compared >= total:
        return []
    why = ("an imported run keeps only its records' episodes" if result.get("run_a_imported")
           else f"run {result['run_a']} holds only those (eval --limit or --scans)")
    return [f"  (every {split} comparison covers run {result['run_a']}'s {compared} of the {total} episodes of {split}: "
            f"{why}; not a result on the whole split)"]


def _made_like_text(result: dict[str, Any]) -> list[str]:
    """The line saying how run A was made, and so every arm (a step cap other than the default,
    true captions); none for a run A of the defaults."""
    steps, made = result.get("max_steps", MAX_STEPS), []
    if steps != MAX_STEPS:
        made.append(f"at most {steps} steps per episode")
    if result.get("captions") == "true":
        made.append("on true captions (eval --true-captions: every caption the ledger marks as corrupted restored; "
                    "the corrected-captions arms apply the set's corrections on top)")
    return [f"  (every arm evaluated as run {result['run_a']} was made: {', '.join(made)})"] if made else []


def _further_text(result: dict[str, Any]) -> str:
    """`` (run A's adapter …, trained further)`` when the loop continued run A's adapter."""
    further = result.get("trained_further")
    return f" (run {result['run_a']}'s adapter {further}, trained further)" if further else ""


def _replay_text(result: dict[str, Any]) -> str:
    """`` + N replayed`` and, when fewer than asked, why."""
    asked, got = result["replay_requested"], result["replay_examples"]
    if not asked:
        return ""
    if not result["replay_splits"]:
        return f" + 0 replayed (asked {asked}: the dataset has no training split to replay from)"
    return f" + {got} replayed" + (f" (of {asked} asked: the training splits hold no more)" if got < asked else "")
