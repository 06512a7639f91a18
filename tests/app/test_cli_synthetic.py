"""The three foundation commands on the `SyntheticWorld`, in their human-readable form."""

from __future__ import annotations

import json

from app.cli import main


def test_eval_then_score_text(synthetic_world, capsys, tmp_path):
    out = tmp_path / "runs" / "shortest.json"
    assert main(["eval", "--data", str(synthetic_world.root), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("shortest on val_seen\n") and "instructions  6" in text and "SR  100.0" in text
    assert text.rstrip().endswith(f"wrote {out}")
    assert [e["instr_id"] for e in json.loads(out.read_text())] == ["1_0", "1_1", "1_2", "2_0", "2_1", "2_2"]
    assert main(["score", "--data", str(synthetic_world.root), str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metrics"]["spl"] == 1.0
    part = tmp_path / "part.json"
    part.write_text(json.dumps(json.loads(out.read_text())[:2]))
    assert main(["score", "--data", str(synthetic_world.root), str(part)]) == 0
    assert capsys.readouterr().out.startswith(f"{part} on val_seen (covers 2 of the split's 6 instructions)\n")
    train = tmp_path / "train.json"
    assert main(["eval", "--data", str(synthetic_world.root), "--split", "train", "--out", str(train)]) == 0
    capsys.readouterr()
    assert main(["score", "--data", str(synthetic_world.root), str(train)]) == 2  # --split left at val_seen
    assert "(it is an instruction of split train)" in capsys.readouterr().err


def test_prompt_text_with_answer_and_objects(synthetic_world, capsys):
    argv = ["prompt", "--data", str(synthetic_world.root), "--split", "train", "--instr-id", "3_0", "--answer"]
    assert main(argv) == 0
    plain = capsys.readouterr().out
    assert plain.endswith("To your back is, \na hallway with a door\n\nYou chose:\na view 12\n")
    assert main([*argv, "--objects"]) == 0
    detailed = capsys.readouterr().out
    assert "a view 12\nDetails:\n10 10 110 60 - table - a wooden table\n0 0 5 5 - lamp - a bright lamp\n\n" in detailed
    assert main([*argv, "--step", "2"]) == 0
    assert capsys.readouterr().out.endswith("Step 2:\n\nTo your back is, \nf view 18\n\nYou chose:\nStop\n")


def test_sweep_without_rules_says_none_was_given(capsys, tmp_path):
    db = f"sqlite:///{tmp_path / 'none.db'}"
    assert main(["sweep", "--run", "1", "--db", db]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no --rule or --rules given: ") and "at least one rule" in err and "None" not in err
    rules = tmp_path / "rules.txt"
    rules.write_text("# only a comment\n\n", encoding="utf-8")
    assert main(["sweep", "--run", "1", "--db", db, "--rules", str(rules)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {rules} holds no rule and no --rule was given: ")


def test_an_unknown_option_is_reported_with_the_commands_usage(capsys):
    import pytest

    for argv, usage in ((["eval", "--seeds", "1"], "usage: langnav eval "),
                        (["world", "build", "--out", "w", "--bogus"], "usage: langnav world build ")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and err.startswith(usage), err
        assert f"error: unrecognized arguments: {argv[-1] if argv[0] == 'world' else '--seeds 1'}" in err


def test_a_limit_past_the_split_says_it_takes_all_of_it(synthetic_world, capsys):
    """``--limit 100000`` on a split of 6 instructions evaluated the 6 without a word."""
    assert main(["eval", "--data", str(synthetic_world.root), "--limit", "100000"]) == 0
    captured = capsys.readouterr()
    assert "instructions  6" in captured.out
    assert captured.err == "eval: note: --limit 100000 is past val_seen's 6 instructions: all of them\n"
    assert main(["eval", "--data", str(synthetic_world.root), "--limit", "6", "--scans", "synth01"]) == 0
    assert capsys.readouterr().err == ""  # a limit the split reaches says nothing
    assert main(["eval", "--data", str(synthetic_world.root), "--limit", "7", "--scans", "synth01", "--json"]) == 0
    assert capsys.readouterr().err.endswith("past val_seen's 6 instructions in --scans: all of them\n")
