"""Printing results: one JSON object with ``--json``, a readable table otherwise; progress bars."""

from __future__ import annotations

import json
import sys
from typing import Any, Callable, Mapping

from tqdm import tqdm

from core.eval.significance import BINARY_METRICS, rate_interval


def emit(payload: Mapping[str, Any], as_json: bool, text: str) -> None:
    """Print ``payload`` as one JSON line (scripts) or ``text`` (people)."""
    print(json.dumps(payload, sort_keys=True) if as_json else text)


def metrics_table(metrics: Mapping[str, float]) -> str:
    """Metrics as aligned lines: ``count``, then NE/TL in metres and rates as percentages; SR and
    OSR with their 95 % Wilson interval over the instructions."""
    count = int(metrics.get("count", 0))
    lines = [f"{'instructions':>12}  {count}"]
    for name in ("sr", "spl", "osr", "ne", "tl", "ndtw", "sdtw"):
        if name in metrics:
            value = metrics[name]
            shown = f"{value:.2f} m" if name in ("ne", "tl") else f"{100 * value:.1f}"
            interval = rate_interval(value, count) if name in BINARY_METRICS else None
            if interval is not None:
                shown += f"  (95 % CI {100 * interval[0]:.1f}-{100 * interval[1]:.1f})"
            lines.append(f"{name.upper():>12}  {shown}")
    return "\n".join(lines)


def progress(total: int, description: str, enabled: bool = True) -> tqdm:
    """A progress bar on stderr (stdout stays clean for ``--json``)."""
    return tqdm(total=total, desc=description, file=sys.stderr, disable=not enabled, dynamic_ncols=True, leave=False)


def training_reporter(bar: tqdm) -> Callable[[int, int, float], None]:
    """The trainer's ``progress(done, total, loss)`` callback drawing on ``bar`` (batches, running loss)."""
    def report(done: int, total: int, loss: float) -> None:
        bar.total = total
        bar.set_postfix(loss=f"{loss:.3f}", refresh=False)
        bar.update(done - bar.n)
    return report
