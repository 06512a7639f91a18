"""Reading the project's text inputs (JSON files, JSON-lines files, rule files) with errors that
name the file: a missing file, bytes that are not UTF-8 text, and (for JSON) invalid JSON each
become a `DataError` instead of a raw ``OSError`` / ``UnicodeDecodeError`` / ``JSONDecodeError``.

A UTF-8 byte-order mark (as Windows editors write) is accepted and dropped.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Callable, Iterator

from core.errors import DataError

ENCODING = "utf-8-sig"  # UTF-8, a leading byte-order mark dropped


def not_utf8(path: str | Path, exc: UnicodeDecodeError, after_line: int | None = None) -> DataError:
    """The `DataError` for a file whose bytes are not UTF-8 text (``after_line``: the last line
    read whole before them; text is decoded in blocks, so the bad byte may lie a few lines on)."""
    where = f" after line {after_line}" if after_line else ""
    return DataError(path, f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x}{where}: {exc.reason}); "
                           "save the file as UTF-8")


class _DuplicateKey(Exception):
    """A key met twice in one JSON object (raised by `_unique_keys`, turned into a `DataError`)."""


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.load``'s object hook: the object as a dict, or `_DuplicateKey` for a key met twice
    (plain ``json`` keeps the last value and drops the others unseen)."""
    result = dict(pairs)
    if len(result) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise _DuplicateKey(key)
            seen.add(key)
    return result


_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")  # JSON's escape of a UTF-16 surrogate, \ud83d


_NUL_ESCAPE = re.compile(r"\\u0000")  # JSON's escape of U+0000 (a raw one is invalid JSON)


def _float(digits: str, overflowed: list[str]) -> float:
    """``float(digits)``, noting in ``overflowed`` a number too large for one (read as an infinity)."""
    value = float(digits)
    if value in (math.inf, -math.inf):
        overflowed.append(digits)
    return value


def _overflowed(value: Any) -> bool | None:
    """True for a float ``json`` read as an infinity from a number too large for one (``1e400``)."""
    return True if type(value) is float and not math.isfinite(value) else None


def _nul(value: Any) -> bool | None:
    return True if isinstance(value, str) and "\0" in value else None


class _Constant(str):
    """What ``json`` reads for ``NaN``, ``Infinity`` or ``-Infinity`` (`parse_json` refuses it)."""


def _lone_surrogate(value: Any) -> str | None:
    """The lone UTF-16 surrogate of a string, or None. JSON decodes an escaped pair into one
    character, so a surrogate left is half of one: no UTF-8 text can hold it, and printing,
    writing or tokenizing it fails."""
    return next((c for c in value if "\ud800" <= c <= "\udfff"), None) if isinstance(value, str) else None


def _first(data: Any, found: Callable[[Any], Any], where: str = "") -> tuple[str, Any] | None:
    """(key path, what ``found`` said) of the first key or value of ``data`` for which ``found``
    says something other than None, depth first, or None."""
    hit = found(data)
    if hit is not None:
        return where, hit
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        inner = f"{where}[{key}]" if isinstance(key, int) else f"{where}.{key}" if where else key
        hit = found(key)
        result = (inner, hit) if hit is not None else _first(value, found, inner)
        if result:
            return result
    return None


def _key(where: str | None, inner: str) -> str | None:
    return ".".join(part for part in (where, inner) if part).replace(".[", "[") or None


def parse_json(path: str | Path, text: str, where: str | None = None) -> Any:
    """``text`` parsed as JSON, with what plain ``json`` lets through made a `DataError` naming
    ``path`` and ``where`` (e.g. ``line 7`` of a JSON-lines file) with the key: a key written twice
    in one object (``json`` keeps the last, dropping the other unseen), a string escaping half a
    UTF-16 surrogate pair (``\\ud83d`` alone: text cut inside an emoji, which no UTF-8 output can
    hold), a string holding U+0000 (which PostgreSQL cannot store), and the constants ``NaN``,
    ``Infinity`` and ``-Infinity`` (not JSON, RFC 8259 §6: no count, length, angle or score of a
    file is one, and other tools refuse the file), and a number too large for a float (``1e400``,
    which ``json`` reads as an infinity without a word). So are an integer of more than 4300 digits and
    nesting too deep for Python's parser (a ``ValueError`` and a ``RecursionError`` from ``json``).
    Invalid JSON raises ``json.JSONDecodeError``, for the caller to word."""
    constants: list[str] = []
    overflowed: list[str] = []
    try:
        data = json.loads(text, object_pairs_hook=_unique_keys, parse_float=lambda digits: _float(digits, overflowed),
                          parse_constant=lambda name: constants.append(name) or _Constant(name))
    except _DuplicateKey as exc:
        raise DataError(path, f"the key {exc.args[0]!r} appears twice in one object (JSON keeps only the last, "
                              "dropping the other unseen): merge or rename them", where) from None
    except RecursionError:
        raise DataError(path, "arrays or objects nested too deeply to read (thousands of levels; no file of a dataset "
                              "nests more than a few)", where) from None
    except ValueError as exc:
        if isinstance(exc, json.JSONDecodeError):
            raise
        reason = str(exc).split(";")[0]  # Python's: "Exceeds the limit (4300 digits) for integer string conversion: ..."
        raise DataError(path, f"a number too long to read ({reason}): no id, count or length needs one", where) from None
    if constants:  # the walk only when one was read
        inner, name = _first(data, lambda v: v if type(v) is _Constant else None) or ("", constants[0])
        raise DataError(path, f"{name} is not a JSON number (JSON has no NaN or infinity): write a finite number, "
                              "or leave the key out where it is optional", _key(where, inner))
    if overflowed:  # the walk only when one was read
        huge = _first(data, _overflowed) or ("", True)
        raise DataError(path, "a number too large for a float (past 1.8e308, which json reads as infinity): write a finite "
                              "number", _key(where, huge[0]))
    lone = _first(data, _lone_surrogate) if _SURROGATE_ESCAPE.search(text) else None  # the walk only when an escape is there
    if lone:
        raise DataError(path, f"{ascii(lone[1])[1:-1]} is a lone UTF-16 surrogate (half of an escaped pair: the text "
                              "was cut inside a character such as an emoji); fix or remove it", _key(where, lone[0]))
    nul = _first(data, _nul) if _NUL_ESCAPE.search(text) else None
    if nul:
        raise DataError(path, "holds a NUL character (\\u0000, often a C string's end written out): no caption, "
                              "instruction or id needs one, and PostgreSQL cannot store it; remove it", _key(where, nul[0]))
    return data


def _non_finite(value: Any) -> str | None:
    """``NaN``, ``Infinity`` or ``-Infinity`` for a float that is one (what ``json`` would write), else None."""
    if type(value) is not float or math.isfinite(value):
        return None
    return "NaN" if value != value else "Infinity" if value > 0 else "-Infinity"


def json_text(value: Any, target: str | Path, **options: Any) -> str:
    """``json.dumps(value, **options)`` with ``allow_nan=False``: every reader of this project
    refuses NaN and infinities (`parse_json`), so a writer handed one raises a `DataError`
    naming ``target`` (the file, or e.g. ``--json output``) and the key of the first, instead of
    writing what cannot be read back. No writer of the project should meet one: it is a bug."""
    try:
        return json.dumps(value, allow_nan=False, **options)
    except ValueError:
        found = _first(value, _non_finite)
        if found is None:
            raise
        inner, name = found
        raise DataError(target, f"{name} is not a JSON number: not written (no reader accepts it; a bug, "
                                "please report it)", inner or None) from None


def read_json(path: Path) -> Any:
    """Parse a JSON file (`parse_json`), turning a missing file, a directory, non-UTF-8 bytes, bad
    JSON and what `parse_json` refuses (e.g. a viewpoint of two concatenated caption files) into a
    `DataError`."""
    try:
        with open(path, encoding=ENCODING) as handle:
            text = handle.read()
        return parse_json(path, text)
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except IsADirectoryError:
        raise DataError(path, "is a directory, not a file") from None
    except UnicodeDecodeError as exc:
        raise not_utf8(path, exc) from None
    except json.JSONDecodeError as exc:
        raise DataError(path, f"invalid JSON ({exc.msg}: line {exc.lineno} column {exc.colno})") from None


def text_lines(path: Path, missing: str = "file not found") -> Iterator[tuple[int, str]]:
    """(line number from 1, line) of a UTF-8 text file, lazily; a missing file is a `DataError`
    saying ``missing``, bytes that are not UTF-8 one naming the line where they were met."""
    number = 0
    try:
        with open(path, encoding=ENCODING) as handle:
            for number, line in enumerate(handle, start=1):
                yield number, line
    except FileNotFoundError:
        raise DataError(path, missing) from None
    except IsADirectoryError:
        raise DataError(path, "is a directory, not a file") from None
    except UnicodeDecodeError as exc:
        raise not_utf8(path, exc, number) from None


#: invisible characters that reorder the text around them (embeddings, overrides, isolates): in a
#: caption or an instruction they can make the text after it read backwards (CVE-2021-42574)
BIDI_CONTROLS = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")
_REVEALED = re.compile(r"⟨U\+([0-9A-F]{4})⟩")


def bidi_controls_in(text: str) -> list[str]:
    """The bidirectional control characters of ``text``, as ``U+202E`` names, in order of first use."""
    return list(dict.fromkeys(f"U+{ord(c):04X}" for c in text if c in BIDI_CONTROLS))


def revealed_controls_in(text: str) -> list[str]:
    """The ``⟨U+202E⟩`` marks of bidirectional controls in ``text`` (what `reveal_controls`
    writes: a caption copied from the studio's screen holds them, not the controls), in order."""
    return list(dict.fromkeys(m.group(0) for m in _REVEALED.finditer(text) if chr(int(m.group(1), 16)) in BIDI_CONTROLS))


#: finds a bidirectional control (`reveal_controls` leaves text without one as it is: most text)
_A_CONTROL = re.compile("[" + "".join(sorted(BIDI_CONTROLS)) + "]")
_MARKS = {ord(c): f"⟨U+{ord(c):04X}⟩" for c in BIDI_CONTROLS}  # each control → its mark, for str.translate


def reveal_controls(text: str) -> str:
    """``text`` with each bidirectional control shown as ``⟨U+202E⟩`` instead of acting on the
    text around it (right-to-left letters themselves are kept). Text holding no control is
    returned as it is, after one regex search (the Browse table reveals ~7,000 cells a call)."""
    return text.translate(_MARKS) if _A_CONTROL.search(text) else text
