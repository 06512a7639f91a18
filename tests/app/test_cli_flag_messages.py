"""What a CLI error says about the option the user typed: a long value is cut (its first 60
characters and its length), and the option is named as typed (``--policy``, not ``policy``)."""

from __future__ import annotations

import pytest

from app.cli import main

LONG = "n" * 201
CUT = repr("n" * 60) + "… (201 characters)"


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _argv(argv: list[str], world, tmp_path) -> list[str]:
    """``argv`` with DATA, DB (a new, empty database) and OUT filled in."""
    from storage.database import open_database

    values = {"DATA": str(world.root), "DB": f"sqlite:///{tmp_path / 'studio.db'}", "OUT": str(tmp_path / "out")}
    if "DB" in argv:
        open_database(values["DB"]).close()
    return [values.get(a, a) for a in argv]


@pytest.mark.parametrize("argv, said", [
    (["eval", "--data", "DATA", "--scans", LONG], f"error: --scans={CUT}: scans of "),
    (["eval", "--data", "DATA", "--policy", LONG], f"={CUT}: one of random, shortest, lm"),
    (["review", "--db", "DB", "--set", LONG], f"error: unknown correction set {CUT} (known: none)"),
    (["export", "--db", "DB", "--set", LONG, "--out", "OUT"], f"error: unknown correction set {CUT} (known: none)"),
])
def test_a_long_value_is_cut_in_the_message(synthetic_world, capsys, tmp_path, argv, said):
    """A 201-character value was echoed whole (a line of 250 characters and more); the message now
    shows its first 60 characters and its length."""
    code, out, err = run_cli(_argv(argv, synthetic_world, tmp_path), capsys)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert said in err and LONG not in err, err
