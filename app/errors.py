"""The one place where user-caused failures become messages (CLI: one line on stderr)."""

from __future__ import annotations

import json
import sys
import warnings
from contextlib import contextmanager
from typing import Callable, Iterator, Mapping

from core.errors import ConfigError, LangNavError, LangNavNote

EXIT_USER_ERROR = 2


def run_reporting_errors(command: Callable[[], int], as_json: bool = False) -> int:
    """Run a command; a `LangNavError` (or an operating-system error: a missing file, a full disk) prints ``error: …`` on stderr and
    exits 2. With ``as_json`` (the command's ``--json``) stdout also gets ``{"error": …}``, so a
    script reading stdout sees one JSON object either way. A `LangNavNote` the command raises is
    one ``note: …`` line on stderr (`notes_on_stderr`)."""
    try:
        with notes_on_stderr():
            return command()
    except BrokenPipeError:  # the reader went away (``langnav review … | head``): nothing to say to it
        _silence_stdout()
        return 0
    except LangNavError as exc:
        message = str(exc)
    except OSError as exc:  # a missing file, a full disk, a vanished mount: the system's words, the file when known
        message = os_error_text(exc)
    except KeyboardInterrupt:
        message = "interrupted"
    print(f"error: {message}", file=sys.stderr)
    if as_json:
        print(json.dumps({"error": message, "exit": EXIT_USER_ERROR}, ensure_ascii=False))
    return EXIT_USER_ERROR


@contextmanager
def notes_on_stderr() -> Iterator[None]:
    """Within, a `LangNavNote` (`warnings.warn`) prints as ``note: …`` on stderr, each distinct one
    once; other warnings show as Python shows them. The warning filters and display are restored
    afterwards."""
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001 (warnings' signature)
            if issubclass(category, LangNavNote):
                print(f"note: {message}", file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.simplefilter("default", LangNavNote)
        warnings.showwarning = show
        yield


def os_error_text(exc: OSError) -> str:
    """``file: reason`` for an operating-system error; its own text when a library raised it with
    a message only (``FileNotFoundError("…")`` has no file name and no reason)."""
    if exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return exc.strerror or str(exc) or type(exc).__name__


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that Python's flush at exit does not fail on the closed pipe
    again (the recipe of Python's `signal` documentation)."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


@contextmanager
def settings_as_flags() -> Iterator[None]:
    """Within, a `ConfigError` naming a settings field (``max_minutes``, as the library's
    `TrainConfig` does) names the command-line option instead (``--max-minutes``). One naming
    an option already is kept."""
    try:
        yield
    except ConfigError as exc:
        if exc.field.startswith("-"):
            raise
        raise ConfigError("--" + exc.field.replace("_", "-"), exc.value, exc.expected) from None


@contextmanager
def options_as_typed(flags: Mapping[str, str]) -> Iterator[None]:
    """Within, a `ConfigError` naming a command's option by its destination (``policy``, as
    `core.policy.factory` does; ``set_name``) names it as typed instead (``--policy``, ``--set``):
    ``flags`` maps each destination to its option (`app.cli.option_flags`). A field that is no
    destination of the command (``--limit`` already, ``database URL``) is kept."""
    try:
        yield
    except ConfigError as exc:
        if exc.field not in flags:
            raise
        raise ConfigError(flags[exc.field], exc.value, exc.expected) from None


def check_name_option(flag: str, value: str) -> str:
    """``value`` when the edit log takes it as a name (`storage.edits.check_name`: not blank, at most
    ``MAX_NAME_CHARS`` characters); else a `ConfigError` naming ``flag`` (the log's own error named
    its column, ``set name:``, after the command's work)."""
    from storage.edits import MAX_NAME_CHARS, EditError, check_name

    try:
        return check_name(value, flag)
    except EditError:
        raise ConfigError(flag, value, f"a non-empty name of at most {MAX_NAME_CHARS} characters (the edit log's)") from None
