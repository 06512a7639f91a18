"""Paired significance of a difference between two runs on the same episodes.

Two runs of one split (before and after ``langnav loop``, two checkpoints, two caption sets) are
paired by instruction: every shared episode is measured under A and under B, so what varies is
the agent, not the episodes. For each metric the difference of means, B − A, gets a **95 %
confidence interval** and a **two-sided p-value** for "A and B are equally good".

Instructions of one path are not independent (R2R gives each path three; an agent that fails one
mostly fails all three), so when episodes come in clusters (``clusters[i]``: episode i's path)
both are computed over paths:

* interval: a **cluster bootstrap** (`scipy.stats.bootstrap`, percentile, 9,999 resamples of whole
  paths; the statistic is the resampled paths' summed difference over their episode count);
* p-value: a **path-level sign-flip permutation test** (`scipy.stats.permutation_test`): under
  the null, swapping A and B on a whole path changes nothing, so each path's summed difference
  is as likely negated.

Without clusters (every episode its own), the interval is the plain paired bootstrap, and the
p-value is **McNemar's exact test** for 0/1 metrics (SR, OSR: only the episodes whose outcome
changed count, each a fair coin under the null; `scipy.stats.binomtest`) and the sign-flip
permutation test for the others (exact when 2ⁿ ≤ 9,999, n the episodes or paths whose difference
is not 0). It matters: on R2R val_seen a 4-point SR gain with p < 0.001 per instruction has
p = 0.021 per path (docs/benchmarks/lm.md).
`mean_interval` gives one run's figure the same path-resampled interval (a rate of 0 or 1 on
every path, which no resample can spread, the exact Clopper–Pearson interval over paths instead).

Everything is seeded, so the same two runs always print the same interval and p-value. scipy is
imported on first use (``scipy.stats`` takes about a second to import; every CLI command imports
this module).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Hashable, Sequence

import numpy as np

BINARY_METRICS = frozenset({"sr", "osr"})
MCNEMAR, SIGN_FLIP, CLUSTERED = "McNemar exact", "sign-flip permutation", "path sign-flip permutation"
SHORT_NAMES = {MCNEMAR: "McNemar", SIGN_FLIP: "sign-flip", CLUSTERED: "path sign-flip"}
CONFIDENCE = 0.95
RESAMPLES = 9_999
BATCH = 500  # resamples drawn at once: memory bounded (and 15x faster than all at once at 10,000 episodes)
SEED = 0
#: what the tests do not cover, said wherever their p-values are shown (docs/benchmarks/lm.md, "Training seeds")
SCOPE_NOTE = ("the noise tested is which episodes were drawn; two separately trained models also differ by training "
              "seed, which comes on top: compare training recipes over several seeds each")


@dataclass(frozen=True)
class PairedDifference:
    """One metric's B − A over ``n`` paired episodes in ``clusters`` paths (= ``n`` when not
    clustered): the mean difference, its confidence interval (None for fewer than two clusters),
    a two-sided p-value (None without episodes), the test's name, and for 0/1 metrics how many
    episodes only A / only B got right."""

    metric: str
    n: int
    clusters: int
    delta: float
    ci: tuple[float, float] | None
    p_value: float | None
    test: str
    discordant: tuple[int, int] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"metric": self.metric, "n": self.n, "clusters": self.clusters, "delta": self.delta,
                "ci": list(self.ci) if self.ci is not None else None, "confidence": CONFIDENCE,
                "p_value": self.p_value, "test": self.test,
                "discordant": list(self.discordant) if self.discordant is not None else None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PairedDifference:
        """The inverse of `as_dict` (for results read back from JSON)."""
        ci, discordant = data["ci"], data["discordant"]
        return cls(data["metric"], data["n"], data["clusters"], data["delta"], tuple(ci) if ci is not None else None,
                   data["p_value"], data["test"], tuple(discordant) if discordant is not None else None)

    def describe(self, scale: float = 1.0, digits: int = 3) -> str:
        """``"+0.008, 95 % CI [-0.006, +0.022], McNemar p = 0.38"``, values multiplied by
        ``scale`` (100 for percentage points); the parts that do not exist are left out."""
        parts = [f"{scale * self.delta:+.{digits}f}"]
        if self.ci is not None:
            parts.append(f"{100 * CONFIDENCE:.0f} % CI [{scale * self.ci[0]:+.{digits}f}, {scale * self.ci[1]:+.{digits}f}]")
        if self.p_value is not None:
            parts.append(f"{SHORT_NAMES.get(self.test, self.test)} {format_p(self.p_value)}")
        return ", ".join(parts)


def path_of(instr_id: str) -> str:
    """The path an instruction belongs to (``"6488"`` of ``"6488_0"``): the cluster the tests
    resample; an id of another form is its own cluster."""
    head, sep, tail = instr_id.rpartition("_")
    return head if sep and tail.isdigit() else instr_id


def mean_interval(values: Sequence[float], clusters: Sequence[Hashable] | None = None, seed: int = SEED,
                  rate: bool = False) -> tuple[float, float] | None:
    """The 95 % bootstrap interval of a metric's mean over episodes (``clusters[i]``: episode i's
    path, resampled whole): how far the same agent's figure could lie on another draw of paths.
    None for fewer than two clusters.

    A ``rate`` (values in [0, 1]: SR, SPL) of 0 or 1 on every path has no spread to resample, and
    the bootstrap's 0–0 would claim a certainty no sample gives: it gets the exact (Clopper–Pearson)
    95 % interval of 0 (or n) successes in n paths instead, [0, 1 − 0.025^(1/n)] (mirrored for 1),
    a path counted as one trial, conservative for its instructions (`exact_rate_interval`)."""
    sums, sizes = _cluster_sums(np.asarray(values, dtype=float), clusters)
    if sizes.size < 2:
        return None
    means = sums / sizes
    if rate and np.all(means == means[0]) and means[0] in (0.0, 1.0):
        return exact_rate_interval(int(sizes.size), all_succeed=bool(means[0] == 1.0))
    return _interval(sums, sizes, seed)


def exact_rate_interval(paths: int, all_succeed: bool = False) -> tuple[float, float]:
    """The exact two-sided 95 % (Clopper–Pearson) interval of a rate seen as 0 in ``paths`` trials
    (``all_succeed``: as 1): [0, 1 − (α/2)^(1/n)], the largest rate under which all n failing still
    has probability α/2 = 0.025 (``paths`` = 100: [0, 0.036])."""
    bound = 1.0 - ((1.0 - CONFIDENCE) / 2) ** (1.0 / paths)
    return (1.0 - bound, 1.0) if all_succeed else (0.0, bound)


def format_p(p: float) -> str:
    """``"p = 0.38"`` (two significant digits), ``"p < 0.001"`` below that."""
    return "p < 0.001" if p < 0.001 else f"p = {p:.2g}"


def paired_difference(metric: str, a: Sequence[float], b: Sequence[float], clusters: Sequence[Hashable] | None = None,
                      seed: int = SEED) -> PairedDifference:
    """B − A for one metric measured on the same episodes (``a[i]`` and ``b[i]`` are episode i;
    ``clusters[i]`` its path, when episodes share paths)."""
    if len(a) != len(b) or (clusters is not None and len(clusters) != len(a)):
        raise ValueError(f"paired samples differ in length for {metric}: {len(a)} vs {len(b)}"
                         + (f" ({len(clusters)} clusters)" if clusters is not None else ""))
    diff = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    binary = metric in BINARY_METRICS
    discordant = (int((diff < 0).sum()), int((diff > 0).sum())) if binary else None
    sums, sizes = _cluster_sums(diff, clusters)
    clustered = sizes.size < diff.size
    test = CLUSTERED if clustered else MCNEMAR if binary else SIGN_FLIP
    if diff.size == 0:
        return PairedDifference(metric, 0, 0, 0.0, None, None, test, discordant)
    delta = float(diff.mean())
    ci = _interval(sums, sizes, seed) if sizes.size > 1 else None
    if test == MCNEMAR:
        p = _mcnemar(*discordant)
    else:
        p = _sign_flip_p(sums, float(diff.size), seed)
    return PairedDifference(metric, int(diff.size), int(sizes.size), delta, ci, p, test, discordant)


def _cluster_sums(diff: np.ndarray, clusters: Sequence[Hashable] | None) -> tuple[np.ndarray, np.ndarray]:
    """Per cluster (first-appearance order): the summed difference and the episode count."""
    if clusters is None:
        return diff, np.ones_like(diff)
    index: dict[Hashable, int] = {}
    ids = np.array([index.setdefault(c, len(index)) for c in clusters], dtype=int)
    return np.bincount(ids, weights=diff, minlength=len(index)), np.bincount(ids, minlength=len(index)).astype(float)


def _mcnemar(worse: int, better: int) -> float:
    from scipy import stats

    return float(stats.binomtest(better, worse + better).pvalue) if worse + better else 1.0


def _interval(sums: np.ndarray, sizes: np.ndarray, seed: int) -> tuple[float, float]:
    from scipy import stats

    means = sums / sizes
    if np.all(means == means[0]):  # no spread: every resample has the same mean
        return float(means[0]), float(means[0])
    result = stats.bootstrap((sums, sizes), _ratio, paired=True, vectorized=True, method="percentile", batch=BATCH,
                             confidence_level=CONFIDENCE, n_resamples=RESAMPLES, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def _ratio(sums: np.ndarray, sizes: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.sum(sums, axis=axis) / np.sum(sizes, axis=axis)


def _sign_flip_p(sums: np.ndarray, episodes: float, seed: int) -> float:
    from scipy import stats

    sums = sums[sums != 0]  # a path A and B did alike flips to itself: leaving it out changes no p, and makes the
    if sums.size < 2:       # test exact whenever 2^(paths that differ) <= RESAMPLES; one: both signs are as extreme
        return 1.0
    result = stats.permutation_test((sums,), lambda x, axis=-1: np.sum(x, axis=axis) / episodes, permutation_type="samples",
                                    vectorized=True, n_resamples=RESAMPLES, batch=BATCH, rng=np.random.default_rng(seed))
    return float(result.pvalue)
