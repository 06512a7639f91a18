"""Candidate caption edits of one step, for the flip search.

Each `CandidateEdit` is a small set of global-caption overrides at the step's viewpoint:

* ``restore`` — put back the true caption of a corrupted view (needs a `CaptionTruth`: the
  embedded world's ledger); the only kind that reads ground truth (``uses_truth``);
* ``neutralise`` — replace one caption by a neutral text (removes what it says);
* ``swap`` — exchange the captions of two views;
* ``rule`` — a user replacement rule (``hallway -> staircase``) applied to one caption;
* ``rewrite`` — generic rewrites of one caption: keep its head phrase (``truncate``); put a room
  named in the instruction in place of the room it names, or name that room when it names none
  (``room``); add an object the instruction names to its head phrase (``object``).

An edit whose text is longer than a caption may be (`MAX_CAPTION_CHARS`: a rule replaces every
match, so one under the rule limit can pass it) is not a candidate: no edit, caption file or
import could hold it, so it could not be a fix anyone applies.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Iterable, Sequence

from core.counterfactual.context import StepContext
from core.counterfactual.occlusion import NEUTRAL_CAPTION
from core.counterfactual.rules import ReplacementRule, Rule, Truncate
from core.counterfactual.truth import CaptionTruth, shown_corruption
from core.errors import ConfigError
from core.world.captions import MAX_CAPTION_CHARS, ViewKey

EDIT_KINDS = ("restore", "neutralise", "swap", "rule", "rewrite")
#: the kinds whose text could be a view's caption everywhere (a ledger's true text, a rule, a
#: rewrite to the instruction's words); ``neutralise`` and ``swap`` only probe what the model reads
CORRECTION_KINDS = ("restore", "rule", "rewrite")
#: room names the ``room`` rewrite recognises (longest first so "living room" beats "room")
ROOM_WORDS = tuple(sorted((
    "bedroom", "bathroom", "kitchen", "living room", "dining room", "hallway", "hall", "staircase",
    "stairs", "office", "closet", "laundry room", "garage", "lobby", "porch", "patio", "balcony",
    "entryway", "foyer", "family room", "library", "gym", "lounge", "corridor", "study", "den",
    "basement", "attic", "pantry", "nursery", "playroom", "toilet", "spa", "terrace", "garden",
), key=len, reverse=True))
#: household objects the ``object`` rewrite recognises in instructions (room names excluded)
OBJECT_WORDS = tuple(sorted((
    "bed", "couch", "sofa", "table", "chair", "sink", "toilet", "bathtub", "tub", "shower", "mirror", "desk",
    "piano", "fireplace", "fire place", "refrigerator", "fridge", "stove", "oven", "washer", "dryer", "painting",
    "picture", "window", "door", "rug", "lamp", "plant", "potted plant", "bookshelf", "book shelf", "dresser",
    "clock", "vase", "chandelier", "ceiling fan", "bench", "car", "tv", "television", "counter", "cabinet",
    "night stand", "coffee table", "dining table", "island", "railing", "banister", "column", "statue",
), key=len, reverse=True))
_OBJECT_PATTERN = re.compile(r"(?<!\w)(" + "|".join(re.escape(w) for w in OBJECT_WORDS) + r")(?:es|s)?(?!\w)", re.IGNORECASE)
_ROOM_PATTERN = re.compile(r"(?<!\w)(" + "|".join(re.escape(w) for w in ROOM_WORDS) + r")(?!\w)", re.IGNORECASE)


def edit_scope(kind: str) -> str:
    """The edit scope a fix of ``kind`` is applied with (blame's re-rollout, the studio's apply-fix):
    ``correction`` for a text that could be the view's caption (`CORRECTION_KINDS`), else
    ``probe`` (a neutral or swapped caption: the blamed decision's panorama only)."""
    return "correction" if kind in CORRECTION_KINDS else "probe"


@dataclass(frozen=True)
class CandidateEdit:
    """A proposed edit: ``overrides`` (view key → new global caption) with a readable description."""

    kind: str
    overrides: tuple[tuple[ViewKey, str], ...]
    description: str
    uses_truth: bool = False

    def mapping(self) -> dict[ViewKey, str]:
        return dict(self.overrides)

    def keys(self) -> list[ViewKey]:
        return [key for key, _ in self.overrides]

    @property
    def is_correction(self) -> bool:
        """Whether its text could be the view's caption everywhere (`CORRECTION_KINDS`); else it
        only probes this decision (a re-rollout shows it at the edited step alone)."""
        return edit_scope(self.kind) == "correction"

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "description": self.description, "uses_truth": self.uses_truth,
                "overrides": [{"scan": k[0], "viewpoint": k[1], "view": k[2], "text": t} for k, t in self.overrides]}


def room_mentions(text: str) -> list[str]:
    """Room names in a text, lower-case, in order of first mention."""
    found: list[str] = []
    for match in _ROOM_PATTERN.finditer(text):
        word = match.group(1).lower()
        if word not in found:
            found.append(word)
    return found


def object_mentions(text: str) -> list[str]:
    """Household objects in a text (singular, lower-case), in order of first mention."""
    found: list[str] = []
    for match in _OBJECT_PATTERN.finditer(text):
        word = match.group(1).lower()
        if word not in found:
            found.append(word)
    return found


def restore_edits(context: StepContext, truth: CaptionTruth | None) -> list[CandidateEdit]:
    """One edit per corrupted view of the step whose shown text differs from the truth."""
    edits = []
    for key in context.view_keys():
        corruption = shown_corruption(truth, key, context.caption_text(key))
        if corruption:
            edits.append(CandidateEdit("restore", ((key, corruption.true_text),),
                                       f"restore view {key[2]}: {context.caption_text(key)!r} -> {corruption.true_text!r} ({corruption.kind})", True))
    return edits


def neutralise_edits(context: StepContext, neutral: str = NEUTRAL_CAPTION) -> list[CandidateEdit]:
    """One edit per distinct caption of the step, replaced by ``neutral``."""
    return [CandidateEdit("neutralise", ((key, neutral),), f"neutralise view {key[2]}: {context.caption_text(key)!r} -> {neutral!r}")
            for key in context.view_keys() if context.caption_text(key) != neutral]


def swap_edits(context: StepContext) -> list[CandidateEdit]:
    """One edit per pair of views with different captions, their texts exchanged."""
    edits = []
    for a, b in combinations(context.view_keys(), 2):
        ta, tb = context.caption_text(a), context.caption_text(b)
        if ta != tb:
            edits.append(CandidateEdit("swap", ((a, tb), (b, ta)), f"swap views {a[2]} and {b[2]}: {ta!r} <-> {tb!r}"))
    return edits


def rule_edits(context: StepContext, rules: Sequence[Rule]) -> list[CandidateEdit]:
    """Each text rule applied to each caption it changes, one caption at a time."""
    edits = []
    for rule in rules:
        if not isinstance(rule, (ReplacementRule, Truncate)):
            continue  # drop-details changes objects, not the global caption: a sweep rule only
        for key in context.view_keys():
            old = context.caption_text(key)
            new = rule.rewrite(old)
            if new != old:
                edits.append(CandidateEdit("rule", ((key, new),), f"rule '{rule.text}' on view {key[2]}: {old!r} -> {new!r}"))
    return edits


def with_article(text: str, word: str) -> str:
    """``text`` with each indefinite article right before ``word`` made the one ``word`` takes
    ("an" before a vowel, else "a"), as the world's captions write them: "a office" -> "an office"."""
    article = "an" if word[:1].lower() in "aeiou" else "a"

    def put(match: re.Match) -> str:
        return (article.capitalize() if match.group(0)[0].isupper() else article) + match.group(1)

    return re.sub(rf"(?<!\w)an?(\s+)(?={re.escape(word)}(?!\w))", put, text, flags=re.IGNORECASE)


def rewrite_edits(context: StepContext) -> list[CandidateEdit]:
    """Generic rewrites of one caption (module docstring): ``truncate``, ``room``, ``object``."""
    edits = []
    truncate = Truncate()
    instruction = context.observation.instruction
    rooms, objects = room_mentions(instruction), object_mentions(instruction)
    for key in context.view_keys():
        old = context.caption_text(key)
        head = truncate.rewrite(old)
        view = key[2]
        if head != old:
            edits.append(CandidateEdit("rewrite", ((key, head),), f"truncate view {view}: {old!r} -> {head!r}"))
        named = room_mentions(old)
        for room in rooms:
            if room in named:
                continue
            new = with_article(ReplacementRule(named[0], room).rewrite(old) if named else f"a {room}", room)
            label = f"{named[0]} -> {room}" if named else f"name {room}"
            edits.append(CandidateEdit("rewrite", ((key, new),), f"room '{label}' on view {view}: {old!r} -> {new!r}"))
        present = object_mentions(old)
        for thing in objects:
            if thing not in present:
                new = with_article(f"{head} with a {thing}", thing)
                edits.append(CandidateEdit("rewrite", ((key, new),), f"object '+{thing}' on view {view}: {old!r} -> {new!r}"))
    return edits


def candidate_edits(
    context: StepContext, truth: CaptionTruth | None = None, rules: Sequence[Rule] = (),
    kinds: Iterable[str] = EDIT_KINDS, neutral: str = NEUTRAL_CAPTION,
) -> list[CandidateEdit]:
    """All candidate edits of the step for the given kinds, in kind order, duplicates removed and
    those with a text over `MAX_CAPTION_CHARS` left out (module docstring)."""
    kinds = tuple(kinds)
    unknown = set(kinds) - set(EDIT_KINDS)
    if unknown:
        raise ConfigError("kinds", sorted(unknown), f"a subset of {', '.join(EDIT_KINDS)}")
    makers = {"restore": lambda: restore_edits(context, truth), "neutralise": lambda: neutralise_edits(context, neutral),
              "swap": lambda: swap_edits(context), "rule": lambda: rule_edits(context, rules),
              "rewrite": lambda: rewrite_edits(context)}
    seen: set[tuple] = set()
    edits = []
    for kind in EDIT_KINDS:
        if kind in kinds:
            for edit in makers[kind]():
                signature = tuple(sorted(edit.overrides))
                if signature not in seen and all(len(text) <= MAX_CAPTION_CHARS for _, text in edit.overrides):
                    seen.add(signature)
                    edits.append(edit)
    return edits
