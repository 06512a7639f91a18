"""`CaptionTruth` from the embedded world's ledger (``ledger/{scan}.json``, core.procgen.ledger).

Only the counterfactual tools read the ledger (never a policy): for the "restore the true
caption" edit and to score blame against the truly corrupted captions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.counterfactual.truth import Corruption
from core.world.captions import ViewKey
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


def truth_for(dataset: Dataset) -> LedgerTruth | None:
    """The ledger truth of a generated world, or None for a dataset without ``ledger/`` (real R2R)."""
    return LedgerTruth(dataset.root) if (dataset.root / "ledger").is_dir() else None
