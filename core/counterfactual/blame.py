"""Caption blame of one failed episode.

At the first step where the recorded choice leaves the teacher's path: occlusion of every
caption, a flip search over candidate edits, and — for the best fix — a re-rollout from that
step under the edit. *Blamed* captions are chosen without ground truth: the views edited by the
best truth-free fix, else the caption whose occlusion most lowers the (wrong) choice; none at a
step the decider, re-run, no longer gets wrong.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Sequence

from core.counterfactual.context import StepContext, context_summary, step_context
from core.counterfactual.decisions import Decider, option_masked, option_probability
from core.counterfactual.edits import EDIT_KINDS, CandidateEdit, candidate_edits, room_mentions
from core.counterfactual.occlusion import NEUTRAL_CAPTION, Occlusion, occlusion
from core.counterfactual.redecision import Rerollout, rerollout_from
from core.counterfactual.rules import Rule
from core.counterfactual.search import FlipSearch, flip_search
from core.counterfactual.truth import CaptionTruth, shown_corruption
from core.errors import LangNavError
from core.eval.metrics import score_path
from core.eval.rollout import MAX_STEPS, EpisodeRollout, policy_prompt_options
from core.policy.base import Policy
from core.prompting.template import PromptOptions
from core.world.captions import CaptionSource, ViewKey
from core.world.dataset import Dataset
from core.world.episodes import Episode

_STOPWORDS = frozenset("a an the of with and in on to at by for from is are there it its this that some two three "
                       "near next into over under up down".split())


class NothingToBlameError(LangNavError):
    """The episode never leaves the teacher's path (or succeeded): there is no wrong step."""


@dataclass(frozen=True)
class EpisodeBlame:
    """Blame of one failed episode at its first wrong step."""

    context: StepContext
    occlusion: Occlusion
    search: FlipSearch
    rerollout: Rerollout | None
    blamed: tuple[ViewKey, ...]
    blame_source: str  # "flip" (a truth-free fix edits these views) or "occlusion"
    corrupted: tuple[ViewKey, ...]  # views of the step that read a caption the truth marks wrong (empty without truth)
    blamed_rooms: tuple[str | None, ...]  # true room type of each blamed view, else the room its caption names

    @property
    def instr_id(self) -> str:
        return self.context.instr_id

    @property
    def step(self) -> int:
        return self.context.step

    @property
    def reproduced(self) -> bool:
        """The decider, re-run on the unedited step, makes the recorded (wrong) choice again."""
        return self.search.before.choice == self.context.recorded_choice

    @property
    def fixable(self) -> bool:
        """Some single edit makes the decider take the teacher's choice at the first wrong step
        (which it did not take unedited)."""
        return self.search.best is not None and self.search.before.choice != self.context.teacher_choice

    @property
    def rerollout_success(self) -> bool:
        return bool(self.rerollout and self.rerollout.success)

    @property
    def culprits(self) -> tuple[ViewKey, ...]:
        """The corrupted views whose true caption alone, restored, makes the decider take the
        teacher's choice it did not take unedited (the causal ground truth of the step), as found
        by the flip search's restore edits: empty without truth or when the search tried none."""
        if self.search.before.choice == self.context.teacher_choice:
            return ()
        found = {key for o in self.search.outcomes if o.fixed and o.edit.kind == "restore" for key in o.edit.keys()}
        return tuple(key for key in self.corrupted if key in found)

    @property
    def blame_basis(self) -> str:
        """What chose the blamed views: the kind of the truth-free fix that edits them
        (``neutralise``, ``swap``, ``rule``, ``rewrite``), or ``occlusion``."""
        return self.search.best_without_truth.edit.kind if self.blame_source == "flip" else "occlusion"

    def blamed_captions(self) -> list[str]:
        return [self.context.caption_text(key) for key in self.blamed]

    def blamed_words(self) -> list[str]:
        """Content words of the blamed captions (lower-case, stopwords dropped)."""
        words = []
        for text in self.blamed_captions():
            words += [w for w in re.findall(r"[a-z]+", text.lower()) if w not in _STOPWORDS and len(w) > 2]
        return words

    def as_dict(self) -> dict[str, Any]:
        best = self.search.best
        return {
            "instr_id": self.instr_id, "scan": self.context.episode.scan, "step": self.step,
            "context": context_summary(self.context),
            "choice": self.search.before.choice, "teacher_choice": self.context.teacher_choice,
            "p_teacher_before": option_probability(self.search.before, self.context.teacher_choice),
            "p_teacher_after": best.p_teacher_after if best else None,
            "p_teacher_before_masked": option_masked(self.search.before, self.context.teacher_choice),
            "p_teacher_after_masked": option_masked(best.after, self.context.teacher_choice) if best else None,
            "reproduced": self.reproduced, "fixable": self.fixable, "best_edit": best.edit.as_dict() if best else None,
            "rerollout_success": self.rerollout_success,
            "rerollout": self.rerollout.as_dict() if self.rerollout else None,
            "occlusion": self.occlusion.as_dict(), "search": self.search.as_dict(),
            "blamed": [{"scan": k[0], "viewpoint": k[1], "view": k[2], "caption": c}
                       for k, c in zip(self.blamed, self.blamed_captions())],
            "blame_source": self.blame_source, "blamed_rooms": list(self.blamed_rooms),
            "corrupted": [{"scan": k[0], "viewpoint": k[1], "view": k[2]} for k in self.corrupted],
        }


def failed_at_step(dataset: Dataset, episode: Episode, recorded: EpisodeRollout) -> int | None:
    """The first wrong step of a *failed* rollout, or None when it succeeded or never left the path."""
    if score_path(dataset.graph(episode.scan), recorded.path, episode.path).sr > 0:
        return None
    return recorded.first_wrong_step


def blame_episode(
    dataset: Dataset, decider: Decider, policy: Policy | None, episode: Episode, instruction_index: int,
    recorded: EpisodeRollout, truth: CaptionTruth | None = None, rules: Sequence[Rule] = (),
    captions: CaptionSource | None = None, options: PromptOptions | None = None,
    kinds: Sequence[str] = EDIT_KINDS, neutral: str = NEUTRAL_CAPTION, max_steps: int = MAX_STEPS,
) -> EpisodeBlame:
    """Blame one failed rollout (see the module docstring).

    ``policy`` re-rolls the episode from the first wrong step under the best fix (None: skip).
    ``options`` (the prompt layout the run was made with) None: the decider's own layout
    (`core.eval.rollout.policy_prompt_options`: an LM policy's is the one it was trained with).
    When the decider, re-run on the step, already takes the teacher's choice (the recorded wrong
    choice is not reproduced: another model or decode mode), no edit is tried and there is no
    best fix: every edit would "fix" a step that is not wrong.
    Raises `NothingToBlameError` for a successful rollout or one that never left the path.
    """
    step = failed_at_step(dataset, episode, recorded)
    if step is None:
        raise NothingToBlameError(f"episode {recorded.instr_id} succeeded or never left the teacher's path: nothing to blame")
    options = policy_prompt_options(decider, options)
    context = step_context(dataset, episode, instruction_index, recorded, step, captions, options, max_steps)
    before = decider.decide(context.prompt, context.panorama)
    occluded = occlusion(decider, context, neutral, "episode", before=before)
    wrong = before.choice != context.teacher_choice  # else every edit "fixes" it: nothing to search
    edits = candidate_edits(context, truth, rules, kinds, neutral)
    search = flip_search(decider, context, edits if wrong else [], before=before)
    best = search.best
    again = _rerolled(context, policy, best.edit) if best and policy is not None else None
    blamed, source = _blamed(search, occluded, wrong)
    corrupted = tuple(k for k in context.view_keys() if shown_corruption(truth, k, context.caption_text(k)))
    rooms = tuple(_room(context, truth, key) for key in blamed)
    return EpisodeBlame(context, occluded, search, again, blamed, source, corrupted, rooms)


def _rerolled(context: StepContext, policy: Policy, edit: CandidateEdit) -> Rerollout:
    """The episode re-rolled from the blamed step under ``edit``: a caption correction's view
    everywhere (later visits and the history included), a probe's (a neutral or swapped caption)
    at that step only — as the studio's re-run from here applies the fix it makes of it."""
    if edit.is_correction:
        return rerollout_from(context, policy, edit.mapping())
    return rerollout_from(context, policy, probes=edit.mapping())


def _room(context: StepContext, truth: CaptionTruth | None, key: ViewKey) -> str | None:
    known = truth.room_type(key) if truth else None
    return known or next(iter(room_mentions(context.caption_text(key))), None)


def _blamed(search: FlipSearch, occluded: Occlusion, wrong: bool) -> tuple[tuple[ViewKey, ...], str]:
    """The views the best truth-free fix edits, else the caption whose occlusion most lowers the
    wrong choice; none where the re-decided step is not wrong (it takes the teacher's choice: the
    occlusion there ranks the captions that most support the right choice, no culprit)."""
    if not wrong:
        return (), "occlusion"
    fix = search.best_without_truth
    if fix is not None:
        return tuple(fix.edit.keys()), "flip"
    ranked = occluded.ranked()
    return ((ranked[0].key,), "occlusion") if ranked else ((), "occlusion")
