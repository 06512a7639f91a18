"""Demonstrations with randomness ρ (LANGNAV_FORMAT §8) and their JSONL record format.

A record is one step: ``{"instr_id": "P_K", "step": int (1-based), "prompt": str, "answer": str,
"scan": str, "split": str}`` — the exact prompt the agent read and the teacher's answer from
where the agent actually was. At each step the executed action is the teacher's with
probability 1−ρ and a uniformly random candidate otherwise; an episode ends when the teacher's
stop is executed or at the step cap. Randomness is seeded per (seed, instr_id), so records do not
depend on episode order. Torch-free.
"""

from __future__ import annotations

import json
import random
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from core.errors import ConfigError, DataError, shown_value
from core.textfiles import json_text, parse_json, text_lines
from core.eval.rollout import MAX_STEPS
from core.prompting.template import PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.captions import CaptionSource
from core.world.dataset import Dataset
from core.world.episodes import Episode, split_instr_id
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice

RECORD_KEYS = {"instr_id": str, "step": int, "prompt": str, "answer": str, "scan": str, "split": str}


@dataclass(frozen=True)
class DemoRecord:
    """One supervised step: the prompt at ``step`` and the teacher's answer text."""

    instr_id: str
    step: int
    prompt: str
    answer: str
    scan: str
    split: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_rho(rho: float) -> float:
    if not 0.0 <= rho <= 1.0:
        raise ConfigError("rho", rho, "a probability in [0, 1]")
    return float(rho)


def check_max_steps(max_steps: int) -> int:
    """``max_steps`` when it allows at least one decision per episode, else a `ConfigError`."""
    if max_steps < 1:
        raise ConfigError("max_steps", max_steps, "at least 1")
    return max_steps


def demonstrations(
    dataset: Dataset, split: str, rho: float = 0.0, seed: int = 0, max_steps: int = MAX_STEPS,
    options: PromptOptions = PromptOptions(), instructions: Iterable[tuple[Episode, int]] | None = None,
    captions: CaptionSource | None = None,
) -> Iterator[DemoRecord]:
    """Yield the records of every instruction of ``split`` (or of ``instructions``), in order,
    with the captions of ``captions`` (default: the dataset's own)."""
    check_rho(rho)
    check_max_steps(max_steps)
    simulator = Simulator(dataset, captions)
    for episode, index in dataset.instructions(split) if instructions is None else instructions:
        yield from _episode_records(simulator, episode, index, split, rho, seed, max_steps, options)


def _episode_records(simulator: Simulator, episode: Episode, index: int, split: str, rho: float,
                     seed: int, max_steps: int, options: PromptOptions) -> Iterator[DemoRecord]:
    instr_id = episode.instr_id(index)
    rng = random.Random(f"{seed}:{instr_id}")
    state = simulator.reset(episode, index)
    graph = simulator.dataset.graph(episode.scan)
    history = PromptHistory(episode.instructions[index])
    for step in range(1, max_steps + 1):
        candidates = simulator.candidates()
        panorama = build_panorama(state.view, candidates, options)
        teacher = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
        yield DemoRecord(instr_id, step, history.prompt(panorama), answer_text(panorama, teacher), episode.scan, split)
        explore = rng.random() < rho and candidates
        executed = rng.randrange(len(candidates)) if explore else teacher
        if executed is None:
            break
        history.commit(panorama, answer_text(panorama, executed))
        state = simulator.step(executed)
    simulator.stop()


def write_demos(path: str | Path, records: Iterable[DemoRecord]) -> int:
    """Write records as JSONL (one object per line, atomically: a failure while the records are
    made leaves ``path`` as it was and no temporary file behind); returns how many."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    count = 0
    try:
        with temporary.open("w", encoding="utf-8") as handle:
            for record in records:
                handle.write(json_text(record.as_dict(), path, ensure_ascii=False) + "\n")
                count += 1
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    temporary.replace(path)
    return count


def read_demos(path: str | Path) -> list[DemoRecord]:
    """Read and validate a JSONL demonstrations file (ours, or storage's export ``train.jsonl``).

    Raises `DataError` naming the file, the line and the key for: invalid JSON, a non-object,
    a missing key, a wrong type, a step below 1, an instr_id not ``PATHID_K``, a blank prompt, a
    blank answer or one of several lines. Extra keys are ignored.
    """
    path = Path(path)
    records = [_record(path, number, line)
               for number, line in text_lines(path, missing="demonstrations file not found") if line.strip()]
    if not records:
        raise DataError(path, "no demonstration records")
    return records


def _record(path: Path, number: int, line: str) -> DemoRecord:
    where = f"line {number}"
    try:
        raw = parse_json(path, line, where)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"invalid JSON ({exc.msg} column {exc.colno})", where) from None
    if not isinstance(raw, dict):
        raise DataError(path, f"expected an object, got {type(raw).__name__}", where)
    for key, kind in RECORD_KEYS.items():
        if key not in raw:
            raise DataError(path, "missing key", f"{where}.{key}")
        if not isinstance(raw[key], kind) or isinstance(raw[key], bool):
            raise DataError(path, f"expected {kind.__name__}, got {type(raw[key]).__name__}", f"{where}.{key}")
    if raw["step"] < 1:
        raise DataError(path, f"steps are 1-based, got {raw['step']}", f"{where}.step")
    _check_texts(path, where, raw)
    return DemoRecord(**{key: raw[key] for key in RECORD_KEYS})


def _check_texts(path: Path, where: str, raw: dict[str, Any]) -> None:
    """The instr_id is ``PATHID_K`` (training holds out whole paths by the PATHID part), the prompt
    is not blank, and the answer is one non-blank line (a view's caption or ``Stop``: the model's
    answer is read up to its first line break), else a `DataError` naming the line and key."""
    if split_instr_id(raw["instr_id"]) is None:
        raise DataError(path, f"{shown_value(raw['instr_id'])} is not of the form PATHID_K (e.g. 6488_0): training holds "
                              "out whole paths for validation by the part before the last '_'", f"{where}.instr_id")
    if not raw["prompt"].strip():
        raise DataError(path, "an empty prompt (a demonstration is the prompt the agent read and its answer)",
                        f"{where}.prompt")
    if not raw["answer"].strip():
        raise DataError(path, "an empty answer (the teacher's answer is a view's caption or Stop)", f"{where}.answer")
    if "\n" in raw["answer"] or "\r" in raw["answer"]:
        raise DataError(path, "an answer is one line (a view's caption or Stop: the model's answer is read up to its "
                              "first line break, so the rest could never be chosen)", f"{where}.answer")
