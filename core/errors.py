"""The small exception hierarchy for failures a user can cause and fix.

Every error carries a message that names *where* (file, key) and *what* went wrong, so the CLI
and the studio can show it as one line. Anything that is not a `LangNavError` is a bug.
"""

from __future__ import annotations

from pathlib import Path


def first_few(names: list[str], shown: int = 4) -> str:
    """``"a, b, c, d, …"``: the first ``shown`` of ``names`` for a message, "…" when there are more."""
    return ", ".join(names[:shown]) + (", …" if len(names) > shown else "")


#: a value whose text is longer than this is cut in messages (`shown_value`): as long as the longest
#: name the edit log takes, so that names and most paths show whole
LONG_VALUE_CHARS = 200
#: how many characters of a cut value a message shows
SHOWN_CHARS = 60


def shown_value(value: object) -> str:
    """``repr(value)`` for a message, a long one cut: a string over `LONG_VALUE_CHARS` characters
    reads ``'its first 60 characters'… (201 characters)``, any other value whose repr is longer
    than that its repr's first `SHOWN_CHARS` characters, ``…`` and the repr's length, so that a
    pasted paragraph given as a name is not echoed whole."""
    if isinstance(value, str) and len(value) > LONG_VALUE_CHARS:
        return f"{value[:SHOWN_CHARS]!r}… ({len(value)} characters)"
    text = repr(value)
    return text if len(text) <= LONG_VALUE_CHARS else f"{text[:SHOWN_CHARS]}… ({len(text)} characters)"


class LangNavError(Exception):
    """Base of every user-facing error: bad files, unknown ids, bad settings, bad edits."""


class DataError(LangNavError):
    """A dataset file is missing or malformed.

    The message reads ``{file}: {key}: {problem}`` (key omitted when the whole file is at fault),
    e.g. ``connectivity/abc_connectivity.json: [3].pose: expected 16 numbers, got 12``.
    """

    def __init__(self, file: str | Path, problem: str, key: str | None = None):
        self.file = str(file)
        self.key = key
        self.problem = problem
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(f"{where}: {problem}")


class UnknownIdError(LangNavError):
    """An id (split, scan, instr_id, viewpoint, run…) that the data does not contain."""


class NoGoalError(LangNavError):
    """Something that needs an episode's goal (metrics, the teacher, demonstrations) met an
    episode without one: its path holds only the start, as in R2R's test split (LANGNAV_FORMAT §1)."""


class ConfigError(LangNavError):
    """An invalid setting: names the field, the value given (a long one cut, `shown_value`) and
    what would be valid."""

    def __init__(self, field: str, value: object, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}={shown_value(value)}: {expected}")


class LangNavNote(UserWarning):
    """Something a user should know that is no failure (a checkpoint's remote code not run, an
    adapter whose base cannot be checked offline), raised with `warnings.warn` so that the library
    never goes silent about it: the CLI shows it as one ``note: …`` line on stderr
    (`app.errors.run_reporting_errors`); elsewhere Python shows it as a warning. The message
    names the file and key it is about."""
