"""The Replay tab's screen and its edit panel: what fills the replay view for a session, and the
handlers of edits, re-runs, undo, explanations and blame, and the poll that warns of a teammate's
newer edits (per-person state only in the `Session` each handler receives; model work shares the
`MODEL` concurrency id, so decisions queue).
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

import gradio as gr

from app.studio.callbacks import Studio
from app.studio.config import StudioConfig
from app.studio.errors import shown_as_gr_error, shown_as_warning
from app.studio.session import PendingEdit, Session
from app.studio.views import announced, attribution_shades, blame_summary, esc, note_html
from core.errors import LangNavError
from storage.edits import EditEvent

MODEL = "model"  # concurrency id of every handler that runs the policy
UNDONE_NOTE = "an edit was undone: re-run the decision to see it under the pending edits now"
#: seconds between two checks, by a page with an episode open, of the edit log for edits on its views that
#: it does not show (a teammate's; `wire_newer_poll`): per open page and tick, one indexed look at the log's
#: key of the episode's scan, and one `Studio.newer_edits` read when an event was logged there since
NEWER_POLL_S = 5.0
EDITED_NOTE = "the pending edits changed since the last re-run: re-run the decision to see it under them"
#: the caption the picked candidate's card shows (its pending edit, else what the run read)
_CAPTION_OF_PICKED = """(picked) => { const card = document.querySelector(`#cards [data-candidate="${picked}"]`);
  const caption = card && card.querySelector('.ln-cap:not(.ln-old):not(.ln-true)');
  return caption ? caption.innerText : ''; }"""


def author_of(request: gr.Request | None, default: str) -> str:
    """Who an edit is logged under: the logged-in user, else the configured author."""
    name = getattr(request, "username", None) if request is not None else None
    return name or default


def pending_html(session: Session) -> str:
    """The pending-edits list: each view's newest edit per scope (old text → new, escaped), marked when it
    came from the edit log (with whose it is and why) or stacks on earlier edits of that view in its
    scope (a correction and a probe of one view are two chains, each undone on its own). The
    warning that the log holds newer edits is `newer_note`, shown under it."""
    if not session.edits:
        return "<p><i>no pending edits</i></p>"
    counts: dict[tuple, int] = {}
    for edit in session.edits:
        counts[edit.slot] = counts.get(edit.slot, 0) + 1
    items = "".join(f"<li>step {e.step} · {esc(e.viewpoint)} view {e.view} · {esc(e.scope)}: "
                    f"<span class='ln-old'>{esc(e.original)}</span> → <b>{esc(e.text)}</b>"
                    f"{_logged_mark(e)}"
                    f"{f' <i>(newest of {counts[e.slot]} edits; undo steps back)</i>' if counts[e.slot] > 1 else ''}</li>"
                    for e in session.effective())
    return f"<ul>{items}</ul>"


def newer_note(newer: Sequence[EditEvent]) -> str:
    """The warning that the log has ``newer`` events on the open episode's views than the page has
    seen (`Studio.newer_edits`: a teammate's, which a reload shows); "" for none."""
    if not newer:
        return ""
    last = newer[-1]
    return (f"<p class='ln-newer' role='status'><b>The edit log has {len(newer)} edit(s) on this episode's views that this page "
            f"does not show</b> (newest: edit {last.id} by {esc(last.author)}, {esc(last.scope)} of {esc(last.viewpoint)} view "
            f"{last.view}): open the episode again (reload the page) to see them as pending edits; a re-run is refused until then.</p>")


def hidden_attributions() -> list[Any]:
    """The token attributions hidden and their summary emptied: what a handler sends once the
    cards' captions (or the step) are no longer those the attributions were computed for."""
    return [gr.HighlightedText(value=None, visible=False), ""]


def _logged_mark(edit: PendingEdit) -> str:
    """`` (from the edit log: whose, why)`` after a pending edit restored from the log, else ""."""
    if not edit.logged:
        return ""
    return f" <i>(from the edit log{': ' + esc(edit.note) if edit.note else ''})</i>"


class ReplayScreen:
    """The replay view's outputs and how to fill them for a session (shared by the handlers)."""

    def __init__(self, studio: Studio, r: dict[str, Any]):
        self.studio = studio
        self.outputs = [r["link"], r["instruction"], r["cards"], r["probabilities"], r["greedy"], r["map"],
                        r["slider"], r["candidate"], r["new_text"], r["pending"], r["history"], r["newer"], r["poll"],
                        r["attributions"], r["attribution_summary"]]

    def render(self, state: Session, deltas: dict[int, float] | None = None, figures: bool = True) -> list[Any]:
        """Updates of the replay view; ``figures=False`` keeps the charts and the map as they are.
        No candidate is picked and the edit box is emptied: text typed at another step (or
        episode) was for a caption that is not on screen now. The token attributions and their
        summary are hidden: they were of the step shown before (its captions, its choice). With an
        episode open, the poll of the edit log for a teammate's newer edits runs (`wire_newer_poll`)."""
        if state.instr_id is None:
            return [gr.update()] * len(self.outputs)
        screen = self.studio.screen(state, deltas, figures)
        query = f"?run={state.run_id}&episode={state.instr_id}&step={state.step}"
        keep = gr.update()
        return [f"deep link: [`{query}`]({query})", screen.instruction_html, screen.cards_html,
                screen.probabilities if figures else keep, screen.greedy_html, screen.map if figures else keep,
                gr.update(minimum=1, maximum=max(2, screen.steps), value=screen.step, interactive=screen.steps > 1,
                          label="step" if screen.steps > 1 else "step (a one-step episode: nothing to scrub)"),
                gr.update(choices=screen.candidate_labels, value=None), "", pending_html(state),
                self.studio.history(state), newer_note(self.studio.newer_edits(state)), gr.Timer(active=True),
                *hidden_attributions()]


def poll_newer(studio: Studio, state: Session | None, shown: str | None, mark: Any = None) -> list[Any]:
    """One tick of the newer-edits poll: [the warning's update, the poll timer's update, the new
    ``mark``]. ``mark`` is the log's key of the open episode (`Studio.log_key`) when this page's
    last tick found nothing newer: while the key is the same nothing was logged on a view of its
    scan since, and the tick is that one indexed query. Else the warning (`newer_note` of `Studio.newer_edits`) is computed, and sent only
    when it differs from ``shown``, the one the page shows now (else ``gr.skip()``); while one is
    shown each tick checks in full, so a warning that no longer holds goes. Nothing else on the
    page is touched: no focus moves, no pending edit or half-typed caption is lost. With no
    episode open the poll stops; a user error reading the log (its run gone) stops it too,
    quietly: the page's next click says it."""
    stop = [gr.skip(), gr.Timer(active=False), None]
    if state is None or state.instr_id is None:
        return stop
    key = studio.log_key(state)  # read first: an event logged while the check runs is checked next tick
    if mark == key:
        return [gr.skip(), gr.skip(), gr.skip()]
    try:
        html = newer_note(studio.newer_edits(state))
    except LangNavError:
        return stop
    return [gr.skip() if html == (shown or "") else html, gr.skip(), None if html else key]


def wire_newer_poll(studio: Studio, session: gr.State, r: dict[str, Any]) -> None:
    """Every `NEWER_POLL_S` seconds while an episode is open (`ReplayScreen.render` starts the
    timer), `poll_newer` of the page's session and its own mark (a ``gr.State`` of the page): the
    warning of a teammate's edit shows without a click. Gradio's timer ticks in the page only while
    it is visible: a hidden or closed tab asks nothing."""
    r["poll"].tick(functools.partial(poll_newer, studio), [session, r["newer"], r["poll_mark"]],
                   [r["newer"], r["poll"], r["poll_mark"]], api_visibility="private")


def wire_edits(studio: Studio, config: StudioConfig, session: gr.State, r: dict[str, Any],
                screen: ReplayScreen) -> None:
    """Edits, re-runs, undo, explanations and blame; model work shares one concurrency id."""
    handlers = EditHandlers(studio, config, screen)
    wire_newer_poll(studio, session, r)
    model = {"concurrency_id": MODEL, "concurrency_limit": 1}
    # only the parts an edit changes are sent back (fewer outputs render faster); the probability
    # chart is one: its labels mark the options whose captions have pending edits
    edit_outputs = [session, r["cards"], r["candidate"], r["pending"], r["history"], r["probabilities"], r["newer"]]
    edit_inputs = [session, r["candidate"], r["new_text"], r["scope"]]
    stale = [r["rerollout_metrics"], r["map"]]  # a re-rollout shown is for the edits before an apply or undo
    # token attributions shown are of the captions before an apply, undo, restore or typed edit (`hidden_attributions`)
    shown = [r["attributions"], r["attribution_summary"]]
    r["apply"].click(handlers.do_apply, edit_inputs, edit_outputs + [r["new_text"], r["badge"], r["comparison"]] + stale + shown,
                     api_name="apply_edit")
    r["rerun"].click(handlers.do_rerun, edit_inputs, edit_outputs + [r["new_text"], r["badge"], r["comparison"]] + shown,
                     api_name="rerun_decision", show_progress="minimal", **model)
    r["rerollout"].click(handlers.do_rerollout, edit_inputs, edit_outputs + [r["new_text"], r["rerollout_metrics"], r["map"]] + shown,
                         api_name="rerun_from_here", **model)
    # picking a candidate puts its caption in the box, to be corrected rather than retyped (in the page: no race with typing)
    r["candidate"].input(None, [r["candidate"]], [r["new_text"]], js=_CAPTION_OF_PICKED)
    r["undo"].click(handlers.do_undo, [session], edit_outputs + [r["badge"], r["comparison"]] + stale + shown, api_name="undo")
    r["ledger"].change(handlers.do_show_ledger, [session, r["ledger"]], edit_outputs, api_name="show_ledger")
    r["restore"].click(handlers.do_restore, [session], edit_outputs + shown, api_name="restore_true_captions")
    r["explain"].click(handlers.do_explain, [session], edit_outputs, api_name="explain", **model)
    r["attribute"].click(handlers.do_attribute, [session], [r["attributions"], r["attribution_summary"]],
                         api_name="token_attributions", **model)
    r["blame"].click(handlers.do_blame, [session], [r["blame_state"], r["blame_html"]], api_name="blame", **model)
    r["apply_fix"].click(handlers.do_apply_fix, [session, r["blame_state"]], [session] + screen.outputs, api_name="apply_fix")


class EditHandlers:
    """The edit panel's handlers over the app's `Studio` (per-person state only in the `Session`
    each receives). Each returns the session, then the parts of the screen it changed. A handler
    that changes the captions the cards show (an edit applied or typed before a re-run, an undo,
    the true captions restored, a blame fix) hides the token attributions (`hidden_attributions`);
    one that leaves them as they were (a re-run, a re-rollout, an explanation, the ledger shown) keeps them."""

    def __init__(self, studio: Studio, config: StudioConfig, screen: ReplayScreen):
        self.studio, self.config, self.screen = studio, config, screen

    def render_edits(self, state: Session, deltas: dict[int, float] | None = None, picked: int | None = None,
                     view: Any = None) -> list[Any]:
        """Cards, candidate choices (``picked`` stays chosen), pending list, edit history, the
        probability chart (what an edit changes) and the newer-edits warning (`newer_note`), from
        ``view`` when the caller built the screen already."""
        view = view if view is not None else self.studio.screen(state, deltas, figures=False)
        return [view.cards_html, gr.update(choices=view.candidate_labels, value=picked),
                pending_html(state), self.studio.history(state), view.probabilities,
                newer_note(self.studio.newer_edits(state))]

    def author(self, request: gr.Request | None) -> str:
        return author_of(request, self.config.author)

    def with_typed_edit(self, state: Session, candidate, text, scope, request: gr.Request) -> Session:
        """The session with the caption typed in the box applied first, if there is one (the
        candidate's own caption, as picking it fills the box, is no edit); text typed with no
        candidate picked is refused (`Studio.apply_edit`), not dropped."""
        if self.typed_edit(state, candidate, text):
            return self.studio.apply_edit(state, candidate, text, scope, self.author(request))
        return state

    def typed_edit(self, state: Session, candidate, text) -> bool:
        """Whether the box holds an edit `with_typed_edit` applies: text other than the picked
        candidate's caption as shown (or text with no candidate picked, which it refuses)."""
        return bool((text or "").strip()) and (candidate is None or text != self.studio.shown_caption(state, candidate))

    def attributions_after(self, typed: bool) -> list[Any]:
        """The token attributions' and summary's updates after a re-run: hidden when ``typed``
        (a typed edit changed the captions), else kept as shown (``gr.skip()``)."""
        return hidden_attributions() if typed else [gr.skip(), gr.skip()]

    @shown_as_warning
    def do_apply(self, state: Session, candidate, text, scope, request: gr.Request):
        state = self.studio.apply_edit(state, candidate, text, scope, self.author(request))
        view, stale = self.without_rerollout(state)
        # a verdict on screen was for the edits before this one: not shown as current; the candidate stays picked
        return ([state] + self.render_edits(state, picked=candidate, view=view) + ["", announced(note_html(EDITED_NOTE)), None]
                + stale + hidden_attributions())

    @shown_as_warning
    def do_rerun(self, state: Session, candidate, text, scope, request: gr.Request):
        typed = self.typed_edit(state, candidate, text)
        state = self.with_typed_edit(state, candidate, text, scope, request)
        badge, figure, _ = self.studio.rerun_decision(state)
        return [state] + self.render_edits(state) + ["", badge, figure] + self.attributions_after(typed)

    @shown_as_warning
    def do_rerollout(self, state: Session, candidate, text, scope, request: gr.Request):
        typed = self.typed_edit(state, candidate, text)
        state = self.with_typed_edit(state, candidate, text, scope, request)
        state, table, figure = self.studio.rerun_from_here(state)
        return [state] + self.render_edits(state) + ["", table, figure] + self.attributions_after(typed)

    @shown_as_warning
    def do_undo(self, state: Session, request: gr.Request):
        state = self.studio.undo(state, self.author(request))
        view, stale = self.without_rerollout(state)
        # the last re-run's verdict and chart were for the edits before this undo: not shown as current
        return ([state] + self.render_edits(state, view=view) + [announced(note_html(UNDONE_NOTE)), None]
                + stale + hidden_attributions())

    def without_rerollout(self, state: Session) -> tuple[Any, list[Any]]:
        """The screen after the pending edits changed (built once) and the re-rollout table's and
        map's updates: a shown re-rollout, from the edits before, is dropped; else nothing is sent."""
        shown = state.rerollout_path is not None
        state.rerollout_path = None
        view = self.studio.screen(state, figures=shown)
        return view, (["", view.map] if shown else [gr.skip(), gr.skip()])

    @shown_as_warning
    def do_show_ledger(self, state: Session, shown: bool, request: gr.Request):
        state = self.studio.show_ledger(state, shown)
        return [state] + (self.render_edits(state) if state.instr_id is not None else [gr.update()] * 6)

    @shown_as_warning
    def do_restore(self, state: Session, request: gr.Request):
        state = self.studio.apply_true_captions(state, self.author(request))
        return [state] + self.render_edits(state) + hidden_attributions()

    @shown_as_warning
    def do_explain(self, state: Session, request: gr.Request):
        return [state] + self.render_edits(state, self.studio.explain(state))

    @shown_as_gr_error
    def do_attribute(self, state: Session):
        """The step's attributions per word, shaded (`attribution_shades`), and their summary in words."""
        pieces, summary = self.studio.attribution_screen(state)
        return gr.HighlightedText(value=attribution_shades(pieces), visible=True), summary

    @shown_as_gr_error
    def do_blame(self, state: Session):
        blame = self.studio.blame(state)
        return blame, blame_summary(blame)

    @shown_as_warning
    def do_apply_fix(self, state: Session, blame, request: gr.Request):
        state = self.studio.apply_blame_fix(state, blame, self.author(request))
        return [state] + self.screen.render(state)
