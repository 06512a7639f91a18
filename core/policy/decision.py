"""What one LM decision says: both readings (greedy text and scored options) in one object.

Torch-free, so the counterfactual area, storage and the studio can build, read and compare
decisions without importing the model. `Decision.as_dict()` is what `Action.details` and the
results file's per-step records carry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from core.errors import ConfigError
from core.prompting.answers import ParsedAnswer

DECODE_MODES = ("greedy", "score")


def check_decode(mode: str) -> str:
    """``mode`` if it is a decode mode, else a `ConfigError` naming the options."""
    if mode not in DECODE_MODES:
        raise ConfigError("decode", mode, f"one of {', '.join(DECODE_MODES)}")
    return mode


#: ``logp_sum`` and ``logp_mean`` of an option whose answer needs a token the model masks (logit
#: -inf, so log p = log 0): a finite stand-in for -inf, which JSON cannot hold, below every log
#: probability of finite float32 logits (≥ -6.8e38 a token); its probability is exactly 0
MASKED_LOGP = -1e300


@dataclass(frozen=True)
class OptionScore:
    """One option of a step: candidate ``index`` (None = ``Stop``), the answer text that selects
    it, log p(answer tokens + end of answer | prompt) summed and per token, and its probability
    (softmax of ``logp_sum`` over all options of the step). An answer that needs a masked token
    (log p -inf) has probability 0 and both log p's `MASKED_LOGP`."""

    index: int | None
    answer: str
    logp_sum: float
    logp_mean: float
    n_tokens: int
    probability: float

    def as_dict(self) -> dict[str, Any]:
        return {"index": self.index, "answer": self.answer, "logp_sum": self.logp_sum,
                "logp_mean": self.logp_mean, "n_tokens": self.n_tokens, "probability": self.probability}


def option_scores(answers: Sequence[tuple[int | None, str]], logps: Sequence[tuple[float, int]]) -> tuple[OptionScore, ...]:
    """Options with probabilities: ``answers[i]`` = (index, text), ``logps[i]`` = (sum, n_tokens).

    Candidates that share a caption get equal scores and each keeps its own share of the mass.
    A sum of -inf (the answer needs a token the model masks) is probability 0, `MASKED_LOGP`;
    at least one option must have a finite sum (`core.policy.lm.check_finite`).
    """
    top = max(s for s, _ in logps)
    weights = [math.exp(s - top) if s != -math.inf else 0.0 for s, _ in logps]
    total = sum(weights)
    return tuple(
        OptionScore(index, text, float(s), float(s) / n, n, w / total) if s != -math.inf
        else OptionScore(index, text, MASKED_LOGP, MASKED_LOGP, n, 0.0)
        for (index, text), (s, n), w in zip(answers, logps, weights)
    )


@dataclass(frozen=True)
class Decision:
    """One decision with both readings.

    * greedy (LangNav-faithful): ``greedy_text`` generated up to 100 new tokens (stopping at the
      end-of-sequence token or a newline), read per LANGNAV_FORMAT §7 into ``greedy_parse``;
    * scored: ``scores``, one per candidate in candidate order and then ``Stop``.

    ``choice`` is the candidate index (None = stop) of the reading that ``mode`` selects.
    ``truncated_tokens`` > 0 means the prompt was longer than the model's context and that many
    of the oldest trajectory tokens were dropped (see `core.policy.engine`).
    """

    mode: str
    scores: tuple[OptionScore, ...]
    greedy_text: str
    greedy_parse: ParsedAnswer
    prompt_tokens: int
    truncated_tokens: int = 0

    @property
    def ranked(self) -> list[OptionScore]:
        """Options best first (ties keep candidate order, so the first duplicate wins)."""
        return sorted(self.scores, key=lambda s: -s.logp_sum)

    @property
    def scored_choice(self) -> int | None:
        """Candidate index of the most probable option (None = ``Stop``)."""
        return self.ranked[0].index

    @property
    def chosen_answer(self) -> str:
        """The answer text of `choice` (the reading ``mode`` selects): its candidate's caption, or
        ``Stop`` (a greedy answer that matched no caption is executed as a stop, §7)."""
        return next(s.answer for s in self.scores if s.index == self.choice)

    @property
    def runner_up(self) -> OptionScore | None:
        """The most probable option whose answer text differs from `choice`'s (None when there is
        none): candidates that read the same caption (a shared view, LANGNAV_FORMAT §3) are one
        answer to the model, so the first of them is not the other's runner-up. In greedy mode
        the choice need not be the most probable option, so the runner-up may outscore it."""
        chosen = self.chosen_answer
        return next((s for s in self.ranked if s.answer != chosen), None)

    @property
    def margin(self) -> float:
        """How much more probable `choice`'s answer text is than the runner-up's, each text counted
        once (`text_probability`; 1.0 with no runner-up): in [-1, 1], negative when a greedy choice
        is less probable than another option (the two readings disagree). ``probability`` gives
        every candidate its text's full weight, so candidates sharing a caption tie there; counting
        the text once, a model sure of a caption two candidates share has a margin near 1, not 0
        (which of the two is moved to is then candidate order's doing, LANGNAV_FORMAT §7, shown by
        the studio's identical-caption tag)."""
        runner = self.runner_up
        return self.text_probability(self.chosen_answer) - (self.text_probability(runner.answer) if runner else 0.0)

    def text_probability(self, answer: str) -> float:
        """Probability of the answer text ``answer`` in a softmax over the step's distinct answer
        texts (a caption that several candidates share counted once); 0.0 for a text not offered."""
        logps = {s.answer: s.logp_sum for s in self.scores}  # duplicates of a text carry one score
        if answer not in logps:
            return 0.0
        top = max(logps.values())
        return math.exp(logps[answer] - top) / sum(math.exp(v - top) for v in logps.values())

    @property
    def choice(self) -> int | None:
        return self.greedy_parse.candidate if self.mode == "greedy" else self.scored_choice

    def probability_of(self, index: int | None) -> float:
        """Probability of the option with candidate ``index`` (None = ``Stop``)."""
        return next(s.probability for s in self.scores if s.index == index)

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (what rollouts and results files keep per step). ``runner_up`` is
        the runner-up's candidate index, None both for ``Stop`` and for no runner-up; its
        ``runner_up_answer`` ("Stop", a caption, or None when there is none) tells them apart."""
        runner = self.runner_up
        return {
            "mode": self.mode, "choice": self.choice, "scored_choice": self.scored_choice,
            "runner_up": runner.index if runner else None,
            "runner_up_answer": runner.answer if runner else None, "margin": self.margin,
            "greedy_text": self.greedy_text, "greedy_kind": self.greedy_parse.kind,
            "greedy_choice": self.greedy_parse.candidate,
            "scores": [s.as_dict() for s in self.scores],
            "prompt_tokens": self.prompt_tokens, "truncated_tokens": self.truncated_tokens,
        }
