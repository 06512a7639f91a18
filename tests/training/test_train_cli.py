"""``langnav train`` through the CLI: what it writes and prints, then ``eval`` of what it trained."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from app.cli import main  # noqa: E402
from core.training.recipe import train_from_records  # noqa: E402
from core.training.trainer import TrainConfig  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def _readme_step_fields() -> set[str]:
    """The decision fields README.md says every `--policy lm` step of results.json keeps."""
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    sentence = text.split("every step of `results.json` keeps its decision:", 1)[1].replace("\n", " ").split(". ", 1)[0]
    sentence = re.sub(r"`scores` \([^)]*\)", "`scores`", sentence)
    fields = set(re.findall(r"`([a-z_]+)`", sentence)) - {"logp_sum", "logp_mean", "n_tokens", "probability"}
    assert {"choice", "runner_up_answer", "truncated_tokens"} <= fields, fields
    return fields


def test_cli_train_keeps_the_scans_it_took_in_the_manifest(tmp_path, synthetic_world, capsys):
    """``train --scans`` trains on those houses only (`app.commands.demos`) and its manifest's
    ``data`` says so, as it says ``exclude_scans``; a scan the world lacks is refused before any training."""
    data, out = str(synthetic_world.root), tmp_path / "model"
    assert main(["train", "--data", data, "--split", "val_seen", "--out", str(out), "--preset", "tiny", "--vocab-size", "300",
                 "--epochs", "1", "--limit", "2", "--scans", "synth01", "--threads", "1", "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert (manifest["data"]["scans"], manifest["data"]["exclude_scans"]) == ("synth01", "")
    assert json.loads((out / "manifest.json").read_text())["data"]["scans"] == "synth01"
    assert main(["train", "--data", data, "--split", "val_seen", "--out", str(tmp_path / "other"), "--preset", "tiny",
                 "--scans", "elsewhere"]) == 2
    assert "error: --scans='elsewhere': scans of" in capsys.readouterr().err and not (tmp_path / "other").exists()


def test_cli_train_says_when_limit_is_past_the_split(tmp_path, synthetic_world, capsys):
    """``train --limit 50`` on 3 instructions trained on the 3 without a word."""
    assert main(["train", "--data", str(synthetic_world.root), "--split", "train", "--out", str(tmp_path / "model"),
                 "--preset", "tiny", "--vocab-size", "300", "--epochs", "1", "--limit", "50", "--threads", "1",
                 "--json"]) == 0
    assert "train: note: --limit 50 is past train's 3 instructions: all of them\n" in capsys.readouterr().err


def test_cli_train_then_eval_with_the_lm(tmp_path, synthetic_world, capsys):
    out = tmp_path / "model"
    data = str(synthetic_world.root)
    assert main(["train", "--data", data, "--split", "val_seen", "--out", str(out), "--preset", "tiny",
                 "--vocab-size", "300", "--epochs", "2", "--val-seed", "5", "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["data"]["split"] == "val_seen" and manifest["data"]["rho"] == 0.0
    assert manifest["config"]["val_seed"] == 5 and manifest["seed"] == 0
    results = tmp_path / "results.json"
    assert main(["eval", "--data", data, "--split", "val_seen", "--policy", "lm", "--model", str(out),
                 "--decode", "score", "--out", str(results), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["policy_config"]["decode"] == "score" and payload["metrics"]["count"] == 6
    step = json.loads(results.read_text())[0]["steps"][0]
    assert _readme_step_fields() <= set(step) and {"logp_sum", "logp_mean", "n_tokens", "probability"} <= set(step["scores"][0])
    steps = [s for entry in json.loads(results.read_text()) for s in entry["steps"]]
    assert payload["reading"] == {"decisions": len(steps), "unmatched": sum(s["greedy_kind"] == "unmatched" for s in steps),
                                  "unmatched_drove": 0, "truncated": 0, "truncated_tokens_max": 0}  # scored: none drove
    assert step["choice"] == step["scored_choice"]
    assert main(["eval", "--data", data, "--split", "val_seen", "--policy", "lm", "--model", str(out),
                 "--scans", "synth01", "--limit", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metrics"]["count"] == 2
    assert main(["eval", "--data", data, "--policy", "lm", "--model", str(out), "--scans", "elsewhere"]) == 2
    assert "--scans='elsewhere': scans of" in (err := capsys.readouterr().err) and "has no such scan (1 scan(s): synth01)" in err
    assert main(["train", "--data", data, "--out", str(out), "--lora", "4"]) == 2
    assert "needs both --base" in capsys.readouterr().err
    assert main(["train", "--data", data, "--out", str(tmp_path / "further"), "--adapter", str(out)]) == 2
    assert "error: --adapter=" in (err := capsys.readouterr().err) and "pass --base MODEL_DIR too" in err
    assert main(["train", "--data", data, "--out", str(tmp_path / "further"), "--max-minutes", "-1"]) == 2
    assert "error: --max-minutes=-1.0: a positive number of minutes" in capsys.readouterr().err  # the option, not max_minutes
    assert main(["train", "--data", data, "--out", str(tmp_path / "further"), "--base", str(out), "--adapter", str(out),
                 "--lora-alpha", "8"]) == 2
    assert "error: --lora-alpha=8.0" in (err := capsys.readouterr().err) and "the adapter keeps its own" in err
    weights = (out / "model.safetensors").read_bytes()
    assert main(["train", "--data", data, "--split", "val_seen", "--out", str(out), "--preset", "tiny"]) == 2
    err = capsys.readouterr().err
    assert "a new or empty directory (it holds config.json" in err and "pass --overwrite" in err
    assert (out / "model.safetensors").read_bytes() == weights  # nothing replaced


@pytest.mark.real_data
def test_tokenizer_demos_teach_a_scratch_tokenizer_the_other_domain(tmp_path, synthetic_world, r2r_dir, capsys):
    """A model trained on the synthetic world whose tokenizer also read 30 real R2R runs cuts real
    R2R prompts into fewer tokens than one that did not; a base model's tokenizer cannot change."""
    from transformers import AutoTokenizer

    from core.training.demonstrations import read_demos

    r2r = tmp_path / "r2r.jsonl"
    assert main(["demos", "--data", str(r2r_dir), "--split", "train", "--limit", "30", "--out", str(r2r)]) == 0
    train = ["train", "--data", str(synthetic_world.root), "--split", "val_seen", "--preset", "tiny", "--vocab-size", "600",
             "--epochs", "1", "--json"]
    assert main([*train, "--out", str(tmp_path / "world")]) == 0
    capsys.readouterr()
    assert main([*train, "--out", str(tmp_path / "joint"), "--tokenizer-demos", str(r2r)]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["data"]["tokenizer_records"] == len(read_demos(r2r)) and len(manifest["data"]["tokenizer_fingerprint"]) == 64
    assert manifest["data"]["tokenizer_demos"] == [str(r2r)]
    prompts = [record.prompt for record in read_demos(r2r)]
    count = lambda name: sum(len(AutoTokenizer.from_pretrained(tmp_path / name)(p)["input_ids"]) for p in prompts)  # noqa: E731
    assert count("joint") < 0.8 * count("world")
    assert main(["train", "--data", str(synthetic_world.root), "--out", str(tmp_path / "ft"), "--base", str(tmp_path / "world"),
                 "--tokenizer-demos", str(r2r)]) == 2
    assert "only when training from scratch" in capsys.readouterr().err
    assert not (tmp_path / "ft").exists()


def test_a_model_trained_with_object_details_is_evaluated_with_them(tmp_path, synthetic_world, capsys):
    """The manifest of `train --objects` says how its prompts were laid out; `eval` follows it
    (and says so) unless told otherwise, and a recorded run keeps the layout for its replays."""
    from storage import open_database, run_source

    out, data = tmp_path / "model", str(synthetic_world.root)
    assert main(["train", "--data", data, "--split", "val_seen", "--out", str(out), "--preset", "tiny", "--vocab-size", "300",
                 "--epochs", "1", "--objects", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["data"]["objects"] is True
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    evaluate = ["eval", "--data", data, "--split", "val_seen", "--policy", "lm", "--model", str(out), "--limit", "2"]
    assert main([*evaluate, "--record", "--db", url, "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["prompt_options"]["object_details"] is True and payload["prompt_options_from"] == "model manifest"
    db = open_database(url)
    assert run_source(db, payload["run"]).options().object_details is True
    db.close()
    assert main([*evaluate, "--no-objects", "--json"]) == 0
    captured = capsys.readouterr()
    payload = json.loads(captured.out)
    assert payload["prompt_options"]["object_details"] is False and payload["prompt_options_from"] == "--no-objects"
    assert (f"eval: warning: --no-objects, but {out / 'manifest.json'} says the model was trained with object details "
            "(data.objects: true): it reads a prompt layout it was not trained on\n") in captured.err
    assert main(evaluate) == 0
    assert "object details on (model manifest)" in capsys.readouterr().out
    assert main(["eval", "--data", data, "--split", "val_seen", "--limit", "2"]) == 0  # a baseline: the default layout
    assert "object details" not in capsys.readouterr().out
    assert main(["eval", "--data", data, "--split", "val_seen", "--limit", "2", "--objects", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["prompt_options_from"] == "--objects"


def test_saving_prints_no_progress_bar_of_transformers_and_leaves_its_bars_as_they_were(tmp_path, synthetic_world, capsys):
    """``train`` printed transformers' "Writing model shards" bar on stderr after its own."""
    from transformers.utils import logging as hf_logging

    was = hf_logging.is_progress_bar_enabled()
    hf_logging.enable_progress_bar()
    try:
        assert main(["train", "--data", str(synthetic_world.root), "--split", "val_seen", "--out", str(tmp_path / "m"),
                     "--preset", "tiny", "--vocab-size", "300", "--epochs", "1", "--threads", "1"]) == 0
        assert "Writing model shards" not in capsys.readouterr().err and (tmp_path / "m" / "model.safetensors").is_file()
        assert hf_logging.is_progress_bar_enabled()
    finally:
        (hf_logging.enable_progress_bar if was else hf_logging.disable_progress_bar)()


def test_train_warns_when_steps_did_not_fit_the_context():
    from app.commands.train import dropped_text

    manifest = {"data": {"packing": {"sequences": 20, "steps": 55, "unpacked": 0, "dropped": 57}}, "model": {"context": 330}}
    assert dropped_text(manifest) == ("\nwarning: 57 of 112 training steps were left out: longer than the model's context "
                                      "(330 tokens); manifest data.packing counts them")
    manifest["data"]["packing"]["dropped"] = 0
    assert dropped_text(manifest) == ""


def test_the_train_line_tells_the_optimisation_from_the_whole_call():
    """One step of 1 s inside a 14 s call (tokenizer, loading, validation, saving) read '1 steps, …
    1 s' while the progress bar had shown 14 s for that step."""
    from app.commands.train import trained_text

    manifest = {"model": {"parameters": 1000, "trainable": 10, "context": 512}, "total_wall_s": 14.2,
                "training": {"steps": 1, "tokens_per_s": 900.0, "wall_s": 1.1}, "metrics": {"val_loss": 0.25},
                "data": {"packing": {"dropped": 0, "steps": 8}}}
    text = trained_text(Path("/m"), manifest)
    assert text.startswith("wrote /m (1,000 parameters, 10 trained, 1 step, 900 tokens/s, 1 s of optimisation, "
                           "14 s with loading, validation and saving)\nval_loss=0.2500")
    manifest["training"]["steps"] = 2
    assert "2 steps" in trained_text(Path("/m"), manifest)
    manifest["continued_from"] = {"adapter": "/a1", "digest": "sha256:0"}
    assert trained_text(Path("/a2"), manifest).startswith("wrote /a2: adapter /a1, trained further (1,000 parameters")
    manifest.update(config={"val_fraction": 0.05}, metrics={"train_loss": 7.0})
    manifest["data"]["val"] = {"rows": 0, "steps": 0}  # ten paths: 5 % of them holds out none
    assert trained_text(Path("/m"), manifest).endswith("train_loss=7.0000  (no validation: --val-fraction 0.05 of so "
                                                       "few paths holds out none; give more instructions or a larger "
                                                       "--val-fraction to measure val_loss)")
    manifest["config"]["val_fraction"] = 0.0  # asked for none: nothing to explain
    assert trained_text(Path("/m"), manifest).endswith("train_loss=7.0000")


def test_the_train_line_says_when_max_minutes_stopped_the_training():
    """A run cut by --max-minutes (2,645 of 2,888 steps) printed the same line as a finished one: only
    its manifest said stopped_early."""
    from app.commands.train import trained_text

    manifest = {"model": {"parameters": 1000, "trainable": 1000, "context": 512}, "total_wall_s": 385.0,
                "config": {"max_minutes": 6.0, "val_fraction": 0.05}, "metrics": {"train_loss": 0.315},
                "training": {"steps": 2645, "planned_steps": 2888, "stopped_early": True, "tokens_per_s": 9.0,
                             "wall_s": 360.1}, "data": {"packing": {"dropped": 0, "steps": 8}}}
    assert trained_text(Path("/m"), manifest).endswith(
        "train_loss=0.3150\nwarning: stopped early at --max-minutes 6: 2645 of 2888 planned steps "
        "(manifest training.stopped_early); raise --max-minutes for the whole schedule")
    manifest["training"]["stopped_early"] = False
    assert "stopped early" not in trained_text(Path("/m"), manifest)


def test_a_bad_base_is_refused_before_the_demonstrations_are_made(tmp_path, synthetic_world, capsys, monkeypatch):
    import app.commands.train as train_command

    monkeypatch.setattr(train_command, "_data_info", lambda args: pytest.fail("demonstrations made before --base was checked"))
    argv = ["train", "--data", str(synthetic_world.root), "--out", str(tmp_path / "out"), "--lora", "8", "--base"]
    assert main([*argv, str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'none'}: model directory not found"
    adapter = tmp_path / "adapter"
    adapter.mkdir()
    (adapter / "adapter_config.json").write_text("{}", encoding="utf-8")
    assert main([*argv, str(adapter)]) == 2
    assert f"error: {adapter}: a PEFT adapter, not a model directory: --base takes" in capsys.readouterr().err
    model = tmp_path / "model"
    lm_fixtures.untrained().save_pretrained(model)
    lm_fixtures.tokenizer().save_pretrained(model)
    capsys.readouterr()  # transformers' saving bar
    assert main(["train", "--data", str(synthetic_world.root), "--out", str(tmp_path / "out"), "--base", str(model),
                 "--adapter", str(model)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {model}: no adapter_config.json: not a PEFT adapter directory"
    (adapter / "manifest.json").write_text('{"base_fingerprint": "another model"}', encoding="utf-8")
    (adapter / "adapter_model.safetensors").write_bytes(b"")
    assert main(["train", "--data", str(synthetic_world.root), "--out", str(tmp_path / "out"), "--base", str(model),
                 "--adapter", str(adapter)]) == 2  # an adapter of another base: before the demonstrations, too
    assert capsys.readouterr().err.strip() == (f"error: {adapter}: adapter was trained for another base model, not {model} "
                                               "(manifest base_fingerprint differs)")
    assert not (tmp_path / "out").exists()


def test_the_manifest_records_the_command_as_langnav_or_python_m_app_cli_typed_it(monkeypatch):
    from app.commands.train import _command_line

    for program in ("/usr/local/bin/langnav", "/home/me/langnav-studio/app/cli.py"):  # `python -m app.cli` is langnav
        monkeypatch.setattr("sys.argv", [program, "train", "--data", "my data", "--out", "m"])
        assert _command_line() == "langnav train --data 'my data' --out m"
    monkeypatch.setattr("sys.argv", ["/usr/bin/pytest", "-q"])  # main() called by another program: its argv is not ours
    assert _command_line() is None


def test_training_gives_the_process_its_torch_threads_back(tmp_path):
    """Training sets torch's threads (``--threads``, default 1) process-wide; a loop evaluating a
    large model after its finetune went on with one thread. They are restored afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        manifest = train_from_records(list(lm_fixtures.records())[:8], tmp_path / "m",
                                      TrainConfig(preset="tiny", epochs=1, val_fraction=0.0, threads=1))
        assert manifest["machine"]["threads"] == 1 and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
