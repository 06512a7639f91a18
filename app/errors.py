"""The one place where user-caused failures become messages (CLI: one line on stderr)."""

from __future__ import annotations

import sys
from typing import Callable

from core.errors import LangNavError

EXIT_USER_ERROR = 2


def run_reporting_errors(command: Callable[[], int]) -> int:
    """Run a command; a `LangNavError` (or a missing file) prints ``error: …`` and exits 2."""
    try:
        return command()
    except LangNavError as exc:
        print(f"error: {exc}", file=sys.stderr)
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"error: {exc.filename}: {exc.strerror}", file=sys.stderr)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
    return EXIT_USER_ERROR
