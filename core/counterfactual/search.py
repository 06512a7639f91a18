"""Flip search: try candidate edits of one step and find those that make the decider take the
teacher's choice.

Every edit is one re-decision of the step on the text blame's re-rollout (`rerollout_from`) and
the studio's re-run show it: a caption correction (`CandidateEdit.is_correction`) with
``scope="episode"``, history included; a neutral or swapped caption as a probe of this step's
panorama alone (``scope="decision"``), whatever ``scope`` says. An outcome *fixes* the step when
the edited decision equals the teacher's choice — so on a step whose unedited decision already
is the teacher's, nearly every edit "fixes" it: search only wrong steps (`core.counterfactual.blame`
tries no edit on a step it does not reproduce).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from core.counterfactual.context import StepContext
from core.counterfactual.decisions import Decider, DecisionLike, brief, option_masked, option_probability
from core.counterfactual.edits import EDIT_KINDS, CandidateEdit
from core.counterfactual.redecision import Scope, redecide


@dataclass(frozen=True)
class EditOutcome:
    """One tried edit: the decision after it and the teacher's probability before and after;
    ``p_teacher_before_masked`` / ``p_teacher_after_masked``: the teacher's option needs a token
    the model masks in the decision before / after the edit (`option_masked`: its probability is
    exactly 0, not merely small)."""

    edit: CandidateEdit
    choice_after: int | None
    p_teacher_before: float
    p_teacher_after: float
    flipped: bool
    fixed: bool
    after: DecisionLike
    p_teacher_before_masked: bool = False
    p_teacher_after_masked: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {"edit": self.edit.as_dict(), "choice_after": self.choice_after, "flipped": self.flipped,
                "fixed": self.fixed, "p_teacher_before": self.p_teacher_before,
                "p_teacher_after": self.p_teacher_after, "p_teacher_before_masked": self.p_teacher_before_masked,
                "p_teacher_after_masked": self.p_teacher_after_masked, "after": brief(self.after)}


@dataclass(frozen=True)
class FlipSearch:
    """All outcomes of one step's search, in the order tried."""

    step: int
    teacher_choice: int | None
    before: DecisionLike
    outcomes: tuple[EditOutcome, ...]
    seconds: float

    @property
    def fixes(self) -> list[EditOutcome]:
        """Edits that lead to the teacher's choice, best first (see `best`)."""
        return sorted((o for o in self.outcomes if o.fixed), key=_rank)

    @property
    def best(self) -> EditOutcome | None:
        """The fix with the highest teacher probability after the edit (ties: kind order), or None."""
        fixes = self.fixes
        return fixes[0] if fixes else None

    @property
    def best_without_truth(self) -> EditOutcome | None:
        """The best fix among edits that do not read ground truth (what blame can be scored on)."""
        return next((o for o in self.fixes if not o.edit.uses_truth), None)

    def as_dict(self, limit: int | None = 10) -> dict[str, Any]:
        """JSON view: the best fix, counts, and the ``limit`` best outcomes (fixes first)."""
        ordered = sorted(self.outcomes, key=lambda o: (not o.fixed, _rank(o)))
        best = self.best
        return {"step": self.step, "teacher_choice": self.teacher_choice, "before": brief(self.before),
                "tried": len(self.outcomes), "fixes": len(self.fixes), "seconds": self.seconds,
                "best": best.as_dict() if best else None,
                "outcomes": [o.as_dict() for o in ordered[:limit]]}


def _rank(outcome: EditOutcome) -> tuple[float, int]:
    return (-outcome.p_teacher_after, EDIT_KINDS.index(outcome.edit.kind))


def flip_search(
    decider: Decider, context: StepContext, edits: Sequence[CandidateEdit], before: DecisionLike | None = None,
    stop_at_first: bool = False, scope: Scope = "episode", on_edit: Callable[[EditOutcome], None] | None = None,
) -> FlipSearch:
    """Re-decide the step under each edit (in order; a probe kind with ``scope="decision"``, see the
    module docstring); ``stop_at_first`` ends at the first fix.

    The target is the context's teacher choice (None = stop). ``on_edit`` sees each outcome.
    """
    started = time.perf_counter()
    first = before if before is not None else decider.decide(context.prompt, context.panorama)
    teacher = context.teacher_choice
    p_before, masked_before = option_probability(first, teacher), option_masked(first, teacher)
    outcomes = []
    for edit in edits:
        edit_scope = scope if edit.is_correction else "decision"  # a probe: this panorama only, as `_rerolled` applies it
        after = redecide(decider, context, edit.mapping(), edit_scope, before=first).after
        outcome = EditOutcome(edit, after.choice, p_before, option_probability(after, teacher),
                              after.choice != first.choice, after.choice == teacher, after,
                              masked_before, option_masked(after, teacher))
        outcomes.append(outcome)
        if on_edit:
            on_edit(outcome)
        if stop_at_first and outcome.fixed:
            break
    return FlipSearch(context.step, teacher, first, tuple(outcomes), time.perf_counter() - started)
