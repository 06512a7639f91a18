"""Metrics (LANGNAV_FORMAT §9) on hand-computed trajectories over a small graph built here.

The graph: a straight corridor A(0) - B(1) - C(2) - D(3) - E(4) - F(5) - G(6) along x (metres),
N at x = 0.01 between A and B, and a side room S at (1, 1) joined to B and C. The reference path
is A B C D (goal D, shortest start->goal distance 3). DTW values below are worked out by hand
from the alignment named in each comment.
"""

from __future__ import annotations

import math

import pytest

from core.eval.metrics import aggregate, dtw, ndtw, score_path, spl
from core.world.graph import NavGraph, ViewpointRecord

POSITIONS = {"A": (0.0, 0.0), "N": (0.01, 0.0), "B": (1.0, 0.0), "C": (2.0, 0.0), "D": (3.0, 0.0),
             "E": (4.0, 0.0), "F": (5.0, 0.0), "G": (6.0, 0.0), "S": (1.0, 1.0)}
EDGES = [("A", "B"), ("A", "N"), ("N", "B"), ("B", "C"), ("C", "D"), ("D", "E"), ("E", "F"), ("F", "G"),
         ("B", "S"), ("S", "C")]
REFERENCE = ["A", "B", "C", "D"]
ROOT2 = math.sqrt(2)


@pytest.fixture(scope="module")
def graph() -> NavGraph:
    ids = list(POSITIONS)
    edges = {frozenset(e) for e in EDGES}
    records = [
        ViewpointRecord(vp, (1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, 0, 0, 0, 0, 1), True,
                        tuple(frozenset((vp, o)) in edges for o in ids), tuple(o != vp for o in ids), 1.5)
        for vp, (x, y) in POSITIONS.items()
    ]
    return NavGraph("corridor", records)


def expect(graph, path, *, ne, sr, osr, tl, spl_, dtw_):
    metrics = score_path(graph, path, REFERENCE)
    wanted = {"ne": ne, "sr": sr, "osr": osr, "tl": tl, "spl": spl_,
              "ndtw": math.exp(-dtw_ / (4 * 3.0)), "sdtw": sr * math.exp(-dtw_ / (4 * 3.0))}
    assert metrics.as_dict() == pytest.approx(wanted, abs=1e-12)
    return metrics


def test_perfect(graph):
    expect(graph, ["A", "B", "C", "D"], ne=0, sr=1, osr=1, tl=3, spl_=1, dtw_=0)


def test_no_move_fails_on_the_strict_boundary(graph):
    # NE = 3.0 exactly: not < 3.0. DTW: A aligned to all of A,B,C,D = 0+1+2+3
    expect(graph, ["A"], ne=3.0, sr=0, osr=0, tl=0, spl_=0, dtw_=6)


def test_just_inside_the_boundary_succeeds(graph):
    # N is 2.99 m from D; TL 0.01; SPL = 3 / max(0.01, 3) = 1. DTW: A-A 0, N-B .99, N-C 1.99, N-D 2.99
    expect(graph, ["A", "N"], ne=2.99, sr=1, osr=1, tl=0.01, spl_=1, dtw_=0.99 + 1.99 + 2.99)


def test_stop_early(graph):
    # at B: 2 m short, still a success; DTW: A-A 0, B-B 0, B-C 1, B-D 2
    expect(graph, ["A", "B"], ne=2, sr=1, osr=1, tl=1, spl_=1, dtw_=3)


def test_overshoot_one(graph):
    # past the goal by one: SPL 3/4; DTW: ... D-D 0, E-D 1
    expect(graph, ["A", "B", "C", "D", "E"], ne=1, sr=1, osr=1, tl=4, spl_=0.75, dtw_=1)


def test_overshoot_to_the_boundary(graph):
    # G is exactly 3 m past D: SR fails (strict), OSR holds (D was visited); DTW: E-D 1, F-D 2, G-D 3
    expect(graph, ["A", "B", "C", "D", "E", "F", "G"], ne=3.0, sr=0, osr=1, tl=6, spl_=0, dtw_=6)


def test_revisit(graph):
    # A B A B C D: TL 5, SPL 3/5; DTW: A-A 0, B-B 0, A-B 1, B-B 0, C-C 0, D-D 0
    expect(graph, ["A", "B", "A", "B", "C", "D"], ne=0, sr=1, osr=1, tl=5, spl_=0.6, dtw_=1)


def test_detour(graph):
    # through the side room: TL = 1 + 1 + √2 + 1; DTW: S aligned to B (1 m, cheaper than √2 to C)
    expect(graph, ["A", "B", "S", "C", "D"], ne=0, sr=1, osr=1, tl=3 + ROOT2, spl_=3 / (3 + ROOT2), dtw_=1)


def test_turning_in_place_is_not_a_move(graph):
    # repeated entries add nothing to TL and are merged before DTW
    expect(graph, ["A", "A", "B", "C", "C", "D"], ne=0, sr=1, osr=1, tl=3, spl_=1, dtw_=0)


def test_dtw_alignments(graph):
    # [A] against the reference either way round: 0 + 1 + 2 + 3
    assert dtw(graph, ["A"], REFERENCE) == dtw(graph, REFERENCE, ["A"]) == 6
    # A S D: best is A-A 0, S-B 1, D-C 1, D-D 0 (S-C would cost √2)
    assert dtw(graph, ["A", "S", "D"], REFERENCE) == pytest.approx(2.0)
    assert ndtw(graph, REFERENCE, REFERENCE) == 1.0


def test_spl_term():
    assert spl(False, 3, 3) == 0.0
    assert spl(True, 3, 6) == 0.5
    assert spl(True, 3, 2) == 1.0  # p < ℓ cannot happen on a graph, but max(p, ℓ) caps it at 1
    assert spl(True, 0, 0) == 1.0


def test_aggregate_means(graph):
    runs = [score_path(graph, p, REFERENCE) for p in (["A", "B", "C", "D"], ["A"], ["A", "B", "C", "D", "E"])]
    summary = aggregate(runs)
    assert summary["count"] == 3
    assert summary["sr"] == pytest.approx(2 / 3) and summary["osr"] == pytest.approx(2 / 3)
    assert summary["ne"] == pytest.approx(4 / 3) and summary["tl"] == pytest.approx(7 / 3)
    assert summary["spl"] == pytest.approx((1 + 0 + 0.75) / 3)
    assert aggregate([]) == {"count": 0}
