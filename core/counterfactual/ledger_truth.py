"""`CaptionTruth` from the embedded world's ledger (``ledger/{scan}.json``, core.procgen.ledger).

Only the counterfactual tools and evaluation ablations read the ledger (never a policy): for the
"restore the true caption" edit, to score blame against the truly corrupted captions, and for
`true_captions` (``langnav eval --true-captions``: a perfect captioner).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

from core.counterfactual.truth import Corruption
from core.errors import DataError
from core.world.captions import CaptionOverlay, ViewKey
from core.world.dataset import Dataset


class LedgerTruth:
    """Truth of a generated world, loaded per scan on first use."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._ledgers: dict[str, Any] = {}

    def _ledger(self, scan: str) -> Any:
        if scan not in self._ledgers:
            from core.procgen.ledger import load_ledger

            self._ledgers[scan] = load_ledger(self.root, scan)
        return self._ledgers[scan]

    def corruption(self, key: ViewKey) -> Corruption | None:
        scan, viewpoint, view = key
        found = self._ledger(scan).corruption(viewpoint, view)
        return None if found is None else Corruption(key, found.kind, found.true_text, found.corrupted_text)

    def room_type(self, key: ViewKey) -> str | None:
        scan, viewpoint, view = key
        return self._ledger(scan).view(viewpoint, view).room_type

    def corruptions(self, scan: str) -> list[Corruption]:
        """Every corruption of a scan."""
        return [Corruption((scan, c.viewpoint, c.view), c.kind, c.true_text, c.corrupted_text)
                for c in self._ledger(scan).corruptions]


def true_captions(dataset: Dataset, scans: Iterable[str] | None = None) -> CaptionOverlay:
    """The dataset's captions with every ledger corruption of ``scans`` (default: all of its
    scans) restored to its true text: what a perfect captioner would show. Raises `DataError`
    for a dataset without a ledger (real R2R has no truth to restore)."""
    truth = truth_for(dataset)
    if truth is None:
        raise DataError(dataset.root / "ledger", "missing: true captions need a generated world's ledger of corrupted "
                        "captions (real R2R has none)")
    restored = {c.key: c.true_text for scan in sorted(set(dataset.scans() if scans is None else scans))
                for c in truth.corruptions(scan)}
    return CaptionOverlay(dataset.captions, restored)


def truth_for(dataset: Dataset) -> LedgerTruth | None:
    """The ledger truth of a generated world, or None for a dataset without ``ledger/`` (real R2R)."""
    return LedgerTruth(dataset.root) if (dataset.root / "ledger").is_dir() else None
