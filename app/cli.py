"""The ``langnav`` command: one entry point, one subcommand per module in `app.commands`.

Each command module exposes ``register(subparsers)``, which adds its parser and sets
``func(args) -> int``. Every command accepts ``--json``.
"""

from __future__ import annotations

import argparse
import importlib
import keyword
import os
import sys

from app.errors import options_as_typed, run_reporting_errors

COMMANDS = ("score", "eval", "prompt", "demos", "train", "world", "export", "import", "review", "studio", "blame", "sweep", "compare",
            "loop")


def command_module(name: str) -> str:
    """Module of a command in `app.commands`: '-' becomes '_', a Python keyword gets a trailing
    '_' (``import`` lives in ``import_.py``)."""
    module = name.replace("-", "_")
    return module + "_" if keyword.iskeyword(module) else module


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="langnav", description="LangNav Studio: replay, explain and fix language-based navigation agents.",
                                     epilog=settings_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"app.commands.{command_module(name)}").register(subparsers)
    return parser


def _command_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub)parser of the command ``args`` was parsed for: ``world build``'s for ``langnav world build``."""
    while parser._subparsers is not None:
        action = next(a for a in parser._subparsers._group_actions if isinstance(a, argparse._SubParsersAction))
        chosen = action.choices.get(getattr(args, action.dest, None))
        if chosen is None:
            break
        parser = chosen
    return parser


def option_flags(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Destination → option as typed (``set_name`` → ``--set``, its longest spelling) of every
    option of ``parser`` but ``--help``."""
    return {action.dest: max(action.option_strings, key=len) for action in parser._actions
            if action.option_strings and action.dest != "help"}


def _run_command(args: argparse.Namespace, flags: dict[str, str]) -> int:
    with options_as_typed(flags):  # `eval --policy bogus` says --policy='bogus', not the library's policy='bogus'
        return args.func(args)


def settings_epilog() -> str:
    """The environment settings (`app.settings.SETTINGS`) as the top-level help lists them."""
    from app.settings import SETTINGS

    lines = [f"  {s.env:<14} {s.help}" + (f" (default: {s.default})" if s.default else "") for s in SETTINGS]
    return "environment:\n" + "\n".join(lines)


def _offline_environment() -> None:
    for key, value in (("HF_HUB_OFFLINE", "1"), ("HF_HUB_DISABLE_TELEMETRY", "1"),
                       ("GRADIO_ANALYTICS_ENABLED", "False"), ("TRANSFORMERS_OFFLINE", "1")):
        os.environ.setdefault(key, value)


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the command; user errors exit 2 with one ``error:`` line."""
    _offline_environment()
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    command = _command_parser(parser, args)
    if extra:  # the subcommand's usage, not the top level's "langnav [-h] COMMAND ..."
        command.error(f"unrecognized arguments: {' '.join(extra)}")
    flags = option_flags(command)
    return run_reporting_errors(lambda: _run_command(args, flags), as_json=bool(getattr(args, "json", False)))


if __name__ == "__main__":
    sys.exit(main())
