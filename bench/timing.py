"""Wall-clock timing for the benchmarks: each call of a function timed on its own."""

from __future__ import annotations

import time
from typing import Any, Callable


def times_ms(function: Callable[[], Any], repeats: int, warm: bool = True) -> list[float]:
    """Wall time of each of ``repeats`` calls of ``function()`` in ms, after one untimed warm-up
    call when ``warm`` (caches filled, imports done)."""
    if warm:
        function()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append((time.perf_counter() - started) * 1000)
    return times
