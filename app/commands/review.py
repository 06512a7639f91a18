"""``langnav review``: curate a correction set without the studio (list, submit, accept, reject).

What the studio's Corrections tab does, for scripts and headless machines: ``blame --propose``
writes draft items; ``review --submit`` submits them; ``--accept``/``--reject`` record a
reviewer's verdict on submitted items (``--accept 3 5 8``: ids as pasted, the option repeatable; ``all``: every submitted item still pending, after the
other verdict's listed ids); the items' states are then printed, an item whose edit was undone
since marked ``(undone since by NAME)`` (``undone`` in ``--json``). ``export`` and ``loop`` take
the submitted, accepted items still in effect.
Every change goes through `storage.corrections` (submitted items only can be reviewed; unknown
edits are errors naming them), in one transaction: an error writes nothing, not even ``--submit``.
"""

from __future__ import annotations

import argparse
from typing import Any

from app.errors import check_name_option
from app.databases import open_db
from app.output import emit
from core.errors import ConfigError
from storage import review_histories, set_items
from storage.corrections import CorrectionItem, ReviewEvent, review_items_in, review_pending_in, submit_set_in, verdict_trail
from storage.set_provenance import Provenance, set_provenance


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("review", help="list, submit, accept or reject the items of a correction set")
    parser.add_argument("--set", dest="set_name", required=True, help="the correction set")
    parser.add_argument("--db", default=None, help="SQLAlchemy database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--submit", action="store_true", help="submit every draft item first")
    parser.add_argument("--accept", action="extend", nargs="+", default=[], metavar="EDIT_ID|all",
                        help="accept these submitted items (one or more ids, repeatable; 'all': every submitted item pending review)")
    parser.add_argument("--reject", action="extend", nargs="+", default=[], metavar="EDIT_ID|all",
                        help="reject these submitted items (one or more ids, repeatable; 'all': every submitted item pending review)")
    parser.add_argument("--reviewer", default="langnav-review", help="name recorded with each verdict (default langnav-review)")
    parser.add_argument("--notes", default="", help="a note recorded with each verdict")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def verdict_ids(values: list[str], flag: str) -> list[int] | str:
    """``"all"`` or the edit ids given to ``flag`` (a `ConfigError` names a value that is neither,
    and ``all`` beside ids, which would take every pending item and drop the ids unsaid)."""
    if "all" in values:
        if len(set(values)) > 1:
            raise ConfigError(flag, values, "'all' goes alone (every pending item), or edit ids without it")
        return "all"
    try:
        return [int(v) for v in values]
    except ValueError:
        raise ConfigError(flag, values, "edit ids (whole numbers, see the list this command prints) or 'all'") from None


def run(args: argparse.Namespace) -> int:
    accept, reject = verdict_ids(args.accept, "--accept"), verdict_ids(args.reject, "--reject")
    if accept == reject == "all":
        raise ConfigError("--accept/--reject", "all", "'all' for one verdict only; list the other verdict's edit ids")
    check_name_option("--reviewer", args.reviewer)
    db = open_db(args.db, must_exist=True)
    try:
        before = {i.edit.id: (i.review, i.reviewer) for i in set_items(db, args.set_name)}  # unknown set: error first
        submitted, reviewed = 0, {"accepted": 0, "rejected": 0}
        if args.submit or accept or reject:  # a listing alone writes nothing (a read-only database lists)
            submitted, reviewed = db.write(lambda session: _curate(session, args, accept, reject))
        items = set_items(db, args.set_name)
        histories = review_histories(db, args.set_name)
        curation = set_provenance(db, args.set_name)
    finally:
        db.close()
    result = {"set": args.set_name, "submitted_now": submitted, "accepted_now": reviewed["accepted"],
              "rejected_now": reviewed["rejected"], "items": [_item_dict(i, histories.get(i.edit.id, [])) for i in items],
              "overridden": _overridden(before, items), "curation": curation.as_json()}
    emit(result, args.json, review_text(result))
    return 0


def _curate(session: Any, args: argparse.Namespace, accept: list[int] | str, reject: list[int] | str) -> tuple[int, dict[str, int]]:
    """Within one write transaction: ``--submit``, then each verdict's listed ids (accepted, then
    rejected; `review_items_in`: an id the set lacks or not submitted refuses all), then the
    ``all`` verdict; returns (items submitted, verdict → items reviewed)."""
    submitted = submit_set_in(session, args.set_name) if args.submit else 0
    verdicts = sorted((("accepted", accept), ("rejected", reject)), key=lambda v: v[1] == "all")  # ids before 'all'
    return submitted, {verdict: review_pending_in(session, args.set_name, verdict, args.reviewer, args.notes) if ids == "all"
                       else review_items_in(session, args.set_name, verdict, ids, args.reviewer, args.notes)
                       for verdict, ids in verdicts}


def _overridden(before: dict[int, tuple[str, str | None]], items: list[CorrectionItem]) -> list[dict[str, Any]]:
    """The items whose verdict by one reviewer this call replaced by another's verdict."""
    return [{"edit": i.edit.id, "was": before[i.edit.id][0], "by": before[i.edit.id][1], "now": i.review, "reviewer": i.reviewer}
            for i in items if i.edit.id in before and before[i.edit.id][0] in ("accepted", "rejected")
            and before[i.edit.id][1] != i.reviewer]


def _item_dict(item: CorrectionItem, history: list[ReviewEvent]) -> dict[str, Any]:
    e = item.edit
    return {"edit": e.id, "status": item.status, "review": item.review, "reviewer": item.reviewer, "scan": e.scan,
            "viewpoint": e.viewpoint, "view": e.view, "old_text": e.old_text, "new_text": e.new_text,
            "reason": e.reason, "undone": item.undone, "undone_by": item.undone_by, "verdicts": verdict_trail(history),
            "history": [{"review": v.review, "reviewer": v.reviewer, "notes": v.notes, "at": v.at.isoformat()} for v in history]}


def _undone_mark(item: dict[str, Any]) -> str:
    """`` (undone since by ann)`` for an item whose edit was undone since, else ""."""
    return f" (undone since by {item['undone_by']})" if item["undone"] else ""


def review_text(result: dict[str, Any]) -> str:
    """The set's items, one line each (with the edit's reason, e.g. blame's "(unverified)"), under a
    line saying what this call changed."""
    items = result["items"]
    changed = [f"{verb} {result[key]}" for verb, key in (("submitted", "submitted_now"), ("accepted", "accepted_now"),
                                                         ("rejected", "rejected_now")) if result[key]]
    states = {}
    for i in items:
        states[f"{i['status']}/{i['review']}"] = states.get(f"{i['status']}/{i['review']}", 0) + 1
    lines = [f"set {result['set']!r}: {len(items)} item(s) ({', '.join(f'{n} {s}' for s, n in sorted(states.items())) or 'none'}); "
             f"this call {', '.join(changed) if changed else 'changed nothing'}"]
    drafts = sum(i["status"] == "draft" for i in result["items"])
    if drafts:
        lines.append(f"  {drafts} draft(s) cannot be reviewed until submitted: pass --submit")
    undone = [str(i["edit"]) for i in items if i["undone"]]
    if undone:
        lines.append(f"  {len(undone)} item(s) undone since, no longer in effect (edit(s) {', '.join(undone)}): "
                     "the overlay, export and loop leave them out")
    self_accepted = Provenance(**result["curation"]).note
    if self_accepted:
        lines.append(f"  note: {self_accepted}")
    lines += [f"  note: edit {o['edit']} was {o['was']} by {o['by']}; now {o['now']} by {o['reviewer']}"
              for o in result["overridden"]]
    lines += [f"  edit {i['edit']} verdicts: {i['verdicts']}" for i in items if len(i["history"]) > 1]
    lines += [f"  edit {i['edit']:>5} · {i['status']:<9} · {i['review']:<8}{' by ' + i['reviewer'] if i['reviewer'] else ''}"
              f"{_undone_mark(i)} · {i['viewpoint']} view {i['view']}: {i['old_text']!r} -> {i['new_text']!r}"
              f"{' · reason: ' + i['reason'] if i['reason'] else ''}" for i in result["items"]]
    return "\n".join(lines)
