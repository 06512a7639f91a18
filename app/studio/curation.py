"""The Corrections tab: the edit log with curation status, correction sets, review, export.

`Curation` holds the callbacks (direct-callable in tests); `build_curation_tab` lays out the tab
and wires it. Storage does the work: sets and items (`storage.corrections`), the export bundle
(`storage.export.export_set`: records.jsonl, train.jsonl, captions/, captioner.jsonl with the
corrected views' pictures under images/, manifest.json), offered
here as one zip download.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import gradio as gr

from app.export_notes import left_out_text, no_training_text
from app.studio.config import StudioConfig
from app.studio.errors import as_gr_error, from_api_client, shown_as_gr_error, shown_as_warning, warn, warn_or_raise
from app.studio.session import EditError
from app.studio.views import esc, shown_cells
from core.errors import LangNavError, UnknownIdError
from storage.browse import live_edit_ids, probes_among, set_names
from storage.corrections import (
    CorrectionItem, PendingChangedError, PendingShown, ReviewEvent, add_items, check_value, ensure_set, memberships,
    pending_review, review_histories, review_items_in, review_pending, set_items, set_size, set_status_in, submit_set,
    verdict_trail,
)
from storage.edits import check_name, list_edits
from storage.export import export_set
from storage.provenance import dataset_kind
from storage.records import ExportError
from storage.set_provenance import set_provenance
from storage.schema import ITEM_STATUSES, REVIEWS

CURATION_COLUMNS = ("edit", "time (UTC)", "action", "scope", "view", "old caption", "new caption", "author", "in sets")
SET_COLUMNS = ("edit", "status", "review", "reviewer", "earlier verdicts", "scope", "view", "old caption", "new caption",
               "author")
ITEMS_SHOWN = 500  # rows of a set's items table (the log shows its newest 500 events)
LOG_WIDTHS = ("55px", "150px", "65px", "85px", "200px", "260px", "260px", "90px", "200px")
SET_WIDTHS = ("55px", "90px", "85px", "90px", "160px", "85px", "200px", "260px", "260px", "90px")
Shown = tuple[str, PendingShown]  # (set name, its items pending review when its table was shown)


def parse_ids(text: str | None) -> list[int]:
    """Edit ids from ``"3, 5 7"``; an empty text gives ``[]``; anything else is an `EditError`."""
    ids = []
    for part in (text or "").replace(",", " ").split():
        if not part.isdigit():
            raise EditError(f"edit ids are numbers separated by commas; {part!r} is not one")
        ids.append(int(part))
    return ids


def items_table(items: Sequence[CorrectionItem], histories: Mapping[int, Sequence[ReviewEvent]]) -> list[list[Any]]:
    """The set's rows; "review" marks an item whose edit was undone since (``accepted (undone since
    by ann)``: not in effect), "earlier verdicts" lists the verdicts (and resets) before the one in effect."""
    return shown_cells([[i.edit.id, i.status, i.review_label, i.reviewer or "", _earlier(i, histories.get(i.edit.id, ())),
                         i.edit.scope, f"{i.edit.viewpoint} view {i.edit.view}", i.edit.old_text, i.edit.new_text,
                         i.edit.author] for i in items])


def _earlier(item: CorrectionItem, history: Sequence[ReviewEvent]) -> str:
    in_effect = history and history[-1].review == item.review and history[-1].reviewer == item.reviewer
    return verdict_trail(history[:-1] if in_effect else history)


class Curation:
    """Callbacks of the Corrections tab over the config's database and dataset."""

    items_shown = ITEMS_SHOWN

    def __init__(self, config: StudioConfig):
        self.config = config
        self.db = config.database

    def log_table(self, limit: int = 500) -> list[list[Any]]:
        """Every edit event (newest first) with the sets it is in and its status/review there."""
        events = list_edits(self.db, limit=limit)
        sets = memberships(self.db, [e.id for e in events])  # the page's items only, not every set's
        return shown_cells([[e.id, e.created_at.strftime("%Y-%m-%d %H:%M:%S"), e.action, e.scope, f"{e.viewpoint} view {e.view}",
                             e.old_text, e.new_text, e.author,
                             "; ".join(f"{name}: {status}/{review}" for name, status, review in sets.get(e.id, []))]
                            for e in events])

    def sets(self) -> list[str]:
        return set_names(self.db)

    def build_set(self, name: str, ids_text: str, author: str) -> tuple[str, int, int]:
        """Create (or extend) a named set with the given edit ids, or with every edit still in
        effect when none are given. Returns (set name, number of items added, how many of the
        edits it took are probes)."""
        name = check_name((name or "").strip(), "set name")
        ids = parse_ids(ids_text) or live_edit_ids(self.db)
        if not ids:
            raise EditError("there are no edits to put in a set yet: edit a caption in the Replay tab")
        ensure_set(self.db, name, author)
        return name, add_items(self.db, name, ids), probes_among(self.db, ids)

    @staticmethod
    def build_note(name: str, added: int, probes: int) -> str:
        """The status line after "build set": how many edits went in, and how many of the edits it
        took are probes (they test one decision and export as probe records, changing no caption
        file or demonstration; a blame's swap is one)."""
        note = (f" ({probes} of the edits it took are probes: they test one decision and export as probe records, "
                "not caption corrections; list ids to leave them out)" if probes else "")
        return f"<p>added {added} edit(s) to <b>{esc(name)}</b>{esc(note)}</p>"

    def items(self, name: str | None) -> list[list[Any]]:
        """The items table of set ``name``: its first `items_shown` items in edit order (a set of
        12,000 items sent whole kept the page loading, and the tab opening, for 20 s)."""
        if not name:
            return []
        return items_table(set_items(self.db, name, limit=self.items_shown), review_histories(self.db, name))

    def show_set(self, name: str | None) -> tuple[list[list[Any]], str]:
        """(items table, status line) for the set chosen or typed in the set box: a name that is no
        set gives an empty table and a line saying so, not an error; a set larger than the table
        shows gets a line saying how much of it is shown (submit, accept all, reject all and export take it all)."""
        try:
            rows, size = self.items(name), set_size(self.db, name) if name else 0
            if size > len(rows):
                return rows, (f"<p>showing the first {len(rows):,} of the {size:,} items of <b>{esc(name or '')}</b> "
                              "(in edit order); submit, accept all, reject all and export take every item</p>")
            return rows, ""
        except UnknownIdError:
            return [], (f"<p>no correction set is named <b>{esc(name or '')}</b>: build one under that name above "
                        "(or <i>refresh</i> for sets made elsewhere)</p>")

    def provenance_line(self, name: str | None) -> str:
        """The line under a set's items: how many of its accepted items (in effect) were accepted
        by their own author (``1 of 12 accepted items accepted by their own author``), as its
        export's manifest counts them (``curation``); "" for no set, a name that is none, or a set
        with nothing accepted. Self-acceptance is allowed: the line only says it."""
        try:
            label = set_provenance(self.db, name).label if name else ""
        except UnknownIdError:
            return ""
        return f"<p>{esc(label)}</p>" if label else ""

    def submit(self, name: str | None) -> int:
        if not name:
            raise EditError("choose a correction set")
        return submit_set(self.db, name)

    def pending_shown(self, name: str | None) -> Shown | None:
        """(``name``, its items pending review: how many and which, storage's `pending_review`): what
        the tab remembers when it shows the set's table, for accept all / reject all. Read before
        the table's rows are, so an item submitted or reviewed in between makes a click refused,
        never reviewed unseen; None for no set or a name that is none."""
        try:
            return (name, pending_review(self.db, name)) if name else None
        except UnknownIdError:
            return None

    def accept_pending(self, name: str | None, reviewer: str, shown: Shown | None) -> int:
        """Accept every submitted item still pending review (a rejection stands), while the items
        pending are those the table showed (``shown``, `pending_shown`; else storage's
        `PendingChangedError`, nothing written); returns how many."""
        if not name:
            raise EditError("choose a correction set first")
        return review_pending(self.db, name, "accepted", reviewer, shown=_pending_shown(name, shown, "accept"))

    def reject_pending(self, name: str | None, reviewer: str, notes: str | None, shown: Shown | None) -> int:
        """Reject every submitted item still pending review (an accepted item, or another
        reviewer's verdict, stands), ``notes`` recorded with each verdict (on the item and its
        review event, as ``langnav review --reject all --notes``), while the items pending are
        those the table showed (as `accept_pending`); returns how many. A note is
        required (an `EditError` before anything is written): the set's author learns why from
        it, and a stray click on an empty box rejects nothing. A reviewer may reject their own
        submissions, as the CLI and storage allow (only self-acceptance is counted, and said)."""
        if not name:
            raise EditError("choose a correction set first")
        note = (notes or "").strip()
        if not note:
            raise EditError(f"reject all pending review of {name!r}: write a rejection note first "
                            "(why the items are rejected; it is recorded with each verdict)")
        return review_pending(self.db, name, "rejected", reviewer, note, shown=_pending_shown(name, shown, "reject"))

    @staticmethod
    def reject_note(name: str, count: int) -> str:
        """The status line after "reject all": how many items of ``name`` were rejected."""
        if not count:
            return f"<p>no item of <b>{esc(name)}</b> is pending review: nothing rejected</p>"
        return f"<p>rejected {count} item(s) of <b>{esc(name)}</b> pending review, with your note</p>"

    def update_item(self, name: str | None, edit_id: float | int | None, status: str | None, review: str | None,
                    reviewer: str) -> None:
        """Set an item's status and/or review in one transaction, all or nothing (a review applies
        only to submitted items). The values are checked before anything is read: a status or a
        review asked, each an allowed one, the reviewer's name, no review beside a status other
        than submitted; then storage's checks (the item in the set, the status move, the item
        submitted), each an `EditError` (`UnknownIdError`) naming the edit and the set."""
        if not name or edit_id in (None, ""):
            raise EditError("choose a correction set and the edit id of one of its items")
        edit = int(edit_id)
        _check_update(name, edit, status, review, reviewer)

        def write(session: Any) -> None:
            if status:
                set_status_in(session, name, edit, status)
            if review:
                review_items_in(session, name, review, [edit], reviewer)

        self.db.write(write)

    def export(self, name: str | None, include_pending: bool) -> tuple[str, dict[str, Any]]:
        """Export a set (storage's bundle) and zip it; returns (zip path, manifest). Only the zip is
        kept in the export directory (the folder it was made from goes)."""
        if not name:
            raise EditError("choose a correction set to export")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        folder = Path(self.config.export_dir) / f"{_safe(name)}-{stamp}-{time.monotonic_ns() % 10**6}"
        manifest = export_set(self.db, name, folder, include_pending=bool(include_pending), data=self.config.dataset,
                              captioner=True, images=self.config.images)
        try:
            archive = zip_folder(folder)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return archive, manifest

    def export_summary(self, name: str, manifest: dict[str, Any], include_pending: bool) -> str:
        """The status line after an export: what it holds, what of the set it left out and why, and
        (for real data) that its caption files are full copies of the dataset's."""
        counts = manifest["counts"]
        terms = ("" if dataset_kind(self.config.dataset) == "embedded" else "; its captions/ are full copies of the "
                 "dataset's caption files: the dataset's terms (e.g. Matterport3D's, for R2R) apply before you share it")
        return (f"<p>exported {counts['records']} record(s), {counts['train_examples']} training example(s), "
                f"{counts['caption_files']} caption file(s) and {counts['captioner_pairs']} captioner pair(s) of "
                f"<b>{esc(name)}</b>{esc(no_training_text(manifest, '`langnav export --allow-eval-splits`'))}"
                f"{esc(left_out_text(set_items(self.db, name), include_pending) + terms)}</p>")


def _check_update(name: str, edit: int, status: str | None, review: str | None, reviewer: str) -> None:
    """`Curation.update_item`'s checks of the values alone, in its order (an `EditError` each)."""
    if not status and not review:
        raise EditError(f"update edit {edit} in {name!r}: choose a status or a review to give it")
    for field, value, allowed in (("status", status, ITEM_STATUSES), ("review", review, REVIEWS)):
        if value:
            check_value(field, value, allowed)
    if review:
        check_name(reviewer, "reviewer")
    if review and status and status != "submitted":
        raise EditError(f"edit {edit} in {name!r}: a review applies only to submitted items; status {status} with "
                        f"review {review} cannot be given together (leave the review empty, or choose submitted)")


def _pending_shown(name: str, shown: Shown | None, verb: str) -> PendingShown:
    """The items of ``name`` the table showed pending review; an `EditError` when the remembered
    table is none, or another set's."""
    if shown is None or shown[0] != name:
        raise EditError(f"{verb} all pending review of {name!r}: its items are not shown yet; choose the set (or "
                        f"refresh), look at them, then {verb} again")
    return shown[1]


def zip_folder(folder: Path) -> str:
    """``folder``.zip, written under a partial name and renamed only when whole: a full disk or an
    interrupt leaves no zip that opens cleanly with files missing (an `ExportError` naming it)."""
    final = folder.with_name(folder.name + ".zip")
    partial = folder.with_name(folder.name + ".partial")
    try:
        written = Path(shutil.make_archive(str(partial), "zip", root_dir=folder))
        written.replace(final)
    except OSError as exc:
        partial.with_name(partial.name + ".zip").unlink(missing_ok=True)
        raise ExportError(f"{final}: the export could not be zipped ({exc.strerror or exc}); nothing was kept") from None
    return str(final)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)[:60] or "set"


def build_curation_tab(studio: Any, author_of: Callable[[gr.Request | None, str], str]) -> dict[str, Any]:
    """Lay out and wire the Corrections tab; returns its components plus ``refresh_on(demo)``."""
    curation = Curation(studio.config)
    c = _layout(curation)
    _wire(c, curation, lambda request: author_of(request, studio.config.author))
    refreshed = [c["log"], c["chosen"], c["items"], c["shown"]]
    c["refresh_on"] = lambda demo: demo.load(c["handlers"]["refresh"], [c["chosen"]], refreshed)
    # edits made in Replay since: the log and the sets as they are now, whenever the tab is opened
    c["refresh_on_select"] = lambda tab: tab.select(c["handlers"]["refresh"], [c["chosen"]], refreshed,
                                                    api_visibility="private")
    c["curation"] = curation
    return c


def _layout(curation: Curation) -> dict[str, Any]:
    """The tab's components (no wiring)."""
    c: dict[str, Any] = {}
    c["log"] = gr.Dataframe(headers=list(CURATION_COLUMNS), interactive=False, wrap=True, max_height=360, column_widths=list(LOG_WIDTHS),
                            label="edit log (newest first)", elem_id="edit-log")
    c["refresh"] = gr.Button("refresh", size="sm")
    with gr.Row():
        c["set_name"] = gr.Textbox(label="correction set name", scale=2, elem_id="set-name")
        c["ids"] = gr.Textbox(label="edit ids (comma separated; empty = every edit still in effect)", scale=3, elem_id="set-ids")
        c["build"] = gr.Button("build set", variant="primary", scale=1, elem_id="build-set")
    c["status_line"] = gr.HTML(elem_id="curation-status")
    with gr.Row():
        c["chosen"] = gr.Dropdown(curation.sets(), label="set", scale=2, elem_id="chosen-set", allow_custom_value=True)
        c["submit"] = gr.Button("submit all drafts", scale=1, elem_id="submit-set")
    c["items"] = gr.Dataframe(headers=list(SET_COLUMNS), interactive=False, wrap=True, column_widths=list(SET_WIDTHS), max_height=360,
                              label=f"items of the set (the first {ITEMS_SHOWN}, in edit order)", elem_id="set-items")
    c["provenance"] = gr.HTML(elem_id="set-provenance")
    c["shown"] = gr.State(None)  # this browser session's `Shown`: what accept all / reject all may take
    with gr.Row():
        c["edit_id"] = gr.Number(label="edit id", precision=0, scale=1, elem_id="item-edit-id")
        c["status"] = gr.Dropdown([""] + list(ITEM_STATUSES), value="", label="status", scale=1)
        c["review"] = gr.Dropdown([""] + list(REVIEWS), value="", label="review", scale=1)
        c["update"] = gr.Button("update item", scale=1, elem_id="update-item")
        c["accept_all"] = gr.Button("accept all pending review", scale=1, elem_id="accept-all")
    with gr.Row():
        c["reject_notes"] = gr.Textbox(label="rejection note (required to reject all; recorded with each verdict)", scale=4,
                                       elem_id="reject-notes")
        c["reject_all"] = gr.Button("reject all pending review", scale=1, elem_id="reject-all")
    with gr.Row():
        c["pending"] = gr.Checkbox(label="include submitted items still pending review", value=False)
        c["export"] = gr.Button("export set", variant="primary", elem_id="export-set")
    c["file"] = gr.File(label="export bundle (zip)", elem_id="export-file")
    c["manifest"] = gr.Code(label="manifest.json", language="json", elem_id="export-manifest")

    return c


def _wire(c: dict[str, Any], curation: Curation, author: Callable[[gr.Request | None], str]) -> None:
    """The tab's handlers; ``c["handlers"]`` keeps the page-load refresh for `build_curation_tab`."""
    def table(name):
        """The items table of ``name`` and its `Shown` (read first: `Curation.pending_shown`)."""
        shown = curation.pending_shown(name)
        return curation.items(name), shown

    def looked_again(name, exc, request):
        """After a review-all refused as the items pending changed since the table was shown: a
        warning toast (an API client's error), the tables and their `Shown` anew, nothing written."""
        if request is None or from_api_client(request):
            raise as_gr_error(exc, request)
        message = f"{exc} (the table is refreshed)"
        warn(message)
        return curation.log_table(), *table(name), f"<p>{esc(message)}</p>"

    @shown_as_gr_error
    def refresh(chosen):
        """The log, the set choices and the chosen set's items; with no set chosen (a page just
        loaded), the first set, so its items show."""
        names = curation.sets()
        chosen = chosen or (names[0] if names else None)
        return curation.log_table(), gr.update(choices=names, value=chosen), *table(chosen)

    @shown_as_gr_error
    def build(name, ids, request: gr.Request):
        name, added, probes = curation.build_set(name, ids, author(request))
        return (curation.log_table(), gr.update(choices=curation.sets(), value=name), *table(name),
                curation.build_note(name, added, probes))

    @shown_as_gr_error
    def submit(name):
        count = curation.submit(name)
        return curation.log_table(), *table(name), f"<p>submitted {count} item(s)</p>"

    @shown_as_gr_error
    def update(name, edit_id, status, review, request: gr.Request):
        curation.update_item(name, edit_id, status or None, review or None, author(request))
        return curation.log_table(), *table(name), f"<p>updated edit {int(edit_id)}</p>"

    @shown_as_gr_error
    def accept_all(name, shown, request: gr.Request):
        """Accepts the items the table showed pending (`Curation.accept_pending`), else `looked_again`."""
        try:
            count = curation.accept_pending(name, author(request), shown)
        except PendingChangedError as exc:
            return looked_again(name, exc, request)
        return curation.log_table(), *table(name), f"<p>accepted {count} item(s)</p>"

    @shown_as_warning
    def reject_all(name, notes, shown, request: gr.Request):
        """A refusal (no set, no note) is a warning toast leaving the note as typed; a rejection
        clears the note, so a second click (on items submitted since) needs a note anew; the items
        pending changed since shown is `looked_again`, the note kept."""
        try:
            count = curation.reject_pending(name, author(request), notes, shown)
        except PendingChangedError as exc:
            return *looked_again(name, exc, request), gr.skip()
        return curation.log_table(), *table(name), curation.reject_note(name, count), ""

    def export(name, pending, request: gr.Request):
        """The bundle, its manifest and a summary; a refused export clears the earlier bundle from
        the page (it could pass for this export's) and says why in the status line too."""
        try:
            archive, manifest = curation.export(name, pending)
        except LangNavError as exc:
            warn_or_raise(exc, request)
            return None, "", f"<p>export failed: {esc(exc)}</p>"
        return archive, json.dumps(manifest, indent=1, ensure_ascii=False), curation.export_summary(name, manifest, pending)

    @shown_as_gr_error
    def choose(name):
        shown = curation.pending_shown(name)
        rows, note = curation.show_set(name)
        return rows, shown, note or gr.skip()  # an existing set leaves the status line (e.g. what "build" just did) as it is

    @shown_as_gr_error
    def provenance(name):
        return curation.provenance_line(name)

    tables = [c["log"], c["items"], c["shown"], c["status_line"]]
    # whatever changed the items table (a set chosen, built, submitted, reviewed): its self-acceptance line anew
    c["items"].change(provenance, [c["chosen"]], [c["provenance"]], api_visibility="private")
    c["refresh"].click(refresh, [c["chosen"]], [c["log"], c["chosen"], c["items"], c["shown"]])
    c["build"].click(build, [c["set_name"], c["ids"]], [c["log"], c["chosen"]] + tables[1:], api_name="build_set")
    c["chosen"].change(choose, [c["chosen"]], tables[1:], api_visibility="private")
    c["submit"].click(submit, [c["chosen"]], tables, api_name="submit_set")
    c["update"].click(update, [c["chosen"], c["edit_id"], c["status"], c["review"]], tables, api_name="update_item")
    c["accept_all"].click(accept_all, [c["chosen"], c["shown"]], tables, api_name="accept_all")
    c["reject_all"].click(reject_all, [c["chosen"], c["reject_notes"], c["shown"]], tables + [c["reject_notes"]],
                          api_name="reject_all")
    c["export"].click(export, [c["chosen"], c["pending"]], [c["file"], c["manifest"], c["status_line"]], api_name="export_set")
    c["handlers"] = {"refresh": refresh}
