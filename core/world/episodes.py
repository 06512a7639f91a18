"""Episodes of an R2R split (LANGNAV_FORMAT §10) and their instruction ids."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import DataError, NoGoalError, UnknownIdError, shown_value

_EPISODE_KEYS = {"path_id": int, "scan": str, "path": list, "heading": (int, float), "instructions": list}
#: what each required key holds (LANGNAV_FORMAT §10), said when an entry spells the key otherwise (`_missing_key`)
_KEY_SHAPES = {"path_id": "an integer", "scan": "a scan id string", "path": "a list of viewpoint ids",
               "heading": "a number (radians)", "instructions": "a list of strings"}
#: C0 controls but a tab and the line breaks real R2R instructions hold (187 "\r\n" in train), DEL, C1
INSTRUCTION_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


@dataclass(frozen=True)
class Episode:
    """One R2R path with its instructions. ``path[0]`` is the start, ``path[-1]`` the goal; a
    path of the start alone has no goal (R2R's test split, LANGNAV_FORMAT §1: "test has no
    goals"): such an episode can be rolled out, but `goal` raises `NoGoalError`."""

    path_id: int
    scan: str
    path: tuple[str, ...]
    heading: float
    instructions: tuple[str, ...]
    distance: float | None = None

    @property
    def start(self) -> str:
        return self.path[0]

    @property
    def has_goal(self) -> bool:
        return len(self.path) > 1

    @property
    def goal(self) -> str:
        if not self.has_goal:
            raise NoGoalError(f"path_id {self.path_id} has no goal: its path holds only the start viewpoint, as in R2R's "
                              "test split (LANGNAV_FORMAT §1); metrics, the teacher and demonstrations need one")
        return self.path[-1]

    def instr_id(self, index: int) -> str:
        """The id ``"{path_id}_{index}"`` of one instruction."""
        if not 0 <= index < len(self.instructions):
            raise UnknownIdError(f"path {self.path_id} has no instruction {index} (it has {len(self.instructions)})")
        return f"{self.path_id}_{index}"

    def instr_ids(self) -> list[str]:
        return [f"{self.path_id}_{k}" for k in range(len(self.instructions))]


#: an instruction id: the (possibly negative) path id, "_", the instruction index; ASCII digits only
INSTR_ID = re.compile(r"(-?[0-9]+)_([0-9]+)")


def split_instr_id(instr_id: str) -> tuple[int, int] | None:
    """(path_id, instruction index) of ``"P_K"``, or None when it is not of that form."""
    match = INSTR_ID.fullmatch(str(instr_id))
    return (int(match[1]), int(match[2])) if match else None


def parse_instr_id(instr_id: str) -> tuple[int, int]:
    """Split ``"P_K"`` into (path_id, instruction index); raises `UnknownIdError` if malformed."""
    parts = split_instr_id(instr_id)
    if parts is None:
        raise UnknownIdError(f"instr_id {shown_value(instr_id)} is not of the form PATHID_K (e.g. 6488_0)")
    return parts


def parse_episodes(path: Path, data: Any) -> list[Episode]:
    """Validate the content of ``annotations/R2R_{split}.json``.

    Required keys are checked for presence and type, the heading for a finite angle in radians and
    the optional ``distance`` for a finite length of at least 0 m; extra keys (as in R4R/RxR
    variants) are ignored. Raises `DataError` naming the file, the entry and the problem.
    """
    if not isinstance(data, list):
        raise DataError(path, f"expected a list of episodes, got {type(data).__name__}")
    episodes, seen = [], {}
    for i, entry in enumerate(data):
        episode = _episode(path, i, entry)
        if episode.path_id in seen:
            raise DataError(path, f"duplicate path_id {episode.path_id} (also at [{seen[episode.path_id]}])", f"[{i}].path_id")
        seen[episode.path_id] = i
        episodes.append(episode)
    return episodes


def _episode(path: Path, index: int, entry: Any) -> Episode:
    """Entry ``index`` of an annotation file, checked (`DataError` naming the key)."""
    where = f"[{index}]"
    _check_episode_keys(path, where, entry)
    if not entry["path"] or not all(isinstance(v, str) for v in entry["path"]):
        raise DataError(path, "expected a non-empty list of viewpoint ids", f"{where}.path")
    _check_instructions(path, where, entry["instructions"])
    _check_heading(path, where, entry["heading"])
    distance = entry.get("distance")
    _check_distance(path, where, distance)
    return Episode(
        entry["path_id"], entry["scan"], tuple(entry["path"]), float(entry["heading"]),
        tuple(entry["instructions"]), None if distance is None else float(distance),
    )


def _check_episode_keys(path: Path, where: str, entry: Any) -> None:
    """The entry is an object holding every key of `_EPISODE_KEYS`, each of its type (no bool for a number)."""
    if not isinstance(entry, dict):
        raise DataError(path, f"expected an object, got {type(entry).__name__}", where)
    for key, kind in _EPISODE_KEYS.items():
        if key not in entry:
            raise DataError(path, _missing_key(entry, key), f"{where}.{key}")
        if not isinstance(entry[key], kind) or isinstance(entry[key], bool):
            raise DataError(path, f"wrong type {type(entry[key]).__name__}", f"{where}.{key}")


def _missing_key(entry: dict, key: str) -> str:
    """The problem of an entry without the required ``key``: "missing key", and when the entry
    holds a near miss of it (another dataset's spelling: RxR's ``instruction``, ``scanId``,
    ``Heading``; not another required key) which one and what R2R's layout wants there."""
    others = [k for k in entry if k not in _EPISODE_KEYS]
    # the same spelling first: RxR's 'instruction' before its 'instruction_id'
    alike = [k for k in others if _spelling(k) == _spelling(key)] + [k for k in others if _spelling(k) == _spelling(key) + "id"]
    if not alike:
        return "missing key"
    return (f"missing key (this entry has {shown_value(alike[0])}: R2R's layout wants '{key}', {_KEY_SHAPES[key]}; "
            "LANGNAV_FORMAT §10)")


def _spelling(key: str) -> str:
    """``key`` lower-cased without ``_``, ``-`` or spaces and a trailing "s": two keys that read so alike are near misses."""
    folded = re.sub(r"[_\- ]", "", str(key).lower())
    return folded[:-1] if folded.endswith("s") else folded


def _check_instructions(path: Path, where: str, instructions: list) -> None:
    """A non-empty list of strings, none of them blank or holding a control character other than
    a tab or a line break (`INSTRUCTION_CONTROL`)."""
    if not instructions or not all(isinstance(v, str) for v in instructions):
        raise DataError(path, "expected a non-empty list of strings", f"{where}.instructions")
    empty = next((k for k, v in enumerate(instructions) if not v.strip()), None)
    if empty is not None:
        raise DataError(path, "an empty instruction (the agent would navigate by nothing)", f"{where}.instructions[{empty}]")
    for k, text in enumerate(instructions):
        control = INSTRUCTION_CONTROL.search(text)
        if control:  # `langnav prompt` prints the instruction as it is: an ESC there drives the terminal
            raise DataError(path, f"holds the control character U+{ord(control.group()):04X} (no annotator writes one; "
                                  "printed, an ESC drives the terminal): remove it", f"{where}.instructions[{k}]")


def _check_heading(path: Path, where: str, heading: float) -> None:
    """A finite number of radians in [-2π, 2π] (a larger one was written in degrees)."""
    if not math.isfinite(heading):
        raise DataError(path, "expected a finite number (radians)", f"{where}.heading")
    if abs(heading) > 2 * math.pi + 1e-6:
        raise DataError(path, f"{heading} is outside [-2π, 2π]: headings are radians (was it written in degrees?)",
                        f"{where}.heading")


def _check_distance(path: Path, where: str, distance: Any) -> None:
    """None (the key is optional) or a finite number of metres, 0 or more."""
    if distance is not None and (not isinstance(distance, (int, float)) or isinstance(distance, bool)):
        raise DataError(path, f"wrong type {type(distance).__name__}", f"{where}.distance")
    if distance is not None and not (math.isfinite(distance) and distance >= 0):
        raise DataError(path, f"{distance} is not a length: expected a finite number of metres, 0 or more",
                        f"{where}.distance")
