"""Reading the LM's generated answer (LANGNAV_FORMAT §7)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

from core.prompting.template import Panorama

AnswerKind = Literal["move", "stop", "unmatched"]


@dataclass(frozen=True)
class ParsedAnswer:
    """What the generated text means: a move to ``candidate`` (an index), a stop, or no match
    (which LangNav executes as a stop). ``text`` is the normalised first line."""

    kind: AnswerKind
    text: str
    candidate: int | None = None

    @property
    def is_stop(self) -> bool:
        return self.candidate is None


def normalise_answer(generated: str) -> str:
    """First line, stripped, lower-cased, ``</s>`` removed."""
    return generated.split("\n", 1)[0].strip().lower().replace("</s>", "")


def reads_as_stop(text: str) -> bool:
    """Whether ``text``, read as the model's answer, is the Stop answer (so a caption reading so
    could never be chosen as a move)."""
    return normalise_answer(text) == "stop"


def parse_answer(generated: str, captions: Sequence[str]) -> ParsedAnswer:
    """Match generated text to the first candidate whose caption equals it (case-insensitive,
    surrounding spaces ignored); ``stop`` → stop; anything else → unmatched."""
    text = normalise_answer(generated)
    if reads_as_stop(text):
        return ParsedAnswer("stop", text)
    for index, caption in enumerate(captions):
        if caption.strip().lower() == text:
            return ParsedAnswer("move", text, index)
    return ParsedAnswer("unmatched", text)


def parse_panorama_answer(generated: str, panorama: Panorama) -> ParsedAnswer:
    """`parse_answer` against a panorama's current (possibly edited) captions."""
    return parse_answer(generated, [c.answer for c in panorama.candidates])
