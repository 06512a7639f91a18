"""README's "Using the library from Python" snippet runs as written: on a small generated world
(in place of ``~/.langnav/world``) with the shipped model, evaluating a few instructions. And every
``--flag`` the README names for a command (its usage blocks, a backticked ``langnav eval --flag``, a
``--flag`` followed by its list of commands) is an option of that command's parser."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
WORLD_PATH = '"~/.langnav/world"'
FLAG = re.compile(r"--[a-z][a-z0-9-]*")
#: a backticked command and its flags: `eval --true-captions`, `langnav world build` ... `--out`
COMMAND_FLAGS = re.compile(r"`(?:langnav )?((?:world )?[a-z]+)((?: \[?--[a-z][a-z0-9-]*[^`]*)+)`")
#: a backticked flag and the commands it is for: `--threads T` (`eval`, `studio`, ...)
FLAG_FOR = re.compile(r"`(--[a-z][a-z0-9-]*)[^`]*`\s*\(((?:`[^`]+`[,;]?\s*)+)")


def library_snippet() -> str:
    """The first ```python block of the README's library section."""
    section = README.read_text(encoding="utf-8").split("## Using the library from Python", 1)[1]
    match = re.search(r"```python\n(.*?)```", section.split("\n## ", 1)[0], re.S)
    assert match, "README: no ```python block under 'Using the library from Python'"
    return match.group(1)


def test_the_library_snippet_runs(tmp_path, capsys):
    pytest.importorskip("torch")
    from core.procgen.world import WorldConfig, build_world

    world = build_world(tmp_path / "world", WorldConfig(seed=1, scans=3, train_paths=4, val_seen_paths=2, val_unseen_paths=2))
    code = library_snippet()
    assert WORLD_PATH in code and 10 <= len(code.splitlines()) <= 25
    exec(compile(code.replace(WORLD_PATH, repr(str(world))), str(README), "exec"), {"__name__": "readme"})
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 3 and re.search(r"-> .* (flipped|unchanged)$", printed[1]), printed


def command_options() -> dict[str, set[str]]:
    """Every command's option strings, by name as typed: 'eval', 'world build', ..."""
    from app.cli import build_parser

    def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        return dict(actions[0].choices) if actions else {}

    options = {}
    for name, parser in subcommands(build_parser()).items():
        for action_name, action in subcommands(parser).items():
            options[f"{name} {action_name}"] = {o for a in action._actions for o in a.option_strings}
        options[name] = {o for a in parser._actions for o in a.option_strings}
    return options


def named_flags(text: str, commands: set[str]) -> list[tuple[str, str, str]]:
    """(command, flag, where) of each flag ``text`` names for one of ``commands``: every flag of a
    usage line ``langnav CMD ...`` in a ```bash block (its comment too), of a backticked ``CMD --flag``,
    and a backticked ``--flag`` followed by a parenthesised list of backticked commands."""
    found = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            match = re.match(r"\s*langnav ((?:world )?[a-z]+)", line)
            if match and match.group(1) in commands:
                found += [(match.group(1), flag, line.strip()) for flag in FLAG.findall(line)]
    for match in COMMAND_FLAGS.finditer(text):
        if match.group(1) in commands:
            found += [(match.group(1), flag, match.group(0)) for flag in FLAG.findall(match.group(2))]
    for match in FLAG_FOR.finditer(text):
        for listed in re.findall(r"`([^`]+)`", match.group(2)):
            command = listed.split(" --")[0]
            if command in commands:
                found.append((command, match.group(1), match.group(0)))
    return found


def unknown_flags(text: str) -> list[str]:
    """'CMD --flag (in: ...)' for each flag ``text`` names for a command whose parser lacks it."""
    options = command_options()
    return [f"{command} {flag} (in: {where})" for command, flag, where in named_flags(text, set(options))
            if flag not in options[command]]


def test_every_flag_the_readme_names_for_a_command_is_one_of_its_options():
    text = README.read_text(encoding="utf-8")
    assert len(named_flags(text, set(command_options()))) > 150  # the usage blocks, the prose and the lists are read
    assert unknown_flags(text) == []


@pytest.mark.parametrize("right, wrong", [("[--caption-error-rate 0.12]", "[--caption-eror-rate 0.12]"),
                                          ("[--include-pending]", "[--include-pendings]"),
                                          ("`eval --true-captions`", "`eval --true-caption`"),
                                          ("`--threads T` (`eval`, `studio`, `blame`, `sweep`)",
                                           "`--threads T` (`eval`, `studio`, `blame`, `compare`)")])
def test_a_misspelt_flag_in_the_readme_is_found(right, wrong):
    text = README.read_text(encoding="utf-8")
    assert right in text
    assert unknown_flags(text.replace(right, wrong, 1)), wrong


def test_every_command_but_the_studio_takes_json_as_the_readme_says():
    """README: "Every command but `studio` (and `world`'s two actions, each) takes `--json`"."""
    text = README.read_text(encoding="utf-8")
    assert "Every command but `studio` (and `world`'s two actions, each) takes `--json`" in text
    options = command_options()
    assert [name for name, flags in options.items() if name != "world" and ("--json" in flags) == (name == "studio")] == []


def test_the_world_build_line_gives_its_defaults():
    """The README's ``langnav world build [--seed 0] [--scans 36] [--caption-error-rate 0.12]`` are
    the parser's defaults (what a build without them makes: the embedded world)."""
    from app.cli import build_parser

    line = next(line for line in README.read_text(encoding="utf-8").splitlines() if line.startswith("langnav world build "))
    given = dict(re.findall(r"\[(--[a-z-]+) ([0-9.]+)\]", line))
    assert set(given) == {"--seed", "--scans", "--caption-error-rate"}, line
    parsed = build_parser().parse_args(["world", "build"])
    assert {flag: float(value) for flag, value in given.items()} == \
        {flag: float(getattr(parsed, flag[2:].replace("-", "_"))) for flag in given}
