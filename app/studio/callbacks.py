"""The studio's callbacks: convert UI values, call one core/storage function, format the result.

`Studio` is created by `build_app(config)` (never at module level) and holds only read-mostly
things shared by every session: the config, the loaded policy and per-scan map caches. Each
person's state is a `Session` passed in and returned through ``gr.State``; every edit and
result is written to the database as it happens. Methods raise `LangNavError` for user errors;
the layout wraps them with `shown_as_gr_error`.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

from app.studio.attribution_view import shown_attribution, summary_html
from app.studio.browsing import BrowseCallbacks
from app.studio.config import StudioConfig
from app.studio.episode import StepScreen, shown_captions, step_screen
from app.studio.model_notes import model_note, policy_digest
from app.studio.figures import comparison_figure, map_figure
from app.studio.session import EditError, PendingEdit, Session, check_caption, checked_replacements, log_note
from app.studio.tables import history_table
from app.studio.views import announced, choice_text, flip_badge, metrics_table, note_html, rerun_greedy_line
from core.counterfactual.attribution import token_attributions
from core.counterfactual.blame import blame_episode
from core.counterfactual.context import StepContext, step_context
from core.counterfactual.decisions import Decider, choice_label, masked_positions, probabilities
from core.counterfactual.edits import edit_scope, restore_edits
from core.counterfactual.ledger_truth import truth_for
from core.counterfactual.occlusion import occlusion
from core.counterfactual.redecision import edited_context, redecide, rerollout_from
from core.counterfactual.truth import CaptionTruth
from core.errors import LangNavError, UnknownIdError
from core.policy.tokens import special_texts
from core.world.captions import CaptionSource
from core.world.topdown import TopDownMap, topdown_map
from storage.blames import episode_blame, other_dataset, run_source
from storage.browse import StoredEpisode, stored_episode
from storage.counterfactuals import record_counterfactual
from storage.edits import EditEvent, NewEdit, probe_taken_back, record_edits, record_undo_edit, undo_edit
from storage.episode_edits import (EditInEffect, check_episode_unmoved, edits_in_effect, episode_history, episode_log_key,
                                   unseen_heads)
from storage.schema import chain_name
from storage.provenance import fingerprints
from storage.runs import RunSummary, list_runs

class Studio(BrowseCallbacks):
    """Callbacks over one dataset, one database and one policy (see the module docstring); the
    Browse tab's are `app.studio.browsing.BrowseCallbacks`."""

    def __init__(self, config: StudioConfig):
        self.config = config
        self.dataset = config.dataset
        self.db = config.database
        self.policy = config.policy_factory()
        self.specials = special_texts(getattr(self.policy, "tokenizer", None))  # an edit may hold none (`check_caption`)
        self.ledger = truth_for(self.dataset)  # None for real R2R: no ground truth to show
        self._maps = functools.lru_cache(maxsize=64)(self._map)
        self._run_source = functools.lru_cache(maxsize=16)(functools.partial(run_source, self.db))
        self._run_captions = functools.lru_cache(maxsize=16)(self._captions_of_run)
        self._policy_weights = functools.cache(functools.partial(policy_digest, self.policy))
        self._init_browse()

    # ------------------------------------------------------------------ replay
    def open(self, session: Session, run_id: int | None, instr_id: str | None, step: int | None = 1) -> Session:
        """Open an episode at a step (validated: unknown run, episode or step → `UnknownIdError`),
        with the edits the log holds on its views as pending edits; opening the open episode again
        is the reload a stale-edit error asks for (it reads the log afresh)."""
        if run_id is None or not instr_id:
            raise UnknownIdError("choose a run and an episode")
        self._run(int(run_id))
        stored = self._stored(int(run_id), str(instr_id))
        count = len(stored.rollout.steps)
        number = int(step or 1)
        if not 1 <= number <= count:
            raise UnknownIdError(f"episode {instr_id} has steps 1..{count}, not {number}")
        session.open(int(run_id), str(instr_id), number)
        found = edits_in_effect(self.db, int(run_id), str(instr_id))
        session.edits = self._logged_edits(int(run_id), found)
        session.heads = {(f.event.chain, *f.event.key): f.event.id for f in found}
        return session

    def _logged_edits(self, run_id: int, found: Sequence[EditInEffect]) -> list[PendingEdit]:
        """The edits the log has in effect on an episode's views (``found``, from
        `storage.episode_edits.edits_in_effect`) whose text differs from what the run read, as pending
        edits: a reopened episode shows, re-runs and undoes what the log holds, so what the
        reviewer sees is what the next edit's old text will be."""
        pending = []
        for item in found:
            e = item.event
            read = self._read_text(run_id, e.key)
            if e.new_text != read and (e.scope != "probe" or item.holds_a_probe):  # a probe chain back at its start holds none
                original = e.old_text if e.action == "edit" else read  # what undoing it goes back to
                pending.append(PendingEdit(*e.key, original, e.new_text, e.scope, item.step, e.id, logged=True,
                                           action=e.action, note=log_note(e)))
        return pending

    def step_count(self, session: Session) -> int:
        """How many steps the open episode has."""
        run_id, instr_id = session.require_episode()
        return len(self._stored(run_id, instr_id).rollout.steps)

    def goto(self, session: Session, step: int) -> Session:
        """Move the open episode to ``step`` (clamped to the episode's steps)."""
        run_id, instr_id = session.require_episode()
        count = len(self._stored(run_id, instr_id).rollout.steps)
        session.step = max(1, min(count, int(step)))
        return session

    def screen(self, session: Session, occlusion_deltas: dict[int, float] | None = None,
               figures: bool = True) -> StepScreen:
        """What the replay view shows for the session's episode and step (``figures=False``:
        without the map, for updates that do not change it)."""
        context, stored = self._context(session)
        paths = {"reference": context.episode.path, "predicted": stored.rollout.path}
        if session.rerollout_path:
            paths["re-rollout"] = session.rerollout_path
        return step_screen(context, len(stored.rollout.steps), self._maps(context.episode.scan), paths,
                           session.overrides(), self.config.images, occlusion_deltas, figures,
                           self.ledger if session.show_ledger else None)

    def shown_caption(self, session: Session, candidate: int | None) -> str:
        """The caption a candidate of the open step shows (its pending edit as a re-run applies it:
        a probe over the view's correction, else what the run read): what the edit box starts from
        when the candidate is picked ("" for none)."""
        if candidate is None or session.instr_id is None:
            return ""
        context, _ = self._context(session)
        return shown_captions(context, session.overrides())[int(candidate)]

    def show_ledger(self, session: Session, shown: bool) -> Session:
        """Show (or hide) the world's ledger on the cards: which captions are truly corrupted and
        their true text. `EditError` on a dataset without a ledger (real R2R)."""
        if shown:
            self._require_ledger()
        session.show_ledger = bool(shown)
        return session

    def history(self, session: Session) -> list[list[Any]]:
        """The edit events of the views the open episode's steps show, oldest first, each with where
        it was made (`storage.episode_edits.episode_history`: a teammate's correction made from a sibling
        episode included, so the history explains every pending edit the log restored)."""
        if session.instr_id is None or session.run_id is None:
            return []
        entries = episode_history(self.db, session.run_id, session.instr_id)
        return history_table([entry.event for entry in entries], [entry.made_at for entry in entries])

    # ------------------------------------------------------------------ edits
    def apply_edit(self, session: Session, candidate: int | None, text: str, scope: str, author: str) -> Session:
        """Log an edit of a candidate's caption at the current step and make it pending."""
        run_id, instr_id = session.require_episode()
        if candidate is None:
            raise EditError("choose the candidate whose caption you want to edit")
        context, stored = self._context(session)
        if not 0 <= int(candidate) < len(context.panorama.candidates):
            raise EditError(f"candidate {candidate} is not offered at step {session.step}")
        return self._edit_views(session, stored, [(context.view_key(int(candidate)), check_caption(text, self.specials))], scope, author)

    def _edit_views(self, session: Session, stored: StoredEpisode, pairs: Sequence[tuple[tuple[str, str, int], str]],
                    scope: str, author: str) -> Session:
        """Log edits of views at the current step (each one's parent = its chain's head as the
        session saw it) in one transaction, all or none: a `StaleEditError` for one view someone
        edited since logs none of them; make them pending."""
        kind = "probe" if scope == "probe" else "correction"
        decision = stored.decision_id(session.step)
        edits = [NewEdit(*key, text, kind, session.heads.get((chain_name(kind, decision), *key)), decision_id=decision)
                 for key, text in pairs]  # stale if someone edited since
        for edit, event in zip(edits, record_edits(self.db, self.dataset, edits, author=author)):
            session.heads[edit.chain_key] = event.id
            session.add(PendingEdit(edit.scan, edit.viewpoint, edit.view, event.old_text, edit.new_text, kind,
                                    session.step, event.id))
        return session

    def newer_edits(self, session: Session) -> list[EditEvent]:
        """The log's events on the open episode's views this page has not seen (`storage.episode_edits.unseen_heads`:
        a teammate's edit, undo or import since it was opened, which a reload shows); [] with none open."""
        if session.instr_id is None or session.run_id is None:
            return []
        return unseen_heads(self.db, session.run_id, session.instr_id, session.heads)

    def log_key(self, session: Session) -> tuple[int, int]:
        """`storage.episode_edits.episode_log_key` of the open episode: the same while no event was
        logged on a view of its scan, by anyone (Replay's poll); (0, 0) with none open."""
        if session.instr_id is None or session.run_id is None:
            return 0, 0
        return episode_log_key(self.db, session.run_id, session.instr_id)

    def check_log_unmoved(self, session: Session) -> None:
        """`storage.episode_edits.check_episode_unmoved` of the open episode: a re-run must not leave out a teammate's edit."""
        run_id, instr_id = session.require_episode()
        check_episode_unmoved(self.db, run_id, instr_id, session.heads)

    # ------------------------------------------------------------------ blame
    def blame(self, session: Session) -> dict[str, Any]:
        """The blame of the open (failed) episode: the newest stored one (``langnav blame``), else
        computed now (flip search at the first wrong step, re-rollout under the best fix)."""
        run_id, instr_id = session.require_episode()
        found = episode_blame(self.db, run_id, instr_id)
        if found is not None:
            return {**found, "stored": True}
        decider = self.decider(run_id)
        stored = self._stored(run_id, instr_id)
        episode, index = self.dataset.episode(stored.split, instr_id)
        source = self._run_source(run_id)
        result = blame_episode(self.dataset, decider, decider, episode, index, stored.rollout, self.ledger,
                               captions=self._run_captions(run_id), options=source.options(), max_steps=source.max_steps())
        return {**result.as_dict(), "stored": False}

    def apply_blame_fix(self, session: Session, blame: dict[str, Any], author: str) -> Session:
        """Go to the blamed step and make the best fix's caption replacements pending edits there:
        corrections for a fix that could be the view's caption (restored, rule, rewrite), probes for a
        neutral or swapped caption — as blame re-rolled it. All are checked first and logged in one
        transaction: a refused fix (one view someone else edited since included) logs nothing and
        leaves the session where it was. `EditError` before any blame, and for a blame
        that found no fixing edit (saying so, not asking for a blame again)."""
        if not blame:
            raise EditError("no blame yet: click 'blame this failure' first")
        best = blame.get("best_edit")
        if not best:
            raise EditError(f"this failure's blame found no fixing edit at step {blame.get('step')} (no single caption edit "
                            "tried there makes the teacher's choice win): nothing to apply")
        previous = session.step
        session = self.goto(session, int(blame["step"]))
        try:
            context, stored = self._context(session)
            pairs = checked_replacements(session, context, [((item["scan"], item["viewpoint"], int(item["view"])), item["text"])
                                                         for item in best["overrides"]], self.specials)
            return self._edit_views(session, stored, pairs, edit_scope(best.get("kind", "")), author)
        except LangNavError:
            session.step = previous
            raise

    def apply_true_captions(self, session: Session, author: str) -> Session:
        """Make the ledger's true caption of every corrupted view of the current step a pending
        probe there (each logged as an edit), ready for 're-run decision'. `EditError` without a
        ledger, or when the step shows no corrupted caption (or already shows every true one)."""
        session.require_episode()
        context, stored = self._context(session)
        fixes = restore_edits(context, self._require_ledger())
        if not fixes:
            raise EditError(f"the ledger has every caption of step {session.step} as correct: nothing to restore")
        pairs = checked_replacements(session, context, [pair for edit in fixes for pair in edit.overrides], self.specials)
        return self._edit_views(session, stored, pairs, "probe", author)

    def _require_ledger(self) -> CaptionTruth:
        """The world's ledger; `EditError` on a dataset without one (real R2R)."""
        if self.ledger is None:
            raise EditError(f"{self.dataset.root} has no ledger/ of true captions (only generated worlds do)")
        return self.ledger

    def undo(self, session: Session, author: str) -> Session:
        """Take back the newest pending edit, so its view reads what the edit replaced: an undo
        event when the edit is its chain's latest event, else (a later undo sits on top) a new edit
        back to that text; `StaleEditError` when someone else edited the view meanwhile. When the
        view then still differs from what the run read and no pending edit of it in that scope is
        left, the log's state of the chain comes back as a pending edit, unless it is a probe chain
        back at its start (`EditInEffect.holds_a_probe`): what Replay shows is what the log holds."""
        run_id, instr_id = session.require_episode()
        edit = session.edits[-1] if session.edits else session.undo()
        if edit.event_id is None:
            session.undo()
            return session
        stored = self._stored(run_id, instr_id)
        decision = stored.decision_id(edit.step) if edit.scope == "probe" else None
        chain = (chain_name(edit.scope, decision), *edit.key)
        head = session.heads.get(chain)
        if head == edit.event_id and edit.action == "edit":
            event = undo_edit(self.db, edit.event_id, author=author)
        else:
            event = record_undo_edit(self.db, self.dataset, *edit.key, edit.original, scope=edit.scope, author=author,
                                     parent_id=head, decision_id=decision)
        session.undo()
        session.heads[chain] = event.id
        read = self._read_text(run_id, edit.key)
        back = probe_taken_back(self.db, event.id)  # a probe chain back at its start holds no probe
        if event.new_text != read and not back and all(e.slot != edit.slot for e in session.edits):
            session.add(PendingEdit(*edit.key, read, event.new_text, edit.scope, edit.step, event.id, logged=True,
                                    action=event.action, note=log_note(event)))
        return session

    def rerun_decision(self, session: Session) -> tuple[str, Any, dict[str, Any]]:
        """Re-decide the current step with the pending edits: (badge HTML, before/after figure, result)."""
        decider = self.decider(session.require_episode()[0])
        context, stored = self._context(session)
        self.check_log_unmoved(session)  # another page changed a view: re-run what the log holds
        if not session.edits:
            raise EditError("there are no pending edits: edit a caption first")
        result = redecide(decider, context, session.corrections(), "episode", probes=session.probes())
        record_counterfactual(self.db, stored.decision_id(session.step), session.applied_ids(context), result.after)
        before, after = probabilities(result.before), probabilities(result.after)
        read, edited = [c.answer for c in context.panorama.candidates], shown_captions(context, session.overrides())
        badge = flip_badge(result.flipped, choice_text(read, result.before.choice), choice_text(edited, result.after.choice))
        badge += rerun_greedy_line(result.after.as_dict()) + note_html(self.model_note(stored.run_id))
        changed = [i for i, (old, new) in enumerate(zip(read, edited)) if old != new]
        figure = comparison_figure(edited, before, after, f"Step {session.step}: before / after the edit", changed,
                                   (masked_positions(result.before.scores), masked_positions(result.after.scores)))
        return announced(badge), figure, {"flipped": result.flipped, "before": before, "after": after,
                               "choice_before": result.before.choice, "choice_after": result.after.choice}

    def rerun_from_here(self, session: Session) -> tuple[Session, str, Any]:
        """Roll the episode out again from the current step with the pending edits (logged)."""
        context, stored = self._context(session)
        self.check_log_unmoved(session)
        probes = session.probes_at(context)
        result = rerollout_from(context, self.run_policy(session.require_episode()[0]), session.corrections(),
                                probes=probes)
        decided = result.rollout.steps[session.step - 1] if len(result.rollout.steps) >= session.step else None
        after = {"choice": decided.choice, **decided.details} if decided else {"choice": None}
        record_counterfactual(self.db, stored.decision_id(session.step), session.applied_ids(context), after,
                              trajectory=result.rollout.trajectory, metrics=result.metrics.as_dict())
        session.rerollout_path = list(result.rollout.path)
        table = metrics_table({"original": result.original_metrics.as_dict(),
                               f"re-run from step {session.step}": result.metrics.as_dict()})
        if len(probes) < session.probe_count():
            table += note_html("Probes of other steps are not applied: a probe edits its own step's panorama only.")
        table += note_html(self.model_note(stored.run_id))
        paths = {"reference": context.episode.path, "predicted": stored.rollout.path, "re-rollout": result.rollout.path}
        figure = map_figure(self._maps(context.episode.scan), paths, context.episode.start, context.episode.goal,
                            context.observation.viewpoint)
        return session, announced(table), figure

    def explain(self, session: Session) -> dict[int, float]:
        """Caption occlusion at the current step, as the cards show it (pending edits applied):
        candidate index → Δ log p(choice)."""
        decider = self.decider(session.require_episode()[0])
        result = occlusion(decider, self._shown_context(session))
        return {i: influence.delta_logp for influence in result.influences for i in influence.candidates}

    def attributions(self, session: Session) -> list[tuple[str, float | None]]:
        """Integrated-gradients attributions of the current step's choice, as the cards show the
        step (pending edits applied, and then said first), as (word text, score scaled to [-1, 1])
        for a highlighted-text view: the instruction's words, then (after an unscored "…") the
        current step's; one scale for both (`attribution_view.shown_attribution`: sub-word tokens
        summed into whole words)."""
        return self.attribution_screen(session)[0]

    def attribution_screen(self, session: Session) -> tuple[list[tuple[str, float | None]], str]:
        """(`attributions`' pieces, `attribution_view.summary_html` of the same attributions): one
        integrated-gradients pass of the choice the model makes on the step as shown."""
        if not hasattr(self.policy, "model") or not hasattr(self.policy, "engine"):
            raise EditError("token attributions need a language model policy (start the studio with --model DIR)")
        policy, context = self.run_policy(session.require_episode()[0]), self._shown_context(session)
        choice = policy.decide(context.prompt, context.panorama).choice
        found = token_attributions(policy, context, candidate=choice)
        shown = shown_attribution(found, [c.answer for c in context.panorama.candidates], choice)
        pending = len(session.overrides())
        told: list[tuple[str, float | None]] = [(f"With your {pending} pending edit(s). ", None)] if pending else []
        pieces = told + [("Instruction: ", None)] + list(shown.instruction) + [("\n…\n", None)] + list(shown.step)
        return pieces, summary_html(shown)

    # ------------------------------------------------------------------ helpers
    def run_policy(self, run_id: int) -> Any:
        """The studio's policy deciding as run ``run_id`` did: an LM moves the agent by the run's
        reading (``greedy`` or ``score``), so re-decisions, re-rollouts and sweeps of a scored run
        follow the scores even when the studio was started with ``--decode greedy``."""
        decode = self._run_source(int(run_id)).decode
        with_decode = getattr(self.policy, "with_decode", None)
        return with_decode(decode) if with_decode is not None and decode in ("greedy", "score") else self.policy

    def model_note(self, run_id: int, what: str = "this re-run", command: str | None = None) -> str:
        """`app.studio.model_notes.model_note` of the run against the studio's model."""
        return model_note(run_id, self._run_source(int(run_id)), self.policy, self._policy_weights, what, command)

    def decider(self, run_id: int) -> Decider:
        """`run_policy`, checked to be able to re-decide a step (an LM, not a baseline)."""
        if not hasattr(self.policy, "decide"):
            raise EditError(f"policy {getattr(self.policy, 'name', '?')!r} gives no scores, so it cannot re-decide; "
                            "start the studio with an LM (--model DIR)")
        return self.run_policy(run_id)

    def _run(self, run_id: int) -> RunSummary:
        """The run, if it was made on the studio's dataset; else an `UnknownIdError` saying so
        (and how to open it)."""
        for run in list_runs(self.db):
            if run.id == int(run_id):
                if run.dataset_fingerprint != fingerprints(self.dataset)[0]:
                    raise UnknownIdError(other_dataset(run.id, run.dataset_path, self.dataset, "open it with langnav studio --data"))
                return run
        raise UnknownIdError(f"unknown run {run_id} in this database")

    def check_run(self, run_id: int) -> int:
        """``run_id`` if the studio can open it (a run of its dataset), else `UnknownIdError`."""
        return self._run(run_id).id

    def _stored(self, run_id: int, instr_id: str) -> StoredEpisode:
        return stored_episode(self.db, run_id, instr_id)

    def _context(self, session: Session) -> tuple[StepContext, StoredEpisode]:
        run_id, instr_id = session.require_episode()
        stored = self._stored(run_id, instr_id)
        episode, index = self.dataset.episode(stored.split, instr_id)
        source = self._run_source(run_id)
        context = step_context(self.dataset, episode, index, stored.rollout, session.step, self._run_captions(run_id),
                               options=source.options(), max_steps=source.max_steps())
        return context, stored

    def _shown_context(self, session: Session) -> StepContext:
        """The current step as its cards show it: the run's context with the pending edits applied."""
        context, _ = self._context(session)
        return edited_context(context, session.corrections(), "episode", session.probes()) if session.edits else context

    def _captions_of_run(self, run_id: int) -> CaptionSource | None:
        """The captions a stored run read (None: the dataset's own; see `RunSource.captions`)."""
        return self._run_source(run_id).captions(self.dataset)

    def _read_text(self, run_id: int, key: tuple[str, str, int]) -> str:
        """The caption run ``run_id`` read for a view (its own captions, else the dataset's)."""
        return (self._run_captions(run_id) or self.dataset.captions).caption(*key).global_cap

    def _map(self, scan: str) -> TopDownMap:
        return topdown_map(self.dataset.graph(scan))


__all__ = ["Studio", "choice_label"]
