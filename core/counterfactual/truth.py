"""Ground truth about captions, where a world has it (the embedded world's ledger).

Policies never read this; the counterfactual core uses it for the "restore the true caption"
edit and to score blame (precision/recall against the truly corrupted captions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Protocol

from core.world.captions import ViewKey


@dataclass(frozen=True)
class Corruption:
    """One corrupted caption: where, how (``kind``), the true text and what the world shows."""

    key: ViewKey
    kind: str
    true_text: str
    corrupted_text: str


class CaptionTruth(Protocol):
    """What is known to be true about captions of a world."""

    def corruption(self, key: ViewKey) -> Corruption | None:
        """The corruption of a view, or None when its caption is truthful (or unknown)."""

    def room_type(self, key: ViewKey) -> str | None:
        """The true room type seen in a view, when known."""


@dataclass
class MappingTruth:
    """Truth held in plain mappings (the ledger adapter builds one per scan; tests build their own)."""

    corruptions: Mapping[ViewKey, Corruption] = field(default_factory=dict)
    rooms: Mapping[ViewKey, str] = field(default_factory=dict)

    def corruption(self, key: ViewKey) -> Corruption | None:
        return self.corruptions.get(key)

    def room_type(self, key: ViewKey) -> str | None:
        return self.rooms.get(key)


def shown_corruption(truth: CaptionTruth | None, key: ViewKey, shown: str) -> Corruption | None:
    """The corruption of a view *as shown*: the truth's `Corruption` when the view reads other text
    than its true caption, None when no truth is known, the view is truthful, or it already reads
    its true text (a run under restored captions, ``eval --true-captions``, or a correction)."""
    corruption = truth.corruption(key) if truth is not None else None
    return corruption if corruption is not None and corruption.true_text != shown else None


#: the ledger's kind for a shown text that is neither the view's true caption nor the world's own (an edit)
NOT_TRUE = "not the true caption"


def judged_caption(truth: CaptionTruth | None, key: ViewKey, shown: str, base: str) -> Corruption | None:
    """What the ledger says of the text a view shows (``base``: the dataset's caption of it): None
    when ``shown`` is the view's true caption (a corrupted view's true text, else ``base``) or
    there is no truth; else a `Corruption` with the true text and the kind: the world's corruption
    where ``shown`` is the world's caption, `NOT_TRUE` for any other text (an edit)."""
    if truth is None:
        return None
    corruption = truth.corruption(key)
    true_text = corruption.true_text if corruption is not None else base
    if shown == true_text:
        return None
    kind = corruption.kind if corruption is not None and shown == base else NOT_TRUE
    return Corruption(key, kind, true_text, shown)
