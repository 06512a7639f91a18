"""What an export of a correction set did not take, and why, in words: shared by ``langnav
export`` (text and ``--json``) and the studio's Corrections tab."""

from __future__ import annotations


PROBES_ONLY = ("its records are probes only: a probe changes one decision's panorama, not the view's caption, so no "
               "demonstration is read through it; train on corrections (an edit with scope 'correction', or "
               "`langnav blame --propose`)")


def probes_only(manifest: dict) -> bool:
    """Whether an export's records are all probes (edit type ``counterfactual_probe``): no view's
    caption is corrected, so no training example can come of it, whatever the splits."""
    counts = manifest["counts"]
    return bool(counts["records"]) and set(counts.get("by_edit_type", {})) == {"counterfactual_probe"}


def no_training_text(manifest: dict, hint: str) -> str:
    """Why an export of records holds no training example ("" when it holds some, or has no
    records): its records are probes only (`PROBES_ONLY`), or no path of the training splits
    passes a corrected view, e.g. corrections made on val_unseen, whose houses no training path
    enters; ``hint`` names the option that also takes the evaluation splits' paths."""
    counts, filters = manifest["counts"], manifest["filters"]
    if not counts["records"] or counts["train_examples"]:
        return ""
    if probes_only(manifest):
        return f"; no training example: {PROBES_ONLY}"
    if filters["allow_eval_splits"]:
        return ""
    splits = ", ".join(filters["train_splits"]) or "none"
    known = sorted(str(split) for split in counts.get("by_split", {}) if split not in (None, "None", ""))
    on = f" (the records are on {', '.join(known)})" if known else ""  # a correction made outside a step has no split
    return (f"; no training example: no path of the training split(s) ({splits}) passes a corrected view{on}; "
            f"{hint} also takes the evaluation splits' paths")


def left_out_text(items: list, include_pending: bool) -> str:
    """Which of the set's items the export did not take, and why ("" when it took them all):
    drafts, items awaiting review, rejected and discarded ones, and items it would have taken
    whose edit was undone since (no longer in effect; the manifest's ``skipped.undone``)."""
    reviews = ("accepted", "pending") if include_pending else ("accepted",)
    drafts = sum(i.status == "draft" for i in items)
    waiting = sum(i.status == "submitted" and i.review == "pending" for i in items) if not include_pending else 0
    rejected = sum(i.status == "submitted" and i.review == "rejected" for i in items)
    discarded = sum(i.status == "discarded" for i in items)
    undone = [i.edit.id for i in items if i.status == "submitted" and i.review in reviews and i.undone]
    parts = ([f"{drafts} draft(s) not submitted (`langnav review --set NAME --submit`, or the studio's Corrections tab)"]
             if drafts else []) + ([f"{waiting} submitted item(s) awaiting review (--include-pending takes them)"] if waiting else [])
    parts += [f"{rejected} rejected"] * bool(rejected) + [f"{discarded} discarded"] * bool(discarded)
    parts += [f"{len(undone)} undone since, no longer in effect (edit(s) {', '.join(map(str, undone))})"] * bool(undone)
    return f"; left out: {', '.join(parts)}" if parts else ""
