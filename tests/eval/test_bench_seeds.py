"""The seed-spread benchmark's arithmetic (bench/bench_seeds.py): spread across models and the
pairwise counts, on hand-made runs whose answers are known."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_seeds  # noqa: E402


def _run(name, sr, interval, successes):
    episodes = {f"{k}_0": {"sr": float(s), "spl": float(s), "ne": 1.0 if s else 9.0} for k, s in enumerate(successes)}
    return {"model": f"/m/{name}", "seed": name, "val_answer_accuracy": None, "seconds": 0.0,
            "metrics": {"sr": sr, "spl": sr, "ne": 8.0}, "sr_interval": interval, "episodes": episodes}


def test_spread_is_mean_sd_range_and_one_runs_half_width():
    runs = [_run("a", 0.1, (0.0, 0.2), []), _run("b", 0.3, (0.1, 0.5), []), _run("c", 0.2, None, [])]
    s = bench_seeds.spread(runs)
    assert s["sr"]["mean"] == pytest.approx(0.2) and s["sr"]["sd"] == pytest.approx(0.1)
    assert (s["sr"]["min"], s["sr"]["max"]) == (0.1, 0.3)
    low, high = s["sr"]["mean_ci"]  # t(2) quantile 4.3027: 0.2 -/+ 4.3027 * 0.1 / sqrt(3)
    assert low == pytest.approx(0.2 - 0.24841, abs=1e-5) and high == pytest.approx(0.2 + 0.24841, abs=1e-5)
    assert s["sr_half_width"] == pytest.approx(0.15)  # runs without an interval are left out
    assert bench_seeds.spread(runs[:1])["sr"]["sd"] is None and bench_seeds.spread(runs[:1])["sr"]["mean_ci"] is None


def test_pairs_follow_the_given_order_and_count_the_flagged(capsys):
    fails, wins = [0] * 20, [1] * 20  # 20 paths of one instruction each
    runs = [_run("a", 0.0, None, fails), _run("b", 1.0, None, wins), _run("c", 0.0, None, fails)]
    found = bench_seeds.pairs(runs)
    assert [(Path(p["a"]).name, Path(p["b"]).name) for p in found] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert [p["delta"] for p in found] == [1.0, 0.0, -1.0]
    assert found[0]["p_value"] < 0.001 and found[1]["p_value"] == 1.0
    summary = bench_seeds.report("score", runs)
    assert summary["flagged_pairs"] == 2 and "episodes" not in summary["runs"][0]
    assert "called different at p < 0.05 by the per-checkpoint paired test: 2 of 3" in capsys.readouterr().out


def test_validation_note_says_whether_the_held_out_sets_match():
    runs = [_run("a", 0.1, None, []), _run("b", 0.2, None, [])]
    assert "unknown" in bench_seeds.validation_note(runs)
    runs[0]["val_fingerprint"] = runs[1]["val_fingerprint"] = "f1"
    assert bench_seeds.validation_note(runs).startswith("one validation set")
    runs[1]["val_fingerprint"] = "f2"
    assert bench_seeds.validation_note(runs).startswith("2 different validation sets")
