"""Caption rewrite rules: user replacement rules (``hallway -> staircase``) and named rewrites.

Grammar of one rule (strict; anything else is a `RuleError` naming the rule and the problem):

* ``OLD -> NEW`` — replace every whole-word occurrence of the phrase OLD by NEW
  (case-insensitive; both sides non-empty, one line, exactly one ``->``);
* ``drop-details`` — remove the detected objects of every view (the "Details:" lines);
* ``truncate`` — keep a caption's head phrase only (cut at the first `` with ``, `` and ``, `` that ``,
  `` which ``, `` where `` or ``,``).

`RewrittenCaptions` applies a rule set to every caption of any source (sweeps).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Protocol, Sequence

from core.errors import LangNavError
from core.textfiles import text_lines
from core.prompting.answers import unmatchable
from core.world.captions import CaptionSource, ViewCaption

ARROW = "->"
NAMED_RULES = ("drop-details", "truncate")
_CUT = re.compile(r"\s+(?:with|and|that|which|where)\s+|\s*,\s*")
_EXAMPLE = f"expected 'OLD -> NEW' (e.g. 'hallway -> staircase') or one of: {', '.join(NAMED_RULES)}"


class RuleError(LangNavError):
    """A malformed rewrite rule; the message names the rule (and file:line when read from one)."""


class Rule(Protocol):
    """A caption rewrite."""

    text: str

    def apply(self, caption: ViewCaption) -> ViewCaption: ...


@dataclass(frozen=True)
class ReplacementRule:
    """Replace the whole-word phrase ``old`` by ``new`` in global captions (case-insensitive)."""

    old: str
    new: str

    @property
    def text(self) -> str:
        return f"{self.old} {ARROW} {self.new}"

    @property
    def pattern(self) -> re.Pattern[str]:
        return re.compile(r"(?<!\w)" + re.escape(self.old) + r"(?!\w)", re.IGNORECASE)

    def rewrite(self, text: str) -> str:
        """``text`` with every whole-word ``old`` replaced by ``new``, taken literally (a
        backslash in ``new`` is a backslash, not a regex group reference)."""
        return self.pattern.sub(lambda _match: self.new, text)

    def apply(self, caption: ViewCaption) -> ViewCaption:
        new = self.rewrite(caption.global_cap)
        return caption if new == caption.global_cap else caption.with_text(new)


@dataclass(frozen=True)
class DropDetails:
    """Remove every detected object (so object-detail prompts lose their "Details:" lines)."""

    text: str = "drop-details"

    def apply(self, caption: ViewCaption) -> ViewCaption:
        return replace(caption, dense_cap=()) if caption.dense_cap else caption


@dataclass(frozen=True)
class Truncate:
    """Keep the head phrase of a global caption: ``a kitchen with white cabinets`` → ``a kitchen``."""

    text: str = "truncate"

    def rewrite(self, text: str) -> str:
        head = _CUT.split(text, maxsplit=1)[0].strip()
        return head or text

    def apply(self, caption: ViewCaption) -> ViewCaption:
        new = self.rewrite(caption.global_cap)
        return caption if new == caption.global_cap else caption.with_text(new)


MAX_RULE_CHARS = 500  #: as long as a caption may be (storage.edits.MAX_CAPTION_CHARS)


def parse_rule(text: str, where: str = "rule") -> Rule:
    """Parse one rule (grammar in the module docstring); ``where`` prefixes error messages."""
    raw = text.strip()
    shown = f"{where} {text[:60] + '…' if len(text) > 60 else text!r}"
    if len(raw) > MAX_RULE_CHARS:
        raise RuleError(f"{shown}: {len(raw)} characters is over the limit of {MAX_RULE_CHARS} (a caption's own limit)")
    if "\n" in raw or "\r" in raw:
        raise RuleError(f"{shown}: a rule is one line; {_EXAMPLE}")
    if raw in NAMED_RULES:
        return DropDetails() if raw == "drop-details" else Truncate()
    if ARROW not in raw:
        raise RuleError(f"{shown}: no '{ARROW}' and not a named rule; {_EXAMPLE}")
    if raw.count(ARROW) > 1:
        raise RuleError(f"{shown}: more than one '{ARROW}'; {_EXAMPLE}")
    old, new = (side.strip() for side in raw.split(ARROW))
    if not old:
        raise RuleError(f"{shown}: nothing before '{ARROW}' (the phrase to replace); {_EXAMPLE}")
    if not new:
        raise RuleError(f"{shown}: nothing after '{ARROW}' (the replacement); {_EXAMPLE}")
    if not re.search(r"\w", old):
        raise RuleError(f"{shown}: the phrase before '{ARROW}' has no word characters; {_EXAMPLE}")
    reason = unmatchable(new)
    if reason:
        raise RuleError(f"{shown}: the replacement {new!r} {reason}; {_EXAMPLE}")
    if old.lower() == new.lower():
        raise RuleError(f"{shown}: replaces {old!r} by itself; {_EXAMPLE}")
    return ReplacementRule(old, new)


def parse_rules(texts: Iterable[str]) -> list[Rule]:
    """Parse several rules (``rule 2 '...'`` names a bad one); empty or ``#`` lines are skipped."""
    return [parse_rule(t, f"rule {i}") for i, t in enumerate(texts, 1) if t.strip() and not t.strip().startswith("#")]


def read_rules(path: str | Path) -> list[Rule]:
    """Rules from a file, one per line (``#`` comments and blank lines skipped)."""
    path = Path(path)
    return [parse_rule(line.rstrip("\r\n"), f"{path}:{number}:") for number, line in text_lines(path, missing="rules file not found")
            if line.strip() and not line.strip().startswith("#")]


def apply_rules(caption: ViewCaption, rules: Sequence[Rule]) -> ViewCaption:
    """The caption after every rule, in order."""
    for rule in rules:
        caption = rule.apply(caption)
    return caption


class RewrittenCaptions:
    """A caption source with a rule set applied to every view of ``base`` (lazily, cached)."""

    def __init__(self, base: CaptionSource, rules: Sequence[Rule]):
        self.base = base
        self.rules = tuple(rules)
        self._cache: dict[tuple[str, str, int], ViewCaption] = {}

    def caption(self, scan: str, viewpoint: str, view: int) -> ViewCaption:
        key = (scan, viewpoint, view)
        if key not in self._cache:
            self._cache[key] = apply_rules(self.base.caption(scan, viewpoint, view), self.rules)
        return self._cache[key]
