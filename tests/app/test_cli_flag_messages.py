"""What a CLI error says about the option the user typed: a long value is cut (its first 60
characters and its length), and the option is named as typed (``--policy``, not ``policy``)."""

from __future__ import annotations

import json

import pytest

from app.cli import main

LONG = "n" * 201
CUT = repr("n" * 60) + "… (201 characters)"


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _argv(argv: list[str], world, tmp_path) -> list[str]:
    """``argv`` with DATA, DB (a new database holding one empty correction set, ``s``) and OUT filled in."""
    from storage.corrections import create_set
    from storage.database import open_database

    values = {"DATA": str(world.root), "DB": f"sqlite:///{tmp_path / 'studio.db'}", "OUT": str(tmp_path / "out")}
    if "DB" in argv:
        db = open_database(values["DB"])
        create_set(db, "s", "tester")
        db.close()
    return [values.get(a, a) for a in argv]


@pytest.mark.parametrize("argv, said", [
    (["eval", "--data", "DATA", "--scans", LONG], f"error: --scans={CUT}: scans of "),
    (["eval", "--data", "DATA", "--policy", LONG], f"={CUT}: one of random, shortest, lm"),
    (["review", "--db", "DB", "--set", LONG], f"error: unknown correction set {CUT} (known: s)"),
    (["export", "--db", "DB", "--set", LONG, "--out", "OUT"], f"error: unknown correction set {CUT} (known: s)"),
])
def test_a_long_value_is_cut_in_the_message(synthetic_world, capsys, tmp_path, argv, said):
    """A 201-character value was echoed whole (a line of 250 characters and more); the message now
    shows its first 60 characters and its length."""
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert said in err and LONG not in err, err


@pytest.mark.parametrize("argv, said", [
    (["eval", "--data", "DATA", "--policy", "bogus"], "error: --policy='bogus': one of random, shortest, lm"),
    (["eval", "--data", "DATA", "--policy", "random", "--threads", "2"], "error: --policy='random': --model, --adapter, --decode"),
    (["eval", "--data", "DATA", "--policy", "shortest", "--decode", "score"], "error: --policy='shortest': --model, --adapter"),
    (["export", "--db", "DB", "--set", "s", "--out", "OUT", "--replay", "-1"], "error: --replay=-1: a number of records, 0 or more"),
    (["export", "--db", "DB", "--set", "s", "--out", "OUT", "--workers", "0"], "error: --workers=0: a positive number of processes"),
])
def test_an_option_the_library_names_by_its_field_is_named_as_typed(synthetic_world, capsys, tmp_path, argv, said):
    """``eval --policy bogus`` said ``policy='bogus'``: `core.policy.factory` names its argument, and
    the CLI passed that on; a library field that is a destination of the command's options is now
    named by the option (export's progress bar may come first on stderr)."""
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err.count("error: ") == 1, err
    assert err.splitlines()[-1].startswith(said), err


def test_every_destination_maps_to_the_option_as_typed():
    """`option_flags` of ``export``: ``--set`` for ``set_name``, and no entry for ``--help``."""
    from app.cli import _command_parser, build_parser, option_flags

    parser = build_parser()
    args, _ = parser.parse_known_args(["export", "--set", "s", "--out", "o"])
    flags = option_flags(_command_parser(parser, args))
    assert flags["set_name"] == "--set" and flags["images_dir"] == "--images-dir" and "help" not in flags


NAME = "a non-empty name of at most 200 characters (the edit log's)"


@pytest.mark.parametrize("argv, said", [
    (["blame", "--db", "DB", "--run", "1", "--propose", LONG], f"error: --propose={CUT}: {NAME}\n"),
    (["blame", "--db", "DB", "--run", "1", "--propose", " "], f"error: --propose=' ': {NAME}\n"),
    (["blame", "--db", "DB", "--run", "1", "--propose", "fixes", "--author", LONG], f"error: --author={CUT}: {NAME}\n"),
    (["review", "--db", "DB", "--set", "s", "--reviewer", LONG], f"error: --reviewer={CUT}: {NAME}\n"),
])
def test_a_name_the_edit_log_cannot_take_is_refused_as_the_option(synthetic_world, capsys, tmp_path, argv, said):
    """``blame --propose`` with a name of 201 characters (or a blank one) blamed the whole run, then
    said ``set name: expected a non-empty name …`` (and ``--author`` ``author: …`` only once a fix
    was found); ``review --reviewer`` said ``reviewer: …`` after the set's lookup. Each is now
    refused first, naming the option."""
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err == said, err


@pytest.mark.parametrize("limit, said", [("-1", "error: --limit=-1: a number of episodes to list, 0 or more\n"), ("0", "")])
def test_compare_refuses_a_negative_limit(synthetic_world, capsys, tmp_path, limit, said):
    """``compare --limit -1`` listed every episode but the last (a slice ``[:-1]``), exit 0; a
    negative --limit is now an error naming it, 0 still lists none."""
    results = []
    for policy in ("random", "shortest"):
        results += ["--results", str(tmp_path / f"{policy}.json")]
        assert main(["eval", "--data", str(synthetic_world.root), "--policy", policy, "--out", results[-1]]) == 0
    capsys.readouterr()
    code, out, err = run_cli(["compare", "--data", str(synthetic_world.root), "--split", "val_seen", *results,
                              "--limit", limit, "--json"], capsys)
    assert (code, err) == ((2, said) if said else (0, "")), err
    assert said or json.loads(out)["rows"] == []


@pytest.mark.parametrize("argv, said", [
    (["eval", "--data", "DATA", "--split", LONG], f"error: unknown split {CUT} in DATA (no such annotation file; available: train, val_seen)\n"),
    (["eval", "--data", "DATA", "--split", "s" * 300],
     f"error: unknown split {'s' * 60!r}… (300 characters) in DATA (no such annotation file; available: train, val_seen)\n"),
    (["prompt", "--data", "DATA", "--split", "val_seen", "--instr-id", LONG],
     f"error: instr_id {CUT} is not of the form PATHID_K (e.g. 6488_0)\n"),
])
def test_a_long_split_or_instruction_id_is_cut(synthetic_world, capsys, tmp_path, argv, said):
    """``eval --split`` with 201 characters echoed the name twice (as the split and its file's name),
    with 300 it failed as the system's "File name too long" with the whole path; ``prompt
    --instr-id`` echoed the id whole. Each now shows the value cut."""
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err == said.replace("DATA", str(synthetic_world.root)), err


@pytest.mark.parametrize("argv, said", [
    (["world", "render", "--data", "DATA", "--scan", "synth01", "--viewpoint", LONG, "--out", "OUT.png"],
     f"error: scan synth01: unknown or excluded viewpoint {CUT}\n"),
    (["world", "render", "--data", "DATA", "--scan", "s" * 300, "--viewpoint", "a", "--out", "OUT.png"],
     f"error: DATA/connectivity: no navigation graph for scan {'s' * 60!r}… (300 characters)\n"),
])
def test_a_long_scan_or_viewpoint_is_cut(synthetic_world, capsys, tmp_path, argv, said):
    """``world render --viewpoint`` with 201 characters echoed it whole; ``--scan`` with 300 failed as
    the system's "File name too long" with the whole path. Each now shows the value cut."""
    argv = [str(tmp_path / "x.png") if a == "OUT.png" else a for a in argv]
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err == said.replace("DATA", str(synthetic_world.root)), err
