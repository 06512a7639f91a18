"""``langnav blame``: caption blame over every failure of a stored run; results stored."""

from __future__ import annotations

import argparse
from typing import Any, Mapping

from app.errors import check_name_option
from app.databases import open_db
from app.output import emit, progress
from app.run_inputs import add_run_arguments, load_policy, open_run, parse_rule_arguments, redecision_config
from core.counterfactual import EDIT_KINDS, NEUTRAL_CAPTION, blame_run, truth_for
from core.counterfactual.truth import shown_corruption
from core.errors import ConfigError
from storage import get_edit, propose_fixes, record_blame
from storage.blames import ProposedFix
from storage.browse import set_names


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("blame", help="blame captions for every failure of a run (occlusion, flip search, re-rollout)")
    add_run_arguments(parser, limited="failed episodes")
    parser.add_argument("--kinds", default=",".join(EDIT_KINDS),
                        help=f"edit kinds the flip search tries, comma-separated (default {','.join(EDIT_KINDS)})")
    parser.add_argument("--neutral", default=NEUTRAL_CAPTION, help=f"the neutral caption (default {NEUTRAL_CAPTION!r})")
    parser.add_argument("--propose", default=None, metavar="SET",
                        help="record each failure's best fix that can be a caption correction (restore, rule or rewrite; "
                             "not swap or neutralise) as a correction edit, as a draft item of correction set SET")
    parser.add_argument("--author", default="langnav-blame", help="--propose: author of the proposed edits")
    parser.set_defaults(func=run)


def _kinds(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    unknown = sorted(set(kinds) - set(EDIT_KINDS))
    if not kinds or unknown:
        raise ConfigError("--kinds", text, f"a comma-separated subset of {','.join(EDIT_KINDS)}")
    return kinds


def run(args: argparse.Namespace) -> int:
    rules = parse_rule_arguments(args)
    kinds = _kinds(args.kinds)
    if args.propose is not None:  # before the blame's work, as the flags typed
        check_name_option("--propose", args.propose)
        check_name_option("--author", args.author)
    db = open_db(args.db, must_exist=True)
    try:
        inputs = open_run(db, args, need_failures=True)
        policy = load_policy(inputs.source, args)
        failures = inputs.failures()
        with progress(len(failures[: args.limit]), f"blame run {args.run}") as bar:
            truth = truth_for(inputs.dataset)
            report = blame_run(inputs.dataset, inputs.split, failures, policy, policy, truth,
                               rules, inputs.captions, inputs.options, limit=args.limit, kinds=kinds, neutral=args.neutral,
                               on_done=lambda _: bar.update(), max_steps=inputs.source.max_steps())
        summary = report.summary()
        config = {"rules": [r.text for r in rules], "kinds": kinds, "neutral": args.neutral,
                  **redecision_config(args, inputs.source, policy)}
        episodes = [b.as_dict() for b in report.blames]
        report_id = record_blame(db, args.run, summary, episodes, config)
        fixes = _fixes(report.blames)
        merges = proposal_merges(fixes, report.blames)
        proposed = (propose_fixes(db, inputs.dataset, fixes, args.propose, args.author, run_id=args.run)
                    if args.propose else [])
        events = [get_edit(db, edit_id) for edit_id in proposed]
        set_exists = bool(args.propose) and args.propose in set_names(db)
    finally:
        db.close()
    payload = {"run": args.run, "report": report_id, "summary": summary, "skipped": report.skipped, "proposed": proposed,
               "config": config, "episodes": episodes}
    text = summary_text(args.run, report_id, summary)
    if args.propose:
        payload["proposal"] = merges
        text += "\n" + proposal_text(args.propose, events, len({fix.key for fix in fixes}), set_exists,
                                      fixable=summary["fixable"])
        text += "".join("\n" + line for line in merge_lines(merges))
        contradicted = _contradicted(truth, {(e.scan, e.viewpoint, e.view): e.old_text for e in events}) if events else None
        if contradicted is not None:
            payload["ledger_contradicts"] = contradicted
            text += f"\n  the world's ledger has {contradicted} of those views reading their true caption (a fix there would be wrong)"
    emit(payload, args.json, text)
    return 0


def proposal_text(set_name: str, events: list[Any], views: int, set_exists: bool = False,
                  fixable: int | None = None) -> str:
    """What ``--propose`` did: the drafts made (how many of them are unverified rewrites), or why
    there are none (``views``: how many views the fixes found touch; ``fixable``: how many
    failures the flip search found any fix for, 0 saying it found none) and what became of the set."""
    if not events:
        if fixable == 0:
            why = "the flip search found no caption edit that flips any blamed failure's first wrong step"
        elif not views:
            why = "no failure's best fix is a caption correction (a swap or a neutral caption is never proposed)"
        else:
            why = f"the {views} view(s) the fixes touch already read the proposed text"
        return f"  proposed no edits: {why}; " + (f"set {set_name!r} is unchanged" if set_exists else f"no set {set_name!r} was made")
    unverified = sum(1 for e in events if (e.reason or "").endswith(UNVERIFIED))
    return (f"  proposed {len(events)} correction edit(s) as drafts in set {set_name!r}"
            + (f"; {unverified} of them are rewrites fitted to the teacher's choice, marked '{UNVERIFIED.strip()}' in "
               "their reason: check each against the view before accepting it" if unverified else ""))


#: marks a proposed fix that only restores no known truth: a rule's or a rewrite's text that flipped
#: the decision to the teacher's, not a caption anyone checked against the view
UNVERIFIED = " (unverified)"


def _fixes(blames) -> list[ProposedFix]:
    """(view, new text, reason, episode, step) of every failure's best fix among those that can be a caption
    correction (`CandidateEdit.is_correction`: a swap or a neutral caption fixes a decision without
    saying what the view shows, so it is never proposed as "this view everywhere"). A fix that is
    not a restored true caption has `UNVERIFIED` at the end of its reason."""
    fixes = []
    for blame in blames:
        best = next((o for o in blame.search.fixes if o.edit.is_correction), None)
        if best is not None:
            checked = "" if best.edit.kind == "restore" else UNVERIFIED
            reason = f"blame {blame.instr_id} step {blame.step}: {best.edit.kind}{checked}"
            fixes += [ProposedFix(key, text, reason, blame.instr_id, blame.step) for key, text in best.edit.overrides]
    return fixes


def proposal_merges(fixes: list[ProposedFix], blames) -> dict[str, Any]:
    """How the failures' fixes (`_fixes`, in run order) become one proposal, where a view gets one
    correction (`storage.propose_fixes` keeps a view's first fix): ``fixes``, the ``views`` they
    touch, ``merged`` (fixes folded into an earlier failure's edit of the same view) and
    ``conflicts``: each view two failures' fixes wanted different texts for, the ``kept`` fix and
    the ``dropped`` ones, each saying whether the kept text fixes its step too (``kept_text_fixes``:
    True/False where the flip search tried that very edit there, None where it did not)."""
    by_view: dict[tuple[str, str, int], list[ProposedFix]] = {}
    for fix in fixes:
        by_view.setdefault(fix.key, []).append(fix)
    searches = {(b.instr_id, b.step): b.search for b in blames}
    conflicts = []
    for key, group in by_view.items():
        kept, dropped = group[0], [f for f in group[1:] if f.text != group[0].text]
        if dropped:
            conflicts.append({"scan": key[0], "viewpoint": key[1], "view": key[2], "kept": _fix_dict(kept),
                              "dropped": [_fix_dict(f) | {"kept_text_fixes": _fixes_with(searches.get((f.instr_id, f.step)),
                                                                                          key, kept.text)}
                                          for f in dropped]})
    return {"fixes": len(fixes), "views": len(by_view), "merged": len(fixes) - len(by_view), "conflicts": conflicts}


def _fix_dict(fix: ProposedFix) -> dict[str, Any]:
    return {"text": fix.text, "instr_id": fix.instr_id, "step": fix.step}


def _fixes_with(search: Any, key: tuple[str, str, int], text: str) -> bool | None:
    """Whether ``search`` tried the one-view edit ``key`` → ``text`` and it fixed the step (None: not tried)."""
    tried = [o.fixed for o in (search.outcomes if search else ()) if o.edit.overrides == ((key, text),)]
    return any(tried) if tried else None


def merge_lines(merges: Mapping[str, Any]) -> list[str]:
    """`proposal_merges` for people: how many fixes were merged into another's edit of the same view,
    and each view two fixes wanted different texts for, naming it, what was kept and what was not."""
    if not merges["merged"]:
        return []
    lines = [f"  {merges['fixes']} fix(es) touch {merges['views']} view(s): {merges['merged']} merged into an earlier "
             "failure's fix of the same view (one correction per view)"]
    for c in merges["conflicts"]:
        kept = c["kept"]
        lines.append(f"  view {c['scan']} {c['viewpoint']} {c['view']}: fixes disagree; proposed {kept['text']!r} "
                     f"(blame {kept['instr_id']} step {kept['step']}); not proposed: " + "; ".join(
                         f"{d['text']!r} (blame {d['instr_id']} step {d['step']}: the proposed text "
                         f"{_KEPT_TEXT[d['kept_text_fixes']]})" for d in c["dropped"]))
    return lines


#: what `proposal_merges`' ``kept_text_fixes`` says of a dropped fix's step
_KEPT_TEXT = {True: "fixes that step too", False: "does not fix that step", None: "was not tried there"}


def _contradicted(truth: Any, replaced: dict[tuple[str, str, int], str]) -> int | None:
    """How many of these views (key → the text a proposed fix replaces) the world's ledger says
    already read their true caption (None: no ledger): a fix there would make them wrong."""
    if truth is None:
        return None
    return sum(1 for key, text in replaced.items() if shown_corruption(truth, key, text) is None)


def share_text(value: Any) -> str:
    """A share as ``"12.3%"``; ``"n/a"`` for None."""
    return "n/a" if value is None else f"{100 * value:.1f}%"


def summary_text(run: int, report_id: int, summary: Mapping[str, Any]) -> str:
    """The blame summary for people."""
    lines = [f"blame of run {run} (report {report_id}): {summary['blamed']} of {summary['failures']} failure(s) blamed"
             + _unblamed_text(summary), *_not_reproduced_line(summary),
             fixable_line(summary),
             f"  re-rollout with that edit succeeds: {summary['rerollout_success']} ({share_text(summary['rerollout_success_share'])}; "
             "only an edit that gives the teacher's choice is re-rolled)",
             f"  edits tried: {summary['edits_tried']} in {summary['search_seconds']:.1f} s of flip search; "
             f"best fix by kind: {kinds_text(summary['fix_kinds'])}",
             "  most blamed words: " + (", ".join(f"{w} ({n})" for w, n in summary["top_words"]) or "none"),
             "  most blamed rooms: " + (", ".join(f"{w} ({n})" for w, n in summary["top_rooms"]) or "none")]
    ledger = summary.get("ledger")
    if ledger and not ledger["corrupted_views"]:
        lines.append(f"  ledger{_left_out_text(ledger)}: no {'reproduced ' if ledger.get('left_out_not_reproduced') else ''}"
                     "first wrong step blamed shows a caption the ledger marks wrong (e.g. a run under "
                     "--true-captions), so blame cannot be scored against it")
    elif ledger:
        lines.append(f"  ledger{_left_out_text(ledger)}: precision {share_text(ledger['precision'])} (a caption picked at random: "
                     f"{share_text(ledger['base_rate'])}), recall {share_text(ledger['recall'])} "
                     f"({ledger['hits']} of {ledger['blamed_views']} blamed view(s) truly corrupted; "
                     f"{ledger['corrupted_views']} corrupted view(s) at first wrong steps)")
        lines.append("  ledger precision by what chose the blamed views: " + ", ".join(
            f"{basis} {share_text(v['precision'])} ({v['hits']} of {v['blamed_views']})" for basis, v in ledger["by_basis"].items()))
        lines.append(culprit_line(ledger["culprits"]))
    return "\n".join(lines)


def _left_out_text(ledger: Mapping[str, Any]) -> str:
    """What the ledger scores are of when it left not-reproduced blames out (`ledger_scores`):
    ``" (the 2 reproduced blamed failures; 1 not reproduced left out, showing 1 corrupted view)"``;
    empty when none was left out (or for a summary stored before the ledger left any out)."""
    left_out = ledger.get("left_out_not_reproduced")
    if not left_out:
        return ""
    return (f" (the {ledger['scored_blames']} reproduced blamed failure(s); {left_out} not reproduced left out, "
            f"showing {ledger['left_out_corrupted_views']} corrupted view(s): blame there explains another "
            "decision than the run's)")


def _unblamed_text(summary: Mapping[str, Any]) -> str:
    """Why failures were not blamed (step cap, ``--limit``) and what the shares below are of."""
    skipped = summary.get("skipped", 0)
    rest = summary["failures"] - summary["blamed"] - skipped
    parts = ([f"{skipped} skipped (failed without leaving the teacher's path: the step cap)"] if skipped else []) + (
        [f"{rest} not blamed (--limit)"] if rest > 0 else [])
    shares = f"shares below are of the {summary['blamed']} blamed"
    return f" ({'; '.join(parts + [shares])})" if parts else f" ({shares})"


def _not_reproduced_line(summary: Mapping[str, Any]) -> list[str]:
    """The blamed failures whose first wrong step, re-decided unedited, no longer makes the run's
    choice (another model, decode mode or captions than the run's): those that now take the
    teacher's choice get no edit tried, so count as not fixable; those that now make another wrong
    choice are searched as any failure. A summary stored before ``not_reproduced_teacher``: the total alone."""
    n = summary.get("not_reproduced")
    if not n:
        return []
    line = (f"  not reproduced: {n} of the {summary['blamed']}: re-decided unedited, the first wrong step no longer makes "
            "the run's choice (not the run's model, decode mode or captions?)")
    teacher = summary.get("not_reproduced_teacher")
    if teacher is None:
        return [line]
    parts = ([f"{teacher} now take(s) the teacher's choice: no edit was tried, each counts as not fixable"] if teacher else []) + (
        [f"{n - teacher} now make(s) another wrong choice, searched as any failure"] if n - teacher else [])
    return [line + "; " + "; ".join(parts)]


def fixable_line(summary: Mapping[str, Any]) -> str:
    """How many failures one edit at the first wrong step fixes, split by what edits them: a caption
    correction (one view, a text that could be its caption), else only a probe (a neutral caption,
    or two views' captions swapped); and the kinds. A summary stored before the split: the total alone."""
    line = (f"  fixable by one edit at the first wrong step (a caption correction, a neutral caption or a swap of "
            f"two views' captions): {summary['fixable']} ({share_text(summary['fixable_share'])})")
    if "fixable_by_correction" in summary:
        line += (f"; by correcting one caption (restore, rule or rewrite): {summary['fixable_by_correction']} "
                 f"({share_text(summary['fixable_by_correction_share'])}); only by a neutral caption or a swap: "
                 f"{summary['fixable_only_by_probe']}; failures fixed by each kind: {kinds_text(summary['fixable_by_kind'])}")
    return line + (f"; without ground truth: {summary['fixable_without_truth']} "
                   f"({share_text(summary['fixable_without_truth_share'])})")


def kinds_text(kinds: Mapping[str, int]) -> str:
    """``{"restore": 2, "swap": 1}`` as ``"restore 2, swap 1"``; ``"none"`` when empty."""
    return ", ".join(f"{kind} {n}" for kind, n in kinds.items()) or "none"


def culprit_line(c: Mapping[str, Any]) -> str:
    """Blame against culprits (`core.counterfactual.batch.culprit_scores`) as one line."""
    return (f"  culprits (corrupted captions whose restoration alone gives the teacher's choice): {c['views']} at "
            f"{c['steps']} step(s); blame names {c['hits']} (recall {share_text(c['recall'])}), precision there "
            f"{share_text(c['precision'])} (a caption picked at random: {share_text(c['base_rate'])})")
