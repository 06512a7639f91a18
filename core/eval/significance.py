"""Paired significance of a difference between two runs on the same episodes.

Two runs of one split (before and after ``langnav loop``, two checkpoints, two caption sets) are
paired by instruction: every shared episode is measured under A and under B, so what varies is
the agent, not the episodes. For each metric the difference of means, B − A, gets

* a **95 % paired bootstrap confidence interval** (`scipy.stats.bootstrap`, percentile method,
  9,999 resamples of the per-episode differences);
* a **two-sided p-value** for "A and B are equally good":
  - 0/1 metrics (SR, OSR): **McNemar's exact test** — only the episodes whose outcome changed
    count, and under the null each change is a fair coin (`scipy.stats.binomtest`);
  - the others (SPL, NE, nDTW, ...): a **paired sign-flip permutation test** of the mean
    difference (`scipy.stats.permutation_test`, 9,999 resamples; exact when 2ⁿ is fewer).

Everything is seeded, so the same two runs always print the same interval and p-value. scipy is
imported on first use (``scipy.stats`` takes about a second to import; every CLI command imports
this module).
Episodes are treated as independent; R2R's three instructions per path are not clustered, which
makes the interval a little narrow for path-level effects (stated here, not corrected).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

BINARY_METRICS = frozenset({"sr", "osr"})
CONFIDENCE = 0.95
RESAMPLES = 9_999
SEED = 0


@dataclass(frozen=True)
class PairedDifference:
    """One metric's B − A over ``n`` paired episodes: the mean difference, its confidence
    interval (None for fewer than two episodes), a two-sided p-value (None without episodes), the
    test's name, and for 0/1 metrics how many episodes only A / only B got right."""

    metric: str
    n: int
    delta: float
    ci: tuple[float, float] | None
    p_value: float | None
    test: str
    discordant: tuple[int, int] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"metric": self.metric, "n": self.n, "delta": self.delta,
                "ci": list(self.ci) if self.ci is not None else None, "confidence": CONFIDENCE,
                "p_value": self.p_value, "test": self.test,
                "discordant": list(self.discordant) if self.discordant is not None else None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PairedDifference:
        """The inverse of `as_dict` (for results read back from JSON)."""
        ci, discordant = data["ci"], data["discordant"]
        return cls(data["metric"], data["n"], data["delta"], tuple(ci) if ci is not None else None,
                   data["p_value"], data["test"], tuple(discordant) if discordant is not None else None)

    def describe(self, scale: float = 1.0, digits: int = 3) -> str:
        """``"+0.008, 95 % CI [-0.006, +0.022], McNemar p = 0.38"``, values multiplied by
        ``scale`` (100 for percentage points); the parts that do not exist are left out."""
        parts = [f"{scale * self.delta:+.{digits}f}"]
        if self.ci is not None:
            parts.append(f"{100 * CONFIDENCE:.0f} % CI [{scale * self.ci[0]:+.{digits}f}, {scale * self.ci[1]:+.{digits}f}]")
        if self.p_value is not None:
            parts.append(f"{self.test.split()[0]} {format_p(self.p_value)}")
        return ", ".join(parts)


def rate_interval(rate: float, n: int) -> tuple[float, float] | None:
    """The 95 % Wilson interval of a success rate (SR, OSR) measured on ``n`` episodes: how far
    the rate of the same agent could lie on another draw of episodes. None for no episodes."""
    from scipy import stats

    if n <= 0:
        return None
    interval = stats.binomtest(round(rate * n), n).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return float(interval.low), float(interval.high)


def format_p(p: float) -> str:
    """``"p = 0.38"`` (two significant digits), ``"p < 0.001"`` below that."""
    return "p < 0.001" if p < 0.001 else f"p = {p:.2g}"


def paired_difference(metric: str, a: Sequence[float], b: Sequence[float], seed: int = SEED) -> PairedDifference:
    """B − A for one metric measured on the same episodes (``a[i]`` and ``b[i]`` are episode i)."""
    if len(a) != len(b):
        raise ValueError(f"paired samples differ in length for {metric}: {len(a)} vs {len(b)}")
    from scipy import stats

    diff = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    binary = metric in BINARY_METRICS
    test = "McNemar exact" if binary else "sign-flip permutation"
    if diff.size == 0:
        return PairedDifference(metric, 0, 0.0, None, None, test, (0, 0) if binary else None)
    delta = float(diff.mean())
    ci = _interval(diff, seed) if diff.size > 1 else None
    if binary:
        worse, better = int((diff < 0).sum()), int((diff > 0).sum())
        p = float(stats.binomtest(better, worse + better).pvalue) if worse + better else 1.0
        return PairedDifference(metric, int(diff.size), delta, ci, p, test, (worse, better))
    return PairedDifference(metric, int(diff.size), delta, ci, _sign_flip_p(diff, seed), test)


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def _interval(diff: np.ndarray, seed: int) -> tuple[float, float]:
    from scipy import stats

    if np.all(diff == diff[0]):  # no spread: every resample is the same mean
        return float(diff[0]), float(diff[0])
    result = stats.bootstrap((diff,), _mean, vectorized=True, method="percentile", confidence_level=CONFIDENCE,
                             n_resamples=RESAMPLES, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def _sign_flip_p(diff: np.ndarray, seed: int) -> float:
    from scipy import stats

    if not np.any(diff) or diff.size < 2:  # one episode: both of its two sign patterns are as extreme
        return 1.0
    result = stats.permutation_test((diff,), _mean, permutation_type="samples", vectorized=True,
                                    n_resamples=RESAMPLES, rng=np.random.default_rng(seed))
    return float(result.pvalue)
