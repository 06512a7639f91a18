"""Reading the LM's generated answer (LANGNAV_FORMAT §7)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Literal, Sequence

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


def unmatchable(caption: str, specials: Iterable[str] = ()) -> str | None:
    """Why the greedy reading could never choose a view captioned ``caption`` (None: it can).
    The answer is lower-cased, stripped and loses ``</s>`` before it is compared with the caption
    as written (LANGNAV_FORMAT §7), so a caption must already read so, and must not read as Stop.
    ``specials`` are the texts of the model's tokenizer's special tokens (`core.policy.tokens.special_texts`;
    none when no model is at hand): a caption holding one is read by the model as that control
    token, and the greedy text is decoded without special tokens, so it can never equal the caption."""
    never = "so the agent could never move to a view captioned so"
    if reads_as_stop(caption):
        return f"reads as the Stop answer (LANGNAV_FORMAT §7): {never}, and training on it would teach Stop for a move"
    token = next((t for t in specials if t and t != "</s>" and t in caption), None)  # '</s>' has its own rule below
    if token:
        return (f"holds {token!r}, the text of a special token of the model's tokenizer: the model reads it as that "
                f"control token and its answer is decoded without special tokens, {never}")
    if caption != caption.lower():
        return f"has capital letters: the model's answer is lower-cased before it is matched (LANGNAV_FORMAT §7), {never} (write it in lower case)"
    if caption != caption.strip():
        return f"starts or ends with a space: the model's answer is stripped before it is matched (LANGNAV_FORMAT §7), {never}"
    if "</s>" in caption:
        return f"contains '</s>', which is removed from the model's answer before it is matched (LANGNAV_FORMAT §7), {never}"
    return None


@dataclass(frozen=True)
class UnmatchableCaption:
    """A dataset caption the greedy reading can never choose: where it is and why (`unmatchable`)."""

    file: str
    key: str
    caption: str
    reason: str


def unmatchable_captions(captions: Any, scans: Iterable[str], specials: Iterable[str] = ()) -> list[UnmatchableCaption]:
    """Every view caption of ``scans`` in a `CaptionStore` (``captions.scan(scan)``, files under
    ``captions.root``) that `unmatchable` refuses (with the model's ``specials``), in scan,
    viewpoint and view order."""
    specials, found = tuple(specials), []
    for scan in sorted(set(scans)):
        for viewpoint, views in captions.scan(scan).items():
            for view, caption in enumerate(views):
                reason = unmatchable(caption.global_cap, specials)
                if reason:
                    found.append(UnmatchableCaption(str(captions.root / f"{scan}.json"), f"{viewpoint}.{view}.global_cap",
                                                    caption.global_cap, reason))
    return found


def unmatchable_note(found: Sequence[UnmatchableCaption]) -> str:
    """One note for people about `unmatchable_captions` ("" when there are none): how many, in how
    many files, and the first of them in full."""
    if not found:
        return ""
    first = found[0]
    return (f"note: {len(found)} caption(s) in {len({f.file for f in found})} caption file(s) of these houses can never be "
            f"chosen by the greedy reading, e.g. {first.file}: {first.key}: {first.caption!r} {first.reason}")


def parse_answer(generated: str, captions: Sequence[str]) -> ParsedAnswer:
    """LangNav's rule, exactly: the first candidate whose caption, as written, equals the
    normalised answer (`normalise_answer`) → that move; ``stop`` → stop; anything else →
    unmatched (a caption with capitals or surrounding spaces is never matched: `unmatchable`)."""
    text = normalise_answer(generated)
    if text == "stop":
        return ParsedAnswer("stop", text)
    for index, caption in enumerate(captions):
        if caption == text:
            return ParsedAnswer("move", text, index)
    return ParsedAnswer("unmatched", text)


def parse_panorama_answer(generated: str, panorama: Panorama) -> ParsedAnswer:
    """`parse_answer` against a panorama's current (possibly edited) captions."""
    return parse_answer(generated, [c.answer for c in panorama.candidates])
