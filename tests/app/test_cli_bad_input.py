"""Every bad-input case of issue 2 through the CLI: exit code 2, exactly one ``error:`` line on
stderr naming file, key and problem, no traceback (cases in tests/bad_inputs.py)."""

from __future__ import annotations

import pytest

from app.cli import main
from core.errors import DataError
from tests.bad_inputs import CASES, assert_names


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_exits_2_with_one_error_line(synthetic_world, capsys, case):
    case.breaks(synthetic_world)
    code, out, err = run_cli(case.argv(synthetic_world), capsys)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and out == ""
    assert_names(lines[0], case, synthetic_world.root)


@pytest.mark.parametrize("argv, problem", [
    (["prompt", "--split", "val_seen", "--instr-id", "1_0", "--step", "9"], "the teacher stops at step 4; there is no step 9"),
    (["prompt", "--split", "val_seen", "--instr-id", "1_0", "--step", "0"], "--step=0: a step number from 1"),
    (["eval", "--split", "val_seen", "--policy", "greedy"], "error: --policy='greedy': one of random, shortest"),
    (["eval", "--split", "val_seen", "--limit", "0"], "--limit=0"),
    (["score", "--split", "val_unseen", "RESULTS"], "unknown split 'val_unseen'"),
    (["eval", "--split", "val_seen", "--scans", " , "], "--scans=' , ': scan names separated by commas"),
])
def test_bad_arguments_exit_2(synthetic_world, capsys, argv, problem):
    argv = [str(synthetic_world.root.parent / "r.json") if a == "RESULTS" else a for a in argv]
    code, out, err = run_cli([argv[0], "--data", str(synthetic_world.root), *argv[1:]], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and problem in err, err


@pytest.mark.parametrize("argv, problem", [
    (["demos", "--rho", "1.5"], "--rho=1.5: a probability in [0, 1]"),
    (["demos", "--max-steps", "0"], "--max-steps=0: at least 1"),
    (["train", "--rho", "1.5"], "--rho=1.5: a probability in [0, 1]"),
    (["train", "--vocab-size", "10"], "--vocab-size=10: at least 259"),
    (["train", "--max-token-length", "0"], "--max-token-length=0: at least 1 character"),
])
def test_demo_and_tokenizer_settings_are_named_as_typed(synthetic_world, capsys, tmp_path, argv, problem):
    """``demos --rho 1.5`` said ``rho=1.5`` and ``train --vocab-size 10`` ``vocab_size=10`` (the
    library's field names, the latter after the demonstrations were made), and ``--max-token-length
    0`` (a longest token of no characters) trained a model; each is now an error naming the option,
    before any file is written."""
    out = tmp_path / ("d.jsonl" if argv[0] == "demos" else "model")
    code, stdout, err = run_cli([argv[0], "--data", str(synthetic_world.root), *argv[1:], "--out", str(out)], capsys)
    assert code == 2 and stdout == "" and not out.exists()
    assert err.count("\n") == 1 and err.startswith(f"error: {problem}"), err


@pytest.mark.parametrize("options, problem", [
    (["--rho", "0.2"], "--rho=0.2: no --rho with --demos"),
    (["--scans", "a", "--limit", "3"], "--limit=3: no --limit, --scans with --demos"),
    (["--data", "DATA", "--objects"], "--data='DATA': no --data, --objects with --demos"),
    (["--split", "val_seen"], "--split='val_seen': no --split with --demos"),
])
def test_options_that_shape_demonstrations_are_refused_with_a_demos_file(synthetic_world, capsys, tmp_path, options, problem):
    """``train --demos FILE`` trained on FILE and silently ignored ``--rho``, ``--scans`` and the
    other options that shape the demonstrations ``train`` makes itself; each is now an error
    naming them, before anything is trained or written."""
    demos, out = tmp_path / "demos.jsonl", tmp_path / "model"
    demos.write_text("", encoding="utf-8")
    options = [str(synthetic_world.root) if a == "DATA" else a for a in options]
    code, stdout, err = run_cli(["train", "--demos", str(demos), *options, "--out", str(out)], capsys)
    assert code == 2 and stdout == "" and not out.exists()
    assert err.count("\n") == 1 and err.startswith("error: " + problem.replace("DATA", str(synthetic_world.root))), err
    assert f"with --demos {demos}: the file holds demonstrations made already" in err


@pytest.mark.parametrize("command", [["eval", "--policy", "random"], ["demos", "--out", "OUT"]])
def test_a_split_without_instructions_is_refused(synthetic_world, capsys, tmp_path, command):
    """An episodes file holding ``[]`` evaluated to "instructions 0" and wrote 0 records, exit 0;
    it is the same error, naming the file, as `Dataset.episodes` raises from Python."""
    path = synthetic_world.root / "annotations" / "R2R_empty.json"
    path.write_text("[]", encoding="utf-8")
    argv = [str(tmp_path / "d.jsonl") if a == "OUT" else a for a in command]
    code, out, err = run_cli([argv[0], "--data", str(synthetic_world.root), "--split", "empty", *argv[1:]], capsys)
    assert code == 2 and out == "" and err == f"error: {path}: no episodes: an annotation file lists at least one path " \
        "(LANGNAV_FORMAT §10); remove the file if the split has none\n", err
    assert not (tmp_path / "d.jsonl").exists()
    with pytest.raises(DataError) as caught:
        synthetic_world.dataset().instructions("empty")
    assert f"error: {caught.value}\n" == err


def test_no_dataset_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("LANGNAV_DATA", raising=False)
    code, _, err = run_cli(["eval", "--split", "val_seen"], capsys)
    assert code == 2 and err.startswith("error: no dataset: pass --data DIR") and err.count("\n") == 1


def test_out_must_not_be_a_directory(synthetic_world, capsys):
    code, out, err = run_cli(["eval", "--data", str(synthetic_world.root), "--out", str(synthetic_world.root)], capsys)
    assert code == 2 and out == "" and err.startswith("error: --out=") and "not a directory" in err


def test_max_steps_caps_cli_rollouts(synthetic_world, capsys, tmp_path):
    import json

    out = tmp_path / "r.json"
    code, stdout, _ = run_cli(["eval", "--data", str(synthetic_world.root), "--policy", "random", "--seed", "1",
                               "--max-steps", "1", "--out", str(out), "--json"], capsys)
    assert code == 0 and json.loads(stdout)["metrics"]["count"] == 6
    assert all(len(e["trajectory"]) <= 2 and len(e["steps"]) == 1 for e in json.loads(out.read_text()))


@pytest.mark.parametrize("raised, said", [
    (FileNotFoundError(2, "No such file or directory", "/x/weights"), "error: /x/weights: No such file or directory"),
    (FileNotFoundError("Can't find 'adapter_config.json' at '/x'"), "error: Can't find 'adapter_config.json' at '/x'"),
    (OSError(28, "No space left on device"), "error: No space left on device"),
    (PermissionError(), "error: PermissionError"),
])
def test_an_os_error_is_one_line_with_what_is_known_of_it(capsys, raised, said):
    """A library's ``FileNotFoundError("message")`` has no file name or reason: its message is
    shown (it read "None: None")."""
    from app.errors import run_reporting_errors

    def failing() -> int:
        raise raised

    assert run_reporting_errors(failing) == 2
    assert capsys.readouterr().err.strip() == said


def test_a_reader_that_closes_the_pipe_early_gets_no_error_line():
    """``langnav review … | head`` ended with "error: Broken pipe" on stderr."""
    import subprocess
    import sys

    script = ("import sys\nfrom app.errors import run_reporting_errors\n"
              "def command():\n    for _ in range(200000):\n        print('a line of output')\n    return 0\n"
              "sys.exit(run_reporting_errors(command))\n")
    writer = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    writer.stdout.readline()
    writer.stdout.close()  # the reader leaves, as head does
    _, err = writer.communicate(timeout=60)
    assert writer.returncode == 0 and err == b"", err


@pytest.mark.parametrize("options, problem", [
    (["--base", "BASE", "--preset", "tiny"], "--preset='tiny': no --preset with --base BASE: a model trained from scratch only"),
    (["--base", "BASE", "--vocab-size", "512", "--max-token-length", "8"],
     "--vocab-size=512: no --vocab-size, --max-token-length with --base BASE"),
    (["--base", "BASE", "--lora-alpha", "32"], "--lora-alpha=32.0: LoRA's alpha: only with --base MODEL_DIR --lora RANK"),
    (["--preset", "tiny", "--lora-alpha", "32"], "--lora-alpha=32.0: LoRA's alpha"),
])
def test_options_a_training_would_ignore_are_refused(synthetic_world, capsys, tmp_path, options, problem):
    """``train --base M --preset tiny`` finetuned M, whatever its size, and wrote ``preset: tiny`` in
    its manifest's config; ``--vocab-size``, ``--max-token-length`` with ``--base`` and ``--lora-alpha``
    without ``--lora`` were ignored as silently. Each is now an error naming it, before anything is
    trained or written."""
    from core.policy.lm import default_model_dir

    base, out = str(default_model_dir()), tmp_path / "model"
    options = [base if a == "BASE" else a for a in options]
    code, stdout, err = run_cli(["train", "--data", str(synthetic_world.root), *options, "--out", str(out)], capsys)
    assert code == 2 and stdout == "" and not out.exists()
    assert err.count("\n") == 1 and err.startswith("error: " + problem.replace("BASE", base)), err
