"""Paired significance of B − A: exact values computed by hand (binomial sums, sign-flip
enumerations), not read back from scipy."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.counterfactual.comparison import compare_runs
from core.eval.significance import CLUSTERED, MCNEMAR, PairedDifference, format_p, mean_interval, paired_difference, path_of


def mcnemar_by_hand(better: int, worse: int) -> float:
    """Two-sided exact McNemar: twice the smaller binomial tail at 1/2, at most 1."""
    n, k = better + worse, min(better, worse)
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


@pytest.mark.parametrize("better, worse", [(4, 1), (1, 4), (10, 2), (7, 7), (12, 0)])
def test_success_rate_uses_mcnemars_exact_test_on_the_changed_episodes(better, worse):
    a = [0] * better + [1] * worse + [1] * 30 + [0] * 50  # 80 episodes that did not change
    b = [1] * better + [0] * worse + [1] * 30 + [0] * 50
    result = paired_difference("sr", a, b)
    assert result.test == "McNemar exact"
    assert result.discordant == (worse, better)
    assert result.delta == pytest.approx((better - worse) / len(a))
    assert result.p_value == pytest.approx(mcnemar_by_hand(better, worse))


def test_continuous_metrics_use_an_exact_sign_flip_test_when_it_is_small():
    # 4 positive differences: of the 2^4 sign patterns only all-plus and all-minus reach |mean| >= observed
    result = paired_difference("spl", [0.1, 0.2, 0.0, 0.5], [0.4, 0.6, 0.3, 0.9])
    assert result.test == "sign-flip permutation"
    assert result.p_value == pytest.approx(2 / 16)
    assert result.discordant is None


def test_identical_runs_differ_by_nothing():
    values = [0.0, 0.3, 0.7, 1.0]
    for metric in ("sr", "spl"):
        result = paired_difference(metric, values, values)
        assert (result.delta, result.ci, result.p_value) == (0.0, (0.0, 0.0), 1.0)


def test_a_consistent_shift_is_significant_and_its_interval_excludes_zero():
    rng = random.Random(3)
    a = [rng.uniform(0, 1) for _ in range(200)]
    b = [x + 0.05 + rng.gauss(0, 0.05) for x in a]
    result = paired_difference("ndtw", a, b)
    low, high = result.ci
    assert 0 < low < result.delta < high
    assert result.p_value < 0.001
    assert format_p(result.p_value) == "p < 0.001" and result.describe().endswith("sign-flip p < 0.001")


def test_the_interval_matches_the_normal_approximation_on_a_large_sample():
    rng = random.Random(5)
    diff = [rng.gauss(0.2, 1.0) for _ in range(2000)]
    result = paired_difference("ne", [0.0] * len(diff), diff)
    mean = sum(diff) / len(diff)
    sd = math.sqrt(sum((d - mean) ** 2 for d in diff) / (len(diff) - 1))
    half = 1.96 * sd / math.sqrt(len(diff))
    assert result.ci[0] == pytest.approx(mean - half, abs=0.15 * half)
    assert result.ci[1] == pytest.approx(mean + half, abs=0.15 * half)


def test_results_are_seeded_and_round_trip_through_json_form():
    rng = random.Random(0)
    a, b = [rng.random() for _ in range(60)], [rng.random() for _ in range(60)]
    first, second = paired_difference("spl", a, b), paired_difference("spl", a, b)
    assert first == second
    assert PairedDifference.from_dict(first.as_dict()) == first


def test_degenerate_samples():
    assert paired_difference("sr", [], []).p_value is None
    one = paired_difference("spl", [0.2], [0.5])
    assert one.ci is None and one.delta == pytest.approx(0.3)
    assert "CI" not in one.describe()
    with pytest.raises(ValueError, match="spl: 2 vs 1"):
        paired_difference("spl", [0.1, 0.2], [0.3])


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=2, max_size=40))
def test_any_pair_of_success_vectors_gives_a_valid_test(pairs):
    a, b = [int(x) for x, _ in pairs], [int(y) for _, y in pairs]
    result = paired_difference("sr", a, b)
    worse, better = result.discordant
    assert (worse, better) == (sum(x > y for x, y in zip(a, b)), sum(y > x for x, y in zip(a, b)))
    assert 0 < result.p_value <= 1 and result.ci[0] <= result.ci[1]
    if worse + better == 0:
        assert (result.p_value, result.ci) == (1.0, (0.0, 0.0))


def test_paths_are_resampled_whole_when_instructions_share_them():
    # three paths of three instructions; summed SR changes +3, +2, +1. Of the 2^3 path sign patterns
    # only all-plus and all-minus reach |sum| >= 6: p = 2/8, where McNemar on 6 instructions gives 2/64
    a, b = [0] * 9, [1, 1, 1, 1, 1, 0, 1, 0, 0]
    paths = ["p1"] * 3 + ["p2"] * 3 + ["p3"] * 3
    clustered, flat = paired_difference("sr", a, b, paths), paired_difference("sr", a, b)
    assert (clustered.test, clustered.clusters, clustered.n) == (CLUSTERED, 3, 9)
    assert clustered.p_value == pytest.approx(2 / 8) and clustered.discordant == (0, 6)
    assert (flat.test, flat.clusters) == (MCNEMAR, 9) and flat.p_value == pytest.approx(mcnemar_by_hand(6, 0))
    assert clustered.describe().endswith("path sign-flip p = 0.25")


def test_singleton_clusters_are_no_clusters():
    rng = random.Random(2)
    a, b = [rng.random() for _ in range(40)], [rng.random() for _ in range(40)]
    alone = paired_difference("spl", a, b, [f"{i}" for i in range(40)])
    assert alone == paired_difference("spl", a, b)


def test_correlated_paths_widen_the_interval_by_about_root_cluster_size():
    rng = random.Random(4)
    per_path = [rng.gauss(0.1, 1.0) for _ in range(60)]
    diff = [d for d in per_path for _ in range(3)]  # every path's three instructions agree
    paths = [i for i in range(60) for _ in range(3)]
    width = lambda r: r.ci[1] - r.ci[0]  # noqa: E731
    clustered = paired_difference("ndtw", [0.0] * len(diff), diff, paths)
    flat = paired_difference("ndtw", [0.0] * len(diff), diff)
    assert clustered.delta == pytest.approx(flat.delta)
    assert 1.4 < width(clustered) / width(flat) < 2.1  # sqrt(3) = 1.73
    assert clustered.p_value > flat.p_value


def test_run_comparison_carries_every_metrics_test():
    metrics = lambda sr, spl: {"sr": sr, "spl": spl, "ne": 3.0 - 3 * sr, "ndtw": spl}  # noqa: E731
    a = {f"{i}_0": metrics(0, 0.0) for i in range(6)}
    b = {f"{i}_0": metrics(1, 0.8) for i in range(6)} | {"extra_0": metrics(1, 1.0)}
    comparison = compare_runs(a, b, "sr")
    assert set(comparison.differences) == {"sr", "spl", "ne", "ndtw"}
    assert comparison.differences["sr"].p_value == pytest.approx(mcnemar_by_hand(6, 0))  # 2 / 64
    assert comparison.differences["ne"].delta == pytest.approx(-3.0)
    assert comparison.as_dict()["significance"]["spl"]["n"] == 6


def test_mean_interval_resamples_paths_and_brackets_the_mean():
    rng = random.Random(7)
    per_path = [float(rng.random() < 0.3) for _ in range(80)]
    values = [v for v in per_path for _ in range(3)]  # a path's three instructions agree
    paths = [f"{i}" for i in range(80) for _ in range(3)]
    clustered, flat = mean_interval(values, paths), mean_interval(values)
    mean = sum(values) / len(values)
    assert clustered[0] < mean < clustered[1] and flat[0] < mean < flat[1]
    assert 1.4 < (clustered[1] - clustered[0]) / (flat[1] - flat[0]) < 2.1  # about sqrt(3) wider
    assert mean_interval([0.25] * 9, paths[:9]) == (0.25, 0.25)
    assert mean_interval([1.0, 0.0], ["p", "p"]) is None  # one path: no spread to resample
    assert path_of("6488_2") == "6488" and path_of("odd-id") == "odd-id"


def test_run_comparison_clusters_instructions_by_path():
    a = {f"{path}_{k}": {"sr": 0, "spl": 0.0, "ne": 5.0, "ndtw": 0.2} for path in (10, 11, 12, 13) for k in range(3)}
    b = {i: {"sr": 1, "spl": 0.9, "ne": 1.0, "ndtw": 0.8} for i in a}
    sr = compare_runs(a, b).differences["sr"]
    assert (sr.n, sr.clusters, sr.test) == (12, 4, CLUSTERED)
    assert sr.p_value == pytest.approx(2 / 16)  # 4 paths, all the same way: 2 of 2^4 sign patterns


def test_the_intervals_of_a_comparison_do_not_depend_on_the_sort_metric():
    rng = random.Random(3)
    ids = [f"{p}_{k}" for p in range(40) for k in range(3)]
    a = {i: {"sr": float(rng.random() < 0.3), "spl": rng.random(), "ne": 5 * rng.random(), "ndtw": rng.random()} for i in ids}
    b = {i: {"sr": float(rng.random() < 0.4), "spl": rng.random(), "ne": 5 * rng.random(), "ndtw": rng.random()} for i in ids}
    by_metric = {m: compare_runs(a, b, m) for m in ("sr", "spl", "ne", "ndtw")}
    first = by_metric["sr"].as_dict()["significance"]
    assert all(c.as_dict()["significance"] == first for c in by_metric.values())  # the sort is only the rows' order
    assert [r.instr_id for r in by_metric["ne"].rows] != [r.instr_id for r in by_metric["spl"].rows]


def test_a_rate_of_0_or_1_on_every_path_gets_its_exact_interval_not_0_to_0():
    """The shipped model fails all 300 of real val_seen's first instructions (100 paths): the
    bootstrap printed "SR 0.0 (95 % CI 0.0-0.0)", a certainty no sample of 100 paths gives. A
    rate (SR, SPL) with no spread gets Clopper–Pearson's exact interval over paths: the largest
    rate under which all n paths fail with probability 0.025, 1 − 0.025^(1/n) (computed here from
    the binomial itself); another metric with no spread keeps its point."""
    paths = [f"{i}" for i in range(100) for _ in range(3)]
    low, high = mean_interval([0.0] * 300, paths, rate=True)
    assert low == 0.0 and (1 - high) ** 100 == pytest.approx(0.025) and 0.036 < high < 0.037
    low, high = mean_interval([1.0] * 300, paths, rate=True)
    assert high == 1.0 and low ** 100 == pytest.approx(0.025)
    assert mean_interval([0.0] * 300, paths) == (0.0, 0.0)  # not a rate (NE 0 m everywhere): no spread, no interval width
    assert mean_interval([0.5] * 300, paths, rate=True) == (0.5, 0.5)  # no spread, but not 0 or 1: a binomial says nothing
    spread = [float(i % 7 == 0) for i in range(300)]
    assert mean_interval(spread, paths, rate=True) == mean_interval(spread, paths)  # with spread: the bootstrap as before


def test_the_sign_flip_test_is_exact_when_few_paths_differ():
    """20 paths of which 5 differ: flipping the other 15 changes nothing, so the p-value is the
    exact one over the 2⁵ sign patterns of the five (enumerated here); it was sampled (9,999
    resamples of 2²⁰ patterns, about ±0.005 off)."""
    import itertools

    diffs = [0.31, -0.12, 0.27, 0.44, 0.05]  # per differing path, each path's three instructions alike
    paths = [f"{i}" for i in range(20) for _ in range(3)]
    b = [diffs[i] if i < 5 else 0.0 for i in range(20) for _ in range(3)]
    observed = abs(sum(diffs))
    patterns = list(itertools.product((1, -1), repeat=5))
    exact = sum(abs(sum(s * d for s, d in zip(signs, diffs))) >= observed - 1e-12 for signs in patterns) / len(patterns)
    result = paired_difference("spl", [0.0] * 60, b, paths)
    assert result.test == CLUSTERED and result.p_value == pytest.approx(exact, abs=1e-12)
