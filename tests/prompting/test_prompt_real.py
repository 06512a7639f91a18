"""Prompts on the real R2R data: the LANGNAV_FORMAT §6 example byte for byte, golden prompts of a
handful of real steps, the ρ = 0 prefix property on every val_seen teacher path, and the
ambiguity flags.

Golden files hold no R2R text (Matterport terms): only each prompt's sha256, length and line
count, and the sha256 of the teacher's answer. To regenerate them after an intended change of
the prompt text, run::

    LANGNAV_REGEN_GOLDEN=1 .venv/bin/pytest tests/prompting/test_prompt_real.py -k golden

then review the diff of tests/golden/prompts.json and say in the commit why the prompts changed.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import pytest

from app.cli import main
from core.prompting import PromptHistory, PromptOptions, answer_text, build_panorama
from core.prompting.teacher_prompts import teacher_prompt
from core.world import Simulator
from core.world.teacher import teacher_choice

pytestmark = [pytest.mark.real_data, pytest.mark.slow]

FORMAT_DOC = Path(__file__).resolve().parents[2].parent / "shared" / "docs" / "LANGNAV_FORMAT.md"
GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "prompts.json"
REGEN = os.environ.get("LANGNAV_REGEN_GOLDEN") == "1"
GOLDEN_CASES = [  # (split, instr_id, step, object details)
    ("val_seen", "6488_0", 1, False),
    ("val_seen", "6488_0", 2, True),
    ("val_seen", "1140_0", 2, False),   # the step after a move up the stairs
    ("val_seen", "5969_2", 6, True),    # the teacher's stop step
    ("train", "6250_1", 3, False),
    ("train", "4121_0", 1, True),
]


def section_six_example() -> tuple[str, str, dict[str, str]]:
    """(expected prompt, expected answer, the example's coordinates) parsed from §6."""
    if not FORMAT_DOC.is_file():
        pytest.skip(f"format contract not found at {FORMAT_DOC}")
    text = FORMAT_DOC.read_text(encoding="utf-8")
    section = text.split("\n## 6.", 1)[1].split("\n## 7.", 1)[0]
    blocks = re.findall(r"```\n(.*?)```", section, re.S)
    where = re.search(r"val_seen path (\d+) \(scan (\w+)\), instruction (\d+), step (\d+)", section)
    answer = re.search(r"expected answer is\s*`([^`]+)`", section)
    assert len(blocks) == 2 and where and answer, "§6 of LANGNAV_FORMAT.md changed shape"
    path_id, scan, instruction, step = where.groups()
    return blocks[1], answer.group(1), {"instr_id": f"{path_id}_{instruction}", "scan": scan, "step": step}


def test_cli_prompt_reproduces_section_six_byte_for_byte(r2r_dir, capsys):
    expected, answer, where = section_six_example()
    argv = ["prompt", "--data", str(r2r_dir), "--split", "val_seen", "--instr-id", where["instr_id"], "--step", where["step"]]
    assert main(argv) == 0
    assert capsys.readouterr().out == expected
    assert main([*argv, "--answer"]) == 0
    assert capsys.readouterr().out == expected + answer + "\n"
    assert main([*argv, "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert (payload["prompt"], payload["answer"], payload["step"]) == (expected, answer, int(where["step"]))


def fingerprint(prompt: str, answer: str) -> dict[str, object]:
    return {"sha256": hashlib.sha256(prompt.encode()).hexdigest(), "length": len(prompt),
            "lines": len(prompt.splitlines()), "answer_sha256": hashlib.sha256(answer.encode()).hexdigest()}


def test_golden_prompts(r2r_dataset):
    """Fingerprints of real prompts; see the module docstring to regenerate."""
    actual = {}
    for split, instr_id, step, objects in GOLDEN_CASES:
        prompt, answer = teacher_prompt(r2r_dataset, split, instr_id, step, PromptOptions(object_details=objects))
        assert ("\nDetails:\n" in prompt) == objects
        actual[f"{split}/{instr_id}/step{step}/objects={'on' if objects else 'off'}"] = fingerprint(prompt, answer)
    if REGEN:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    assert GOLDEN.is_file(), f"{GOLDEN} missing: regenerate with LANGNAV_REGEN_GOLDEN=1"
    assert actual == json.loads(GOLDEN.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def teacher_walks(r2r_dataset):
    """Every val_seen instruction followed by the teacher: per step (prompt, answer, panorama)."""
    simulator = Simulator(r2r_dataset)
    walks = {}
    for episode, index in r2r_dataset.instructions("val_seen"):
        state = simulator.reset(episode, index)
        graph = r2r_dataset.graph(episode.scan)
        history, steps = PromptHistory(episode.instructions[index]), []
        while True:
            candidates = simulator.candidates()
            panorama = build_panorama(state.view, candidates)
            choice = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
            answer = answer_text(panorama, choice)
            steps.append((history.prompt(panorama), answer, panorama))
            if choice is None:
                break
            history.commit(panorama, answer)
            state = simulator.step(choice)
        walks[episode.instr_id(index)] = steps
    return walks


def test_rho_zero_prompt_plus_answer_is_a_prefix_of_the_next_prompt(teacher_walks):
    assert len(teacher_walks) == 1021
    pairs = 0
    for instr_id, steps in teacher_walks.items():
        assert steps[-1][1] == "Stop" and all(answer != "Stop" for _, answer, _ in steps[:-1]), instr_id
        for (prompt, answer, _), (following, _, _) in zip(steps, steps[1:]):
            assert following.startswith(prompt + answer + "\n\n"), instr_id
            pairs += 1
    assert pairs == sum(len(s) - 1 for s in teacher_walks.values()) > 4000


def test_walk_agrees_with_teacher_prompt(r2r_dataset, teacher_walks):
    for instr_id in ("6488_0", "1140_0", "5969_2"):
        for step, (prompt, answer, _) in enumerate(teacher_walks[instr_id], start=1):
            assert teacher_prompt(r2r_dataset, "val_seen", instr_id, step) == (prompt, answer)


def test_ambiguity_flags_on_real_panoramas(teacher_walks):
    """Shared views and identical captions occur (§3: about 30% / 15% of viewpoints) and the
    flags mean exactly what they say."""
    shared = identical = total = 0
    for steps in teacher_walks.values():
        for _, _, panorama in steps:
            items = panorama.candidates
            for item in items:
                same_view = [o for o in items if o.candidate.view == item.candidate.view]
                assert item.shares_view == (len(same_view) > 1)
                assert all(o.description == item.description for o in same_view)
                assert item.identical_caption == any(
                    o.answer == item.answer and o.candidate.view != item.candidate.view for o in items)
            total += 1
            shared += any(i.shares_view for i in items)
            identical += any(i.identical_caption for i in items)
    assert 0.15 < shared / total < 0.5 and 0.05 < identical / total < 0.3
