"""Training sequences from demonstrations: token ids plus labels on answer tokens only.

``labels[i]`` is the token to predict *at* position ``i`` (already shifted), ``-100`` elsewhere:
the answer's tokens and then the end-of-sequence token are supervised, the prompt is not. The
tokens are exactly those the decision engine scores at inference: the prompt's ids (with BOS,
without an end-of-sequence token the tokenizer appends: `core.policy.tokens`) followed by
`answer_ids` (answer tokenised after ``You chose:\\n``).

Packing (LANGNAV_FORMAT §8): when a step's prompt + answer is a prefix of the next step's prompt
(always so with ρ = 0, and along every run of teacher actions with ρ > 0), the steps of that run
become one sequence — the last step's prompt + answer — supervised on every answer span, with the
end-of-answer target placed at the answer's last token (where the next step's text begins).
Causal attention makes this exactly equivalent to the per-step examples; each packed run is
verified token by token and falls back to per-step examples where tokenisation would differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from core.policy.tokens import appended_specials, prompt_ids
from core.prompting.template import ANSWER_TAIL
from core.training.demonstrations import DemoRecord

IGNORE = -100


@dataclass(frozen=True)
class TrainingSequence:
    """One training row: ``ids`` and ``labels`` of equal length; ``steps`` records it covers."""

    ids: tuple[int, ...]
    labels: tuple[int, ...]
    steps: int

    @property
    def supervised(self) -> int:
        return sum(1 for label in self.labels if label != IGNORE)


class AnswerTokens:
    """`answer_ids` with a memo: the same rule as `core.policy.engine.DecisionEngine.answer_ids`."""

    def __init__(self, tokenizer: Any):
        self.tokenizer = tokenizer
        self.tail = tokenizer(ANSWER_TAIL, add_special_tokens=False)["input_ids"]
        self.memo: dict[str, list[int]] = {}

    def __call__(self, answer: str) -> list[int]:
        if answer not in self.memo:
            joint = self.tokenizer(ANSWER_TAIL + answer, add_special_tokens=False)["input_ids"]
            if joint[: len(self.tail)] == self.tail:
                self.memo[answer] = list(joint[len(self.tail):])
            else:
                self.memo[answer] = list(self.tokenizer(answer, add_special_tokens=False)["input_ids"])
        return self.memo[answer]


def chains(records: Sequence[DemoRecord]) -> list[list[DemoRecord]]:
    """Group consecutive records into runs where prompt + answer prefixes the next prompt."""
    runs: list[list[DemoRecord]] = []
    for record in records:
        last = runs[-1][-1] if runs else None
        if (last is not None and last.instr_id == record.instr_id and last.step + 1 == record.step
                and record.prompt.startswith(last.prompt + last.answer)):
            runs[-1].append(record)
        else:
            runs.append([record])
    return runs


def build_sequences(records: Sequence[DemoRecord], tokenizer: Any, pack: bool = True,
                    max_length: int | None = None) -> tuple[list[TrainingSequence], dict[str, int]]:
    """Training sequences of ``records`` and counts (``sequences``, ``steps``, ``unpacked``
    — steps that could not be packed —, ``dropped`` — steps longer than ``max_length``)."""
    answers = AnswerTokens(tokenizer)
    eos, appended = tokenizer.eos_token_id, appended_specials(tokenizer)
    stats = {"sequences": 0, "steps": 0, "unpacked": 0, "dropped": 0}
    out: list[TrainingSequence] = []
    for run in chains(records) if pack else [[r] for r in records]:
        prompts = prompt_ids(tokenizer, [r.prompt for r in run], appended)
        packed = _packed(run, prompts, answers, eos) if len(run) > 1 else None
        if packed is None:
            stats["unpacked"] += len(run) if len(run) > 1 else 0
            rows = [_packed([r], [p], answers, eos) for r, p in zip(run, prompts)]
        else:
            rows = [packed]
        for row in rows:
            if max_length is not None and len(row.ids) > max_length:
                stats["dropped"] += row.steps
                continue
            out.append(row)
            stats["sequences"] += 1
            stats["steps"] += row.steps
    return out, stats


def _packed(run: Sequence[DemoRecord], prompts: Sequence[Sequence[int]], answers: AnswerTokens, eos: int) -> TrainingSequence | None:
    """The run as one sequence, or None if some step's tokens are not a prefix of the last's."""
    ids = list(prompts[-1]) + answers(run[-1].answer)
    labels = [IGNORE] * len(ids)
    for record, prompt in zip(run, prompts):
        answer = answers(record.answer)
        start, end = len(prompt), len(prompt) + len(answer)
        if ids[:start] != list(prompt) or ids[start:end] != answer:
            return None
        # position i predicts token i+1: the answer, then EOS at the answer's last token
        targets = answer + [eos]
        for offset, target in enumerate(targets):
            labels[start - 1 + offset] = target
    return TrainingSequence(tuple(ids), tuple(labels), len(run))
