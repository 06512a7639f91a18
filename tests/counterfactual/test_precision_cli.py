"""``--dtype`` through the commands: a run keeps the precision its model computed in, and what
re-decides it (blame, sweep, the loop's arms) loads the model so again unless told otherwise."""

from __future__ import annotations

import argparse
import json

import pytest

from app.cli import main
from app.run_inputs import load_policy, precision_warning
from storage import RunSource, blame_report, open_database, run_source
from tests.counterfactual.test_loop_cli import _LOOP_ARMS, _arms, _run_with_accepted_fixes

pytest.importorskip("torch")


def _eval(setup, url, capsys, *flags: str) -> dict:
    assert main(["eval", "--data", str(setup["root"] / "world"), "--split", "val_unseen", "--policy", "lm", "--model",
                 str(setup["root"] / "model"), "--decode", "score", "--limit", "2", "--record", "--db", url, "--json",
                 *flags]) == 0
    return json.loads(capsys.readouterr().out)


def test_a_run_keeps_its_precision_and_re_decisions_load_the_model_in_it(setup, capsys, tmp_path):
    url = f"sqlite:///{tmp_path / 'runs.db'}"
    half, full = _eval(setup, url, capsys, "--dtype", "bfloat16"), _eval(setup, url, capsys)
    assert half["policy_config"]["dtype"] == "bfloat16" and full["policy_config"]["dtype"] == "float32"
    db = open_database(url)
    try:
        source, plain = run_source(db, half["run"]), run_source(db, full["run"])
    finally:
        db.close()
    assert source.config["dtype"] == "bfloat16" and source.dtype() == "bfloat16" and plain.dtype() == "float32"
    as_made = argparse.Namespace(model=None, adapter=None, dtype=None)
    assert load_policy(source, as_made).dtype == "bfloat16"
    assert load_policy(source, argparse.Namespace(model=None, adapter=None, dtype="float32")).dtype == "float32"
    assert main(["blame", "--run", str(half["run"]), "--db", url, "--limit", "1", "--dtype", "float16", "--json"]) == 0
    captured = capsys.readouterr()
    assert (f"warning: run {half['run']} was made computing in bfloat16; this loads the model in float16 (--dtype)"
            in captured.err)
    db = open_database(url)
    try:  # the report says which precision re-decided the run
        blamed = json.loads(captured.out)
        assert blame_report(db, blamed["report"]).config["dtype"] == "float16"
        assert blamed["config"] == blame_report(db, blamed["report"]).config  # --json says so too
    finally:
        db.close()


def test_a_re_decision_in_the_run_s_own_precision_warns_of_nothing(setup):
    half = RunSource(1, "val_unseen", "", "", "", "", "score", {"dtype": "bfloat16"})
    older = RunSource(2, "val_unseen", "", "", "", "", "score", {})  # stored before --dtype: loaded as saved
    assert precision_warning(half, "bfloat16") is None and precision_warning(older, "bfloat16") is None
    assert precision_warning(older, "float32", "float32") is None
    assert "run 1 was made computing in bfloat16; this loads the model in float32" in precision_warning(half, "float32", "auto")
    assert "run 2 was made computing in float32; this loads the model in bfloat16" in precision_warning(older, "bfloat16", "bfloat16")


def test_a_baseline_given_a_precision_is_refused(setup, capsys):
    assert main(["eval", "--data", str(setup["root"] / "world"), "--split", "val_unseen", "--policy", "random",
                 "--dtype", "bfloat16"]) == 2
    assert "--model, --adapter, --decode, --dtype, --threads and --device apply to --policy lm only" in capsys.readouterr().err


def test_eval_decides_on_the_threads_asked_and_refuses_none_before_any_work(setup, capsys):
    import torch

    world, model = str(setup["root"] / "world"), str(setup["root"] / "model")
    before = torch.get_num_threads()
    try:
        for threads in (2, 1):
            assert main(["eval", "--data", world, "--split", "val_unseen", "--policy", "lm", "--model", model,
                         "--limit", "1", "--threads", str(threads), "--json"]) == 0
            assert torch.get_num_threads() == threads  # the tiny model alone would take 1
    finally:
        torch.set_num_threads(before)
    capsys.readouterr()
    assert main(["eval", "--data", str(setup["root"] / "nowhere"), "--policy", "lm", "--threads", "0"]) == 2
    assert "error: --threads=0: at least 1 CPU thread" in capsys.readouterr().err  # before the missing folder
    assert main(["eval", "--data", world, "--split", "val_unseen", "--policy", "random", "--threads", "2"]) == 2
    assert "--threads and --device apply to --policy lm only" in capsys.readouterr().err


def test_the_loop_trains_and_evaluates_every_arm_in_run_a_s_precision(setup, capsys, tmp_path):
    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys, "--dtype", "bfloat16")
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(tmp_path / "loop"), "--db", url, *_LOOP_ARMS]) == 0
    result = json.loads(capsys.readouterr().out)
    db = open_database(url)
    try:
        assert [run_source(db, r).config.get("dtype") for r in [int(run), *_arms(result)]] == ["bfloat16"] * 6
    finally:
        db.close()
    manifest = json.loads((tmp_path / "loop" / "adapter" / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["config"]["dtype"] == "bfloat16"  # the adapter trained over the base as run A loaded it


def test_compare_says_how_two_runs_were_made_differently(setup, capsys, tmp_path):
    from core.eval.rollout import MAX_STEPS

    url = f"sqlite:///{tmp_path / 'runs.db'}"
    full, again = _eval(setup, url, capsys), _eval(setup, url, capsys)
    half = _eval(setup, url, capsys, "--dtype", "bfloat16", "--max-steps", "3")
    compared = ["compare", "--run", str(full["run"]), "--db", url, "--run"]
    assert main([*compared, str(half["run"]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["made_differently"] == [
        {"aspect": "precision", "a": "float32", "b": "bfloat16"}, {"aspect": "step cap", "a": str(MAX_STEPS), "b": "3"}]
    assert main([*compared, str(half["run"])]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == f"  made differently: precision float32 -> bfloat16; step cap {MAX_STEPS} -> 3"
    assert main([*compared, str(again["run"]), "--json"]) == 0  # the same model, made alike: nothing said
    assert json.loads(capsys.readouterr().out)["made_differently"] == []
    assert main([*compared, str(again["run"])]) == 0
    assert "made differently" not in capsys.readouterr().out


def test_a_stored_sweep_keeps_the_model_and_precision_that_re_decided_it(setup, capsys, tmp_path):
    from core.eval.rollout import MAX_STEPS
    from storage import sweep_reports

    url = f"sqlite:///{tmp_path / 'runs.db'}"
    half = _eval(setup, url, capsys, "--dtype", "bfloat16")
    assert main(["sweep", "--run", str(half["run"]), "--db", url, "--rule", "drop-details", "--limit", "1",
                 "--dtype", "float16", "--no-rerollout", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    swept = printed["sweep"]
    db = open_database(url)
    try:
        [stored] = [s for s in sweep_reports(db, half["run"]) if s.id == swept]
    finally:
        db.close()
    assert stored.config == {"model": str(setup["root"] / "model"), "adapter": "", "dtype": "float16", "limit": 1,
                             "max_steps": MAX_STEPS, "rerollout": False}
    assert printed["config"] == stored.config  # --json says how it re-decided, as the stored sweep keeps it


def test_the_loop_trains_and_evaluates_on_the_threads_asked(setup, capsys, tmp_path):
    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys)
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(tmp_path / "zero"), "--db", url, "--threads", "0",
                 *_LOOP_ARMS]) == 2
    assert "--threads=0: at least 1 CPU thread" in capsys.readouterr().err
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(tmp_path / "loop"), "--db", url, "--threads", "2",
                 *_LOOP_ARMS]) == 0
    capsys.readouterr()
    manifest = json.loads((tmp_path / "loop" / "adapter" / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["config"]["threads"] == 2 and manifest["machine"]["threads"] == 2
