"""Which failures of a run one true caption fixes: the search behind studio-rerun.png's episode.

    LANGNAV_HOME=... .venv/bin/python bench/restore_probes.py --run 1 [--threads 1]

On a run of a generated world (one with the world's ledger), at the first wrong step of every
failure that the decider, re-run unedited, gets wrong again, each view the ledger marks as
corrupted is shown with its true caption, as a probe of that step alone (`redecide` with
``probes=``: the studio's default edit scope); where that alone makes the decider take the
teacher's choice, the episode is re-rolled out from the step under the probe (`rerollout_from`,
as the studio's "re-run from here"). Prints one JSON line per such fix (episode, step, candidates,
old and true caption, p(teacher) before/after, NE before/after in metres, success), re-rollouts
that succeed first, then by the gain in p(teacher).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.databases import open_db  # noqa: E402
from app.run_inputs import load_policy, open_run  # noqa: E402
from core.counterfactual import truth_for  # noqa: E402
from core.counterfactual.blame import failed_at_step  # noqa: E402
from core.counterfactual.context import step_context  # noqa: E402
from core.counterfactual.decisions import option_probability  # noqa: E402
from core.counterfactual.redecision import redecide, rerollout_from  # noqa: E402
from core.counterfactual.truth import shown_corruption  # noqa: E402


def fixes_of(inputs, policy, truth, rollout) -> list[dict]:
    """The one-view true-caption probes that fix ``rollout``'s first wrong step, with their re-rollouts."""
    episode, k = inputs.dataset.episode(inputs.split, rollout.instr_id)
    step = failed_at_step(inputs.dataset, episode, rollout)
    if step is None:
        return []
    ctx = step_context(inputs.dataset, episode, k, rollout, step, inputs.captions, inputs.options,
                       inputs.source.max_steps())
    before = policy.decide(ctx.prompt, ctx.panorama)
    if before.choice != ctx.recorded_choice or before.choice == ctx.teacher_choice:
        return []
    rows = []
    for key in ctx.view_keys():
        wrong = shown_corruption(truth, key, ctx.caption_text(key))
        if wrong is None:
            continue
        probe = {key: wrong.true_text}
        after = redecide(policy, ctx, {}, "decision", before=before, probes=probe).after
        if after.choice != ctx.teacher_choice:
            continue
        again = rerollout_from(ctx, policy, probes=probe)
        rows.append({"episode": rollout.instr_id, "step": step, "candidates": ctx.candidates_of(key), "kind": wrong.kind,
                     "old": wrong.corrupted_text, "true": wrong.true_text, "choice": before.choice,
                     "teacher": ctx.teacher_choice,
                     "p_teacher": [round(option_probability(d, ctx.teacher_choice), 4) for d in (before, after)],
                     "ne": [round(again.original_metrics.ne, 2), round(again.metrics.ne, 2)], "success": again.success})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=int, default=1)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    run_args = argparse.Namespace(run=args.run, data=None, model=None, adapter=None, dtype=None, threads=args.threads,
                                  device=None, limit=None)
    db = open_db(None, must_exist=True)
    try:
        inputs = open_run(db, run_args, need_failures=True)
    finally:
        db.close()
    truth = truth_for(inputs.dataset)
    if truth is None:
        raise SystemExit(f"run {args.run}'s dataset {inputs.dataset.root} has no ledger/: no true captions to restore")
    policy = load_policy(inputs.source, run_args)
    rows = [row for r in inputs.failures() for row in fixes_of(inputs, policy, truth, r)]
    for row in sorted(rows, key=lambda r: (not r["success"], r["p_teacher"][0] - r["p_teacher"][1])):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
