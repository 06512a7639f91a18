"""``langnav sweep``: apply a rule set to every caption of a stored run; flips and metric changes per slice."""

from __future__ import annotations

import argparse
from typing import Any, Mapping

from app.databases import open_db
from app.output import emit, progress
from app.run_inputs import add_run_arguments, load_policy, open_run, parse_rule_arguments, redecision_config
from core.counterfactual import sweep_run
from core.counterfactual.rules import RuleError
from storage import record_sweep


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sweep", help="apply caption rewrite rules to a whole run: flips and metric changes per slice")
    add_run_arguments(parser)
    parser.add_argument("--no-rerollout", action="store_true", help="only count flipped decisions (no new rollouts)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rules = parse_rule_arguments(args)
    if not rules:
        given = f"{args.rules} holds no rule and no --rule was given" if args.rules is not None else "no --rule or --rules given"
        raise RuleError(f"{given}: a sweep needs at least one rule, e.g. --rule 'hallway -> staircase', "
                        "--rule drop-details or --rules FILE (one rule per line)")
    db = open_db(args.db, must_exist=True)
    try:
        inputs = open_run(db, args)
        policy = load_policy(inputs.source, args)
        rollouts = inputs.rollouts[: args.limit]
        with progress(len(rollouts), f"sweep run {args.run}") as bar:
            report = sweep_run(inputs.dataset, inputs.split, rollouts, policy, rules,
                               None if args.no_rerollout else policy, inputs.captions, inputs.options,
                               on_done=lambda _: bar.update(), max_steps=inputs.source.max_steps())
        data = report.as_dict()
        config = {**redecision_config(args, inputs.source, policy), "rerollout": not args.no_rerollout}
        sweep_id = record_sweep(db, args.run, data["rules"], data["slices"], data["episodes"], config)
    finally:
        db.close()
    emit({"run": args.run, "sweep": sweep_id, "rules": data["rules"], "slices": data["slices"], "config": config}, args.json,
         slices_text(args.run, sweep_id, data["rules"], data["slices"]))
    return 0


def slices_text(run: int, sweep_id: int, rules: list[str], slices: Mapping[str, Mapping[str, Any]]) -> str:
    """One line per slice: episodes, flipped decisions, SR/SPL before → after; a note when the
    rules changed no decision's prompt (a slice stored before sweeps counted ``changed`` has none)."""
    lines = [f"sweep {sweep_id} of run {run} with rules: {'; '.join(rules)}",
             f"{'slice':<28} {'episodes':>8} {'flips':>11} {'SR before':>9} {'SR after':>9} {'SPL Δ':>7}"]
    for label, s in slices.items():
        before, after = s["before"], s.get("after")
        rate = f"{s['flips']}/{s['decisions']}"
        sr_after = f"{100 * after['sr']:.1f}" if after else "-"
        spl = f"{100 * s['change']['spl']:+.1f}" if after else "-"
        lines.append(f"{label:<28} {s['episodes']:>8} {rate:>11} {100 * before.get('sr', 0):>9.1f} {sr_after:>9} {spl:>7}")
    every = slices.get("all", {})
    if every.get("changed") == 0 and every.get("decisions"):
        lines.append(f"note: the rules changed none of the {every['decisions']} recorded decisions' prompts (they match no "
                     "caption these episodes read; a rule matches whole words, in any case), so nothing could flip")
    return "\n".join(lines)
