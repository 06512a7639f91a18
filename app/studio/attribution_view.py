"""What Replay's "token attributions" shows of a `TokenAttribution`: the scores per whole word
(for the highlighted text) and a short summary in words (the sign said, not only coloured; each
candidate caption's summed score; the instruction's strongest words).

Tokens are merged into words before they are shown: both the shipped byte-level BPE (merges across
spaces: ``"0 degree righ"``, ``"t is, "``) and a LLaMA-style SentencePiece (``" S"``, ``"tep"``;
digits one by one) cut words into pieces. A new word starts where whitespace ends one piece or
begins the next; a word's score is the sum of its tokens' (the same scale, exact); a token that
spans several words keeps them together as one unit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from app.studio.views import esc
from core.counterfactual.attribution import TokenAttribution
from core.textfiles import reveal_controls

Pieces = Sequence[tuple[str, float]]
#: characters of a caption the summary shows before "…"
CAPTION_CHARS = 50
#: strongest instruction words the summary names for and against the choice
STRONGEST = 3


def whole_words(pieces: Pieces) -> list[tuple[str, float]]:
    """``pieces`` (consecutive token texts of one text, and scores) merged into whole words: a piece
    joins the one before unless that one ends, or it begins, with whitespace (so punctuation
    stays with its word); each word's score is the sum of its pieces'."""
    words: list[tuple[str, float]] = []
    for text, score in pieces:
        if words and text and not text[0].isspace() and words[-1][0] and not words[-1][0][-1].isspace():
            words[-1] = (words[-1][0] + text, words[-1][1] + score)
        else:
            words.append((text, score))
    return words


@dataclass(frozen=True)
class ShownAttribution:
    """The view of one step's attributions: ``instruction`` and ``step`` words with scores divided
    by ``scale`` (the largest |word score| of both: the strongest word is ±1), ``captions``
    (candidate index → summed score / ``scale``), the candidates' captions as shown, and the
    attributed ``choice`` (a candidate index, None for Stop)."""

    instruction: list[tuple[str, float]]
    step: list[tuple[str, float]]
    captions: dict[int, float]
    shown_captions: list[str]
    choice: int | None
    scale: float


def shown_attribution(found: TokenAttribution, shown_captions: list[str], choice: int | None) -> ShownAttribution:
    """`found` as the view shows it (see `ShownAttribution`); control characters shown."""
    instruction = [(reveal_controls(t), s) for t, s in whole_words(found.instruction_pieces)]
    step = [(reveal_controls(t), s) for t, s in whole_words(found.pieces)]
    scale = max((abs(s) for _, s in instruction + step), default=0.0) or 1.0
    return ShownAttribution([(t, s / scale) for t, s in instruction], [(t, s / scale) for t, s in step],
                            {i: s / scale for i, s in found.captions.items()}, shown_captions, choice, scale)


def cut_caption(caption: str, limit: int = CAPTION_CHARS) -> str:
    """``caption`` at most ``limit`` characters, cut at a word where one ends in its last part, then "…"."""
    caption = " ".join(caption.split())
    if len(caption) <= limit:
        return caption
    head = caption[: limit - 1]
    space = head.rfind(" ")
    return (head[:space] if space > limit // 2 else head).rstrip(" ,.;") + "…"


def signed(score: float) -> str:
    """A shown score in words: ``+0.42 for the choice``, ``-0.10 against``, ``0.00 (neither)``."""
    if round(score, 2) == 0:
        return "0.00 (neither)"
    return f"{score:+.2f} {'for the choice' if score > 0 else 'against'}"


def _candidate(shown: ShownAttribution, index: int) -> str:
    return f"#{index} “{esc(cut_caption(shown.shown_captions[index]))}”"


def _strongest(words: list[tuple[str, float]], sign: int) -> str:
    """The instruction's `STRONGEST` words of ``sign`` (+1 for, -1 against), strongest first."""
    ranked = sorted(((t.strip(), s) for t, s in words if t.strip() and s * sign > 0), key=lambda w: -w[1] * sign)
    return ", ".join(f"“{esc(t)}” {s:+.2f}" for t, s in ranked[:STRONGEST]) or "none"


def summary_html(shown: ShownAttribution) -> str:
    """The attributions in words, under the highlighted text (every untrusted text escaped): the
    choice, each candidate's summed caption score in the cards' order with its sign said, the
    candidate the choice leaned on most, and the instruction's strongest words for and against."""
    choice = "Stop" if shown.choice is None else _candidate(shown, shown.choice)
    items = "".join(f"<li>{_candidate(shown, i)}: {signed(shown.captions[i]) if i in shown.captions else 'not in the prompt'}</li>"
                    for i in range(len(shown.shown_captions)))
    best = max(shown.captions, key=shown.captions.get, default=None)
    leaned = (f"The choice leaned most on {_candidate(shown, best)} ({shown.captions[best]:+.2f})."
              if best is not None and shown.captions[best] > 0 else "No candidate's caption spoke for the choice.")
    return (f"<div class='ln-attr-summary'><p>In words (scores: the strongest word = ±1). The choice: {choice}. "
            f"Each caption's words summed:</p><ul>{items}</ul><p>{leaned}</p>"
            f"<p>Instruction's strongest words for the choice: {_strongest(shown.instruction, 1)}; "
            f"against: {_strongest(shown.instruction, -1)}.</p></div>")
