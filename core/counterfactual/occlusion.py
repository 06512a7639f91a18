"""Caption occlusion: how much each caption of a step supports the decision taken there.

For each distinct caption of the step (candidates that share a view share one caption), the
caption is replaced by a neutral text and the step re-decided; the score is
``Δ log p(choice) = log p_occluded(choice) − log p_original(choice)`` with p the softmax share of
the chosen option (a candidate index, or Stop). Negative = the caption supported the choice.
Cost: N + 1 decisions for N distinct captions. Faithful by construction, cheap on CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from core.counterfactual.context import StepContext
from core.counterfactual.decisions import Decider, DecisionLike, option_logp, option_probability
from core.counterfactual.redecision import Scope, redecide
from core.errors import ConfigError
from core.world.captions import ViewKey

NEUTRAL_CAPTION = "a view"


@dataclass(frozen=True)
class CaptionInfluence:
    """Occlusion result of one caption: the view, the candidates showing it, and the effect."""

    key: ViewKey
    candidates: tuple[int, ...]
    caption: str
    delta_logp: float
    probability_before: float
    probability_after: float
    choice_after: int | None

    def as_dict(self) -> dict[str, Any]:
        return {"scan": self.key[0], "viewpoint": self.key[1], "view": self.key[2],
                "candidates": list(self.candidates), "caption": self.caption,
                "delta_logp": _finite(self.delta_logp), "probability_before": self.probability_before,
                "probability_after": self.probability_after, "choice_after": self.choice_after}


@dataclass(frozen=True)
class Occlusion:
    """All captions of one step, in candidate order, with the decision they were measured against."""

    step: int
    choice: int | None
    neutral: str
    decision: DecisionLike
    influences: tuple[CaptionInfluence, ...]

    def ranked(self) -> list[CaptionInfluence]:
        """Strongest support for the choice first (most negative Δ log p)."""
        return sorted(self.influences, key=lambda i: i.delta_logp)

    def of_candidate(self, index: int) -> CaptionInfluence:
        """The influence of the caption shown by candidate ``index``."""
        return next(i for i in self.influences if index in i.candidates)

    def as_dict(self) -> dict[str, Any]:
        return {"step": self.step, "choice": self.choice, "neutral": self.neutral,
                "influences": [i.as_dict() for i in self.influences]}


def occlusion(
    decider: Decider, context: StepContext, neutral: str = NEUTRAL_CAPTION, scope: Scope = "decision",
    before: DecisionLike | None = None,
) -> Occlusion:
    """Occlude each distinct caption of ``context``'s step in turn (N + 1 decisions).

    The choice measured is the decider's own choice on the unedited step (``before``, decided
    here when not given). ``scope`` defaults to the one-decision probe: history text untouched.
    """
    if not neutral.strip() or "\n" in neutral:
        raise ConfigError("neutral", neutral, "a non-empty one-line caption, e.g. 'a view'")
    decision = before if before is not None else decider.decide(context.prompt, context.panorama)
    choice = decision.choice
    base = option_logp(decision, choice)
    influences = []
    for key in context.view_keys():
        after = redecide(decider, context, {key: neutral}, scope, before=decision).after
        influences.append(CaptionInfluence(
            key, tuple(context.candidates_of(key)), context.caption_text(key), option_logp(after, choice) - base,
            option_probability(decision, choice), option_probability(after, choice), after.choice))
    return Occlusion(context.step, choice, neutral, decision, tuple(influences))


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
