"""A deterministic decider that implements the real decision interface (a fake, not a mock).

It scores each candidate by how many content words its caption shares with the instruction
(read back from the exact prompt), Stop by a constant, and returns real
`core.policy.decision.Decision` objects (softmax over the scores, ``mode="score"``). Because the
rule is known, tests can predict exactly which edits flip a decision. It is also a `Policy`.
"""

from __future__ import annotations

import re

from core.policy.base import Action, Observation
from core.policy.decision import Decision, option_scores
from core.prompting.answers import parse_panorama_answer
from core.prompting.template import STOP_ANSWER, Panorama

STOP_SCORE = 0.5


def instruction_of(prompt: str) -> str:
    """The instruction block of a LangNav prompt."""
    return prompt.split("### Instruction:\n", 1)[1].split("\n\n### Trajectory:\n", 1)[0]


def content_words(text: str) -> set[str]:
    return {w for w in re.findall(r"[a-z]+", text.lower()) if len(w) > 3}


def overlap(prompt: str, caption: str) -> float:
    return float(len(content_words(caption) & content_words(instruction_of(prompt))))


class OverlapDecider:
    """Score = shared content words with the instruction; Stop = 0.5. Counts its decisions."""

    name = "overlap"

    def __init__(self) -> None:
        self.calls = 0

    def decide(self, prompt: str, panorama: Panorama) -> Decision:
        self.calls += 1
        options = [(i, c.answer) for i, c in enumerate(panorama.candidates)] + [(None, STOP_ANSWER)]
        logps = [(overlap(prompt, text), 1) for _, text in options[:-1]] + [(STOP_SCORE, 1)]
        scores = option_scores(options, logps)
        best = max(scores, key=lambda s: s.logp_sum)  # first maximum: candidate order wins ties
        text = best.answer
        return Decision("score", scores, text, parse_panorama_answer(text, panorama), len(prompt))

    def reset(self, episode, instruction_index: int) -> None:
        pass

    def act(self, observation: Observation) -> Action:
        decision = self.decide(observation.prompt, observation.panorama)
        return Action(decision.choice, decision.as_dict())
