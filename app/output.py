"""Printing results: one JSON object with ``--json``, a readable table otherwise; progress bars."""

from __future__ import annotations

import sys
import time
from typing import Any, Callable, Mapping

from tqdm import tqdm

from core.eval.significance import mean_interval, path_of
from core.textfiles import json_text


def emit(payload: Mapping[str, Any], as_json: bool, text: str) -> None:
    """Print ``payload`` as one JSON line (scripts) or ``text`` (people)."""
    print(json_text(payload, "--json output", sort_keys=True) if as_json else text)


def metrics_table(metrics: Mapping[str, float], intervals: Mapping[str, tuple[float, float] | None] | None = None) -> str:
    """Metrics as aligned lines: ``count``, then NE/TL in metres and rates as percentages; a
    metric with an entry in ``intervals`` (see `metric_intervals`) shows its 95 % interval."""
    lines = [f"{'instructions':>12}  {int(metrics.get('count', 0))}"]
    for name in ("sr", "spl", "osr", "ne", "tl", "ndtw", "sdtw"):
        if name in metrics:
            scale, digits, unit = metric_scale(name)
            shown = f"{scale * metrics[name]:.{digits}f}{unit}"
            interval = (intervals or {}).get(name)
            if interval is not None:
                shown += f"  (95 % CI {scale * interval[0]:.{digits}f}-{scale * interval[1]:.{digits}f}{unit})"
            lines.append(f"{name.upper():>12}  {shown}")
    return "\n".join(lines)


def metric_scale(name: str) -> tuple[int, int, str]:
    """(scale, digits, unit) a metric prints with: NE/TL in metres, rates in percent."""
    return (1, 2, " m") if name in ("ne", "tl") else (100, 1, "")


def change_text(name: str, a: float, b: float, difference: Any, arrow: str = "->") -> str:
    """``"4.4 -> 5.3, +0.8, 95 % CI [...], McNemar p = 0.5"``: a metric of runs A and B and its
    paired difference (`PairedDifference`), rates in percent (the difference in points) and NE/TL
    in metres, as `metrics_table` prints them."""
    scale, digits, _ = metric_scale(name)
    return f"{scale * a:.{digits}f} {arrow} {scale * b:.{digits}f}, {difference.describe(scale, digits)}"


def metric_intervals(per_episode: Mapping[str, Any], names: tuple[str, ...] = ("sr", "spl")) -> dict[str, tuple[float, float] | None]:
    """95 % intervals of the means of ``names`` (rates: SR, SPL, …) over the episodes of
    ``{instr_id: EpisodeMetrics}``, paths resampled whole (`core.eval.significance.mean_interval`;
    a rate of 0 or 1 on every path: its exact interval)."""
    ids = sorted(per_episode)
    paths = [path_of(i) for i in ids]
    return {name: mean_interval([getattr(per_episode[i], name) for i in ids], paths, rate=True) for name in names}


def progress(total: int, description: str, enabled: bool = True, delay: float = 0.0) -> tqdm:
    """A progress bar on stderr (stdout stays clean for ``--json``); with ``delay`` it appears
    only once the work has run that many seconds (work that may be a no-op: a reused world or run).
    On a terminal the bar is erased when done; in a log or a pipe its last state stays on a line of
    its own, so a following ``error:`` line starts a line."""
    return tqdm(total=total, desc=description, file=sys.stderr, disable=not enabled, dynamic_ncols=True,
                leave=not sys.stderr.isatty(), delay=delay)


def training_reporter(bar: tqdm) -> Callable[[int, int, float], None]:
    """The trainer's ``progress(done, total, loss)`` callback drawing on ``bar`` (batches, running loss)."""
    def report(done: int, total: int, loss: float) -> None:
        bar.total = total
        bar.set_postfix(loss=f"{loss:.3f}", refresh=False)
        bar.update(done - bar.n)
    return report


class DecisionReporter:
    """A rollout's ``on_step`` callback showing on ``bar`` (a bar of instructions) the step of
    the instruction being decided and the decisions made so far: with a large model one
    instruction takes many minutes, and a bar that moves per instruction looked stuck. The bar
    is redrawn on the first decision and then at most once every ``every`` seconds, never before
    the bar's own ``delay`` has passed: tqdm does not close a bar it has not shown by then, so one
    drawn earlier (the studio's reused or quick first run) stayed half-drawn in a log, and the next
    line was written onto it."""

    def __init__(self, bar: tqdm, every: float = 1.0):
        self.bar, self.every, self.decisions, self.drawn = bar, every, 0, None

    def __call__(self, step: Any) -> None:
        self.decisions += 1
        self.bar.set_postfix_str(f"step {step.step}, {self.decisions} decision{'' if self.decisions == 1 else 's'}",
                                 refresh=False)
        if time.time() < getattr(self.bar, "start_t", 0.0) + getattr(self.bar, "delay", 0.0):
            return  # the bar is not shown yet (`progress`'s delay); its first draw after that carries the count
        now = time.monotonic()
        if self.drawn is None or now - self.drawn >= self.every:
            self.bar.refresh()
            self.drawn = now
