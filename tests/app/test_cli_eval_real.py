"""``langnav eval`` and ``langnav score`` on the real val_seen split, through ``app.cli.main``
with ``--json``: the shortest-path oracle is perfect on all 1,021 instructions, and scoring its
results file gives the same numbers; the random walk is reproducible per seed."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from app.cli import main
from core.eval import run_rollouts
from core.policy import RandomPolicy

pytestmark = [pytest.mark.real_data, pytest.mark.slow]


def run_json(argv, capsys) -> dict:
    assert main([*argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1, "--json prints exactly one line"
    return json.loads(out)


@pytest.fixture(scope="module")
def shortest_run(r2r_dir, tmp_path_factory):
    """One oracle rollout over val_seen (the slow part, shared by the tests below)."""
    out = tmp_path_factory.mktemp("eval") / "shortest.json"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["eval", "--data", str(r2r_dir), "--split", "val_seen", "--policy", "shortest", "--out", str(out), "--json"])
    assert code == 0
    return json.loads(stdout.getvalue()), out


def test_shortest_is_perfect_on_val_seen(shortest_run):
    payload, out = shortest_run
    metrics = payload["metrics"]
    assert metrics["count"] == 1021
    assert metrics["sr"] == metrics["osr"] == metrics["spl"] == 1.0
    assert metrics["ne"] == 0.0 and metrics["ndtw"] == metrics["sdtw"] == 1.0
    assert 5.0 < metrics["tl"] < 20.0  # R2R paths are 4-6 edges of about 2 m
    assert (payload["policy"], payload["split"], payload["out"]) == ("shortest", "val_seen", str(out))


def test_score_of_the_results_file_agrees(shortest_run, r2r_dir, capsys):
    payload, out = shortest_run
    entries = json.loads(out.read_text())
    assert len(entries) == 1021 and len({e["instr_id"] for e in entries}) == 1021
    scored = run_json(["score", "--data", str(r2r_dir), "--split", "val_seen", str(out)], capsys)
    assert scored["metrics"] == payload["metrics"]


def test_score_prints_a_table(shortest_run, r2r_dir, capsys, tmp_path):
    _, out = shortest_run
    head = tmp_path / "head.json"
    head.write_text(json.dumps(json.loads(out.read_text())[:9]))
    assert main(["score", "--data", str(r2r_dir), "--split", "val_seen", str(head)]) == 0
    text = capsys.readouterr().out
    assert "instructions  9" in text and "SR  100.0  (95 % CI 29.2-100.0)" in text and "NE  0.00 m" in text


def test_random_is_reproducible_per_seed(r2r_dir, r2r_dataset, tmp_path, capsys):
    """The CLI's random walk equals the core's for the same seed (whatever the episode order);
    another seed walks elsewhere."""
    out = tmp_path / "random.json"
    payload = run_json(["eval", "--data", str(r2r_dir), "--split", "val_seen", "--policy", "random",
                        "--seed", "4", "--limit", "30", "--out", str(out)], capsys)
    from_cli = {e["instr_id"]: e["trajectory"] for e in json.loads(out.read_text())}
    instructions = r2r_dataset.instructions("val_seen")[:30]
    again = {r.instr_id: r.trajectory for r in run_rollouts(r2r_dataset, instructions[::-1], RandomPolicy(4))}
    other = {r.instr_id: r.trajectory for r in run_rollouts(r2r_dataset, instructions, RandomPolicy(5))}
    assert json.loads(json.dumps(again)) == from_cli
    assert other != again
    assert payload["metrics"]["count"] == 30 and payload["metrics"]["sr"] < 0.5
    low, high = payload["intervals"]["sr"]  # resampled over the 30 instructions' paths
    assert low <= payload["metrics"]["sr"] <= high
    assert max(len(t) for t in from_cli.values()) <= 16


def test_compare_two_results_files_pairs_them_by_instruction(shortest_run, r2r_dir, tmp_path, capsys):
    """A random walk on 30 instructions against the oracle's file of all 1,021: the 30 shared ones
    are compared, by path; every random failure is an oracle success, so of the 2^paths sign
    patterns only all-plus and all-minus are as extreme: p = 2 / 2^(paths with a failure)."""
    _, oracle = shortest_run
    walk = tmp_path / "random.json"
    run_json(["eval", "--data", str(r2r_dir), "--split", "val_seen", "--policy", "random", "--seed", "4",
              "--limit", "30", "--out", str(walk)], capsys)
    scored = run_json(["score", "--data", str(r2r_dir), "--split", "val_seen", str(walk)], capsys)["metrics"]
    out = run_json(["compare", "--data", str(r2r_dir), "--split", "val_seen", "--results", str(walk),
                    "--results", str(oracle), "--limit", "30"], capsys)
    failures = round(30 * (1 - scored["sr"]))
    paths_failed = {row["instr_id"].rsplit("_", 1)[0] for row in out["rows"] if row["delta"]["sr"] > 0}
    assert (out["shared"], out["only_a"], out["only_b"]) == (30, 0, 1021 - 30)
    assert out["means_a"]["spl"] == pytest.approx(scored["spl"]) and out["means_b"]["sr"] == 1.0
    sr = out["significance"]["sr"]
    assert sr["discordant"] == [0, failures] and sr["test"] == "path sign-flip permutation"
    assert sr["clusters"] == len({row["instr_id"].rsplit("_", 1)[0] for row in out["rows"]}) < 30
    assert sr["p_value"] == pytest.approx(min(1.0, 2.0 ** (1 - len(paths_failed))))
    assert main(["compare", "--data", str(r2r_dir), "--split", "val_seen", "--results", str(walk)]) == 2
    assert "exactly two files" in capsys.readouterr().err


def test_eval_of_the_shipped_model_on_real_data_says_it_knows_only_the_world(r2r_dir, capsys, tmp_path):
    from core.policy.lm import default_model_dir

    assert main(["eval", "--data", str(r2r_dir), "--split", "val_seen", "--policy", "lm", "--limit", "1"]) == 0
    printed = capsys.readouterr()
    assert "note: the shipped model knows only the procedural world" in printed.err
    assert printed.out.startswith(f"lm {default_model_dir()} on val_seen")  # the summary names the model it evaluated
