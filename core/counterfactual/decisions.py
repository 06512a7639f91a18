"""What the counterfactual core needs from a decision, and nothing more.

The LM area's ``Decision`` (``core.policy.decision``) carries ``scores`` (one per candidate in
candidate order, then Stop, each with ``index`` (candidate index or None for Stop), ``answer``,
``logp_sum``, ``probability``), ``choice`` (candidate index or None = stop) and ``as_dict()``.
Anything with those members works here: a tiny real LM in tests, the shipped model in the studio.
This module stays torch-free.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, Sequence, runtime_checkable

from core.policy.decision import MASKED_LOGP
from core.prompting.template import Panorama


class OptionScore(Protocol):
    """One scored option: a candidate (``index``) or Stop (``index is None``)."""

    index: int | None
    probability: float
    logp_sum: float


class DecisionLike(Protocol):
    """The members of a decision the counterfactual core reads."""

    choice: int | None
    scores: Sequence[OptionScore]

    def as_dict(self) -> dict[str, Any]: ...


@runtime_checkable
class Decider(Protocol):
    """Anything that decides a step from its exact prompt and panorama (``LMPolicy`` does)."""

    def decide(self, prompt: str, panorama: Panorama) -> DecisionLike: ...


def option_probability(decision: DecisionLike, index: int | None) -> float:
    """Probability the decision gives to candidate ``index`` (None = Stop); 0.0 if not scored."""
    for score in decision.scores:
        if score.index == index:
            return float(score.probability)
    return 0.0


def option_logp(decision: DecisionLike, index: int | None) -> float:
    """Normalised log-probability of an option (log of its softmax share); -inf if absent or 0."""
    probability = option_probability(decision, index)
    return math.log(probability) if probability > 0 else -math.inf


def masked_positions(scores: Sequence[Any]) -> set[int]:
    """Positions (score order: candidates, then Stop) of the options whose answer needs a token
    the model masks (logit -inf: probability exactly 0, ``logp_sum`` stored as
    `core.policy.decision.MASKED_LOGP`); ``scores`` are `OptionScore`s or their stored dicts."""
    sums = [s.get("logp_sum") if isinstance(s, dict) else getattr(s, "logp_sum", None) for s in scores]
    return {i for i, value in enumerate(sums) if isinstance(value, (int, float)) and value <= MASKED_LOGP}


def option_masked(decision: DecisionLike, index: int | None) -> bool:
    """Whether the decision's option ``index`` (None = Stop) needs a token the model masks (its
    probability exactly 0, `masked_positions`); False when it is not scored."""
    position = next((i for i, s in enumerate(decision.scores) if s.index == index), None)
    return position is not None and position in masked_positions(decision.scores)


def probabilities(decision: DecisionLike) -> list[float]:
    """Probabilities in score order (candidates in candidate order, then Stop)."""
    return [float(s.probability) for s in decision.scores]


def choice_label(choice: int | None) -> str:
    """``"stop"`` or the candidate index as text (for summaries and tables)."""
    return "stop" if choice is None else str(choice)


def brief(decision: DecisionLike) -> dict[str, Any]:
    """A small JSON-serialisable view of a decision: choice and per-option probabilities."""
    return {"choice": decision.choice,
            "probabilities": [{"index": s.index, "probability": float(s.probability)} for s in decision.scores]}
