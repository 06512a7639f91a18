"""Per-browser-session state of the studio (kept in a ``gr.State``, never in a global).

`Session` holds what one person is looking at (run, episode, step) and their *pending* edits:
the caption replacements they are trying on the open episode. Pending edits are also written to
the database's edit log the moment they are made (by the callbacks), so nothing lives only here,
and an episode opened again gets back, as pending edits, what the log has in effect on its views
(`Studio.open`); this object only decides which edits the next re-run applies. Plain data,
deep-copyable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

from core.counterfactual.context import StepContext
from storage.edits import EditError, EditEvent, check_caption as check_stored_caption

SCOPE_LABELS = {"probe": "probe: this decision only", "correction": "correction: this view everywhere"}


def check_caption(text: str | None, specials: Sequence[str] = ()) -> str:
    """A replacement caption typed in the UI: surrounding spaces stripped, then storage's rules
    (not empty, one line, at most 500 characters, none of the loaded model's ``specials``: its
    special tokens' texts); `EditError` says what is wrong."""
    return check_stored_caption((text or "").strip(), "new caption", specials=specials)


@dataclass(frozen=True)
class PendingEdit:
    """One caption replacement on the open episode: the view, texts, scope and step it was made at.

    ``original`` is the text the edit replaced (the event's old text); ``event_id`` is the id of
    the edit event in the database's log (None if not logged); ``logged`` marks an edit restored
    from the log when the episode was opened (made earlier, or by someone else), ``note`` says
    whose it is and why (``"edit 7 by langnav-blame, blame 3_0 step 1: rewrite (unverified)"``).
    """

    scan: str
    viewpoint: str
    view: int
    original: str
    text: str
    scope: str
    step: int
    event_id: int | None = None
    logged: bool = False
    action: str = "edit"  # the logged event's action: an "undo" head restored from the log is never undone again
    note: str = ""

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scan, self.viewpoint, self.view)

    @property
    def slot(self) -> tuple[Any, ...]:
        """What a newer edit replaces: the same view in the same scope, and for a probe the same step."""
        return (self.scope, self.key, self.step if self.scope == "probe" else None)


def log_note(event: EditEvent) -> str:
    """Whose a logged edit event is and why, for `PendingEdit.note`: ``"edit 7 by NAME, REASON"``."""
    return f"edit {event.id} by {event.author}" + (f", {event.reason}" if event.reason else "")


@dataclass
class Session:
    """What one browser session has open and its pending edits (newest last)."""

    run_id: int | None = None
    instr_id: str | None = None
    step: int = 1
    edits: list[PendingEdit] = field(default_factory=list)
    rerollout_path: list[str] | None = None
    show_ledger: bool = False  # cards mark the captions the world's ledger says are corrupted
    #: (chain, scan, viewpoint, view) → the id of that chain's latest event this session has seen
    #: (None: none): the parent of its next edit there, so an edit made meanwhile by someone else
    #: is a stale-edit error instead of being silently built upon
    heads: dict[tuple[str, str, str, int], int | None] = field(default_factory=dict)

    def require_episode(self) -> tuple[int, str]:
        if self.run_id is None or self.instr_id is None:
            raise EditError("no episode is open: pick one in the Browse tab first")
        return self.run_id, self.instr_id

    def open(self, run_id: int, instr_id: str, step: int = 1) -> None:
        """Open (or re-open) an episode: pending edits, heads and the re-rollout are dropped (every
        applied edit is in the log, and the caller reads the episode's pending edits back from it)."""
        self.edits = []
        self.heads = {}
        self.rerollout_path = None
        self.run_id, self.instr_id, self.step = run_id, instr_id, step

    def add(self, edit: PendingEdit) -> None:
        """Add an edit on top of the stack (a newer edit of a view in the same scope wins over older
        ones; on its own step a probe shows over the view's correction, whichever came first)."""
        self.edits.append(edit)

    def effective(self) -> list[PendingEdit]:
        """The newest pending edit of each view and scope, a probe's per step (a view's correction
        and its probe are both in effect: the probe on its own step, the correction everywhere
        else; two visits of one viewpoint are two decisions, each with its own probes), ordered by
        when each was last edited."""
        newest: dict[tuple[Any, ...], PendingEdit] = {}
        for edit in self.edits:
            newest.pop(edit.slot, None)
            newest[edit.slot] = edit
        return list(newest.values())

    def undo(self) -> PendingEdit:
        if not self.edits:
            raise EditError("there is no pending edit to undo")
        return self.edits.pop()

    def overrides(self, step: int | None = None) -> dict[tuple[str, str, int], str]:
        """The caption replacements a re-run at ``step`` (None: the session's step) applies: the
        corrections, and that step's probes over them (as the edit log's probe overlay applies them)."""
        return {**self.corrections(), **self.probes(step)}

    def corrections(self) -> dict[tuple[str, str, int], str]:
        """The pending corrections (newest per view): a re-run applies them to every step that
        shows their views, the history included (``episode`` scope), a newer probe of the view
        notwithstanding (it edits its own step's panorama only)."""
        return {edit.key: edit.text for edit in self.effective() if edit.scope != "probe"}

    def probes(self, step: int | None = None) -> dict[tuple[str, str, int], str]:
        """The pending probes made at ``step`` (None: the session's step; newest per view): a
        re-run there applies them to its own panorama only, over the view's correction, the
        history untouched (``decision`` scope). A probe of another step, even one at the same
        viewpoint (an episode that comes back to it), is another decision's."""
        step = self.step if step is None else step
        return {edit.key: edit.text for edit in self.effective() if edit.scope == "probe" and edit.step == step}

    def probe_count(self) -> int:
        """How many probes are pending, of every step."""
        return sum(edit.scope == "probe" for edit in self.effective())

    def probes_at(self, context: StepContext) -> dict[tuple[str, str, int], str]:
        """The pending probes of the views ``context``'s step offers: what a re-run there (or a
        re-rollout from there) shows on that step's panorama; the others are other steps' probes."""
        offered = set(context.view_keys())
        return {key: text for key, text in self.probes(context.step).items() if key in offered}

    def applied_ids(self, context: StepContext) -> list[int]:
        """The logged event ids of the pending edits a re-run at ``context``'s step applies:
        every correction, and the probes made at that step."""
        offered = set(context.view_keys())
        return [e.event_id for e in self.effective()
                if e.event_id is not None and (e.scope != "probe" or (e.step == context.step and e.key in offered))]


def checked_replacements(session: Session, context: StepContext,
                         pairs: Sequence[tuple[tuple[str, str, int], str]],
                         specials: Sequence[str] = ()) -> list[tuple[tuple[str, str, int], str]]:
    """The (view key, text) replacements to log at the session's step, every one checked before
    any is logged: an `EditError` for a view the step does not show or a text no caption may
    hold (with the loaded model's ``specials``, `check_caption`); a view that already shows the text (a pending edit made it so) is left out, and an
    `EditError` when that leaves none."""
    shown, checked = session.overrides(), []
    for key, text in pairs:
        if key not in context.view_keys():
            raise EditError(f"the fix edits {key[1]} view {key[2]}, which step {session.step} does not show")
        checked.append((key, check_caption(text, specials)))
    wanted = [(key, text) for key, text in checked if shown.get(key, context.caption_text(key)) != text]
    if not wanted:
        raise EditError(f"step {session.step} already shows every one of these captions: nothing to apply")
    return wanted
