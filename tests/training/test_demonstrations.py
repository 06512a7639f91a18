"""ρ demonstrations (LANGNAV_FORMAT §8), the JSONL record format and ``langnav demos``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from core.errors import ConfigError, DataError
from core.prompting.teacher_prompts import teacher_prompt
from core.prompting.template import PromptHistory, answer_text, build_panorama
from core.training.demonstrations import DemoRecord, demonstrations, read_demos, write_demos
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice


def test_rho_zero_records_are_the_teacher_prompts_and_answers(synthetic_world):
    dataset = synthetic_world.dataset()
    records = list(demonstrations(dataset, "val_seen", rho=0.0))
    assert {r.instr_id for r in records} == {f"{p}_{k}" for p in (1, 2) for k in range(3)}
    for record in records:
        assert (record.prompt, record.answer) == teacher_prompt(dataset, "val_seen", record.instr_id, record.step)
        assert record.scan == "synth01" and record.split == "val_seen"
    by_instr = {}
    for record in records:
        by_instr.setdefault(record.instr_id, []).append(record)
    for run in by_instr.values():
        assert [r.step for r in run] == list(range(1, len(run) + 1))
        assert run[-1].answer == "Stop" and all(r.answer != "Stop" for r in run[:-1])
        for before, after in zip(run, run[1:]):
            assert after.prompt.startswith(before.prompt + before.answer)


def test_random_actions_are_seeded_and_supervision_stays_the_teacher(synthetic_world):
    dataset = synthetic_world.dataset()
    explored = list(demonstrations(dataset, "val_seen", rho=1.0, seed=3, max_steps=6))
    assert explored == list(demonstrations(dataset, "val_seen", rho=1.0, seed=3, max_steps=6))
    assert explored != list(demonstrations(dataset, "val_seen", rho=1.0, seed=4, max_steps=6))
    # with rho = 1 the teacher's stop is never executed: every episode runs to the cap
    assert all(sum(r.instr_id == i for r in explored) == 6 for i in {r.instr_id for r in explored})
    # some executed action was not the teacher's: a prompt that is not on the teacher's path
    teacher = {(r.instr_id, r.step): r for r in demonstrations(dataset, "val_seen", rho=0.0)}
    assert any(teacher.get((r.instr_id, r.step)) is None or teacher[(r.instr_id, r.step)].prompt != r.prompt for r in explored)
    for record in explored:  # the answer selects one of the offered views (or stops)
        assert record.answer == "Stop" or f"\n{record.answer}\n" in record.prompt


def test_bad_rho_and_step_cap():
    with pytest.raises(ConfigError, match="rho=1.5"):
        list(demonstrations(None, "train", rho=1.5))
    with pytest.raises(ConfigError, match="max_steps=0"):
        list(demonstrations(None, "train", max_steps=0))


def test_jsonl_round_trip(tmp_path, synthetic_world):
    records = list(demonstrations(synthetic_world.dataset(), "val_seen", rho=0.2, seed=1))
    assert write_demos(tmp_path / "d.jsonl", records) == len(records)
    assert read_demos(tmp_path / "d.jsonl") == records
    first = json.loads((tmp_path / "d.jsonl").read_text().splitlines()[0])
    assert set(first) == {"instr_id", "step", "prompt", "answer", "scan", "split"}

    def failing():
        yield records[0]
        raise DataError("captions/x.json", "missing view")  # met half-way through the records

    with pytest.raises(DataError, match="missing view"):
        write_demos(tmp_path / "d.jsonl", failing())
    assert read_demos(tmp_path / "d.jsonl") == records and not (tmp_path / "d.jsonl.tmp").exists()


@pytest.mark.parametrize("line, key, problem", [
    ("{not json", "line 2", r"invalid JSON \(Expecting property name enclosed in double quotes column 2\)"),
    ("[1, 2]", "line 2", "expected an object"),
    ('{"instr_id": "1_0", "step": 1, "prompt": "p", "answer": "a", "scan": "s"}', "line 2.split", "missing key"),
    ('{"instr_id": "1_0", "step": "1", "prompt": "p", "answer": "a", "scan": "s", "split": "t"}', "line 2.step", "expected int"),
    ('{"instr_id": "1_0", "step": 0, "prompt": "p", "answer": "a", "scan": "s", "split": "t"}', "line 2.step", "steps are 1-based"),
    # half an escaped emoji: read as text, then the tokenizer failed with a TypeError traceback
    ('{"instr_id": "1_0", "step": 1, "prompt": "p \\ud83d", "answer": "a", "scan": "s", "split": "t"}', "line 2.prompt",
     r"\\ud83d is a lone UTF-16 surrogate"),
    ('{"instr_id": "1_0", "step": 1, "step": 2, "prompt": "p", "answer": "a", "scan": "s", "split": "t"}', "line 2",
     "the key 'step' appears twice"),
    # these trained without a word: a blank or two-line answer the model's reading can never give, every record of
    # an id without "_" one path to the validation split, a step with nothing the agent read
    ('{"instr_id": "1_0", "step": 1, "prompt": "p", "answer": " ", "scan": "s", "split": "t"}', "line 2.answer",
     r"an empty answer \(the teacher's answer is a view's caption or Stop\)"),
    ('{"instr_id": "1_0", "step": 1, "prompt": "p", "answer": "a hall\\nway", "scan": "s", "split": "t"}', "line 2.answer",
     "an answer is one line"),
    ('{"instr_id": "ep17", "step": 1, "prompt": "p", "answer": "a", "scan": "s", "split": "t"}', "line 2.instr_id",
     r"'ep17' is not of the form PATHID_K \(e.g. 6488_0\)"),
    ('{"instr_id": "1_0", "step": 1, "prompt": "", "answer": "a", "scan": "s", "split": "t"}', "line 2.prompt",
     "an empty prompt"),
])
def test_bad_records_name_file_line_and_key(tmp_path, line, key, problem):
    good = json.dumps(DemoRecord("1_0", 1, "p", "a", "s", "t").as_dict())
    path = tmp_path / "bad.jsonl"
    path.write_text(good + "\n" + line + "\n")
    with pytest.raises(DataError, match=f"bad.jsonl: {key}: {problem}"):
        read_demos(path)


def test_empty_and_missing_files(tmp_path):
    (tmp_path / "empty.jsonl").write_text("\n")
    with pytest.raises(DataError, match="no demonstration records"):
        read_demos(tmp_path / "empty.jsonl")
    with pytest.raises(DataError, match="not found"):
        read_demos(tmp_path / "none.jsonl")


def test_cli_demos_writes_the_same_records(tmp_path, synthetic_world, capsys):
    out = tmp_path / "demos.jsonl"
    code = main(["demos", "--data", str(synthetic_world.root), "--split", "val_seen", "--rho", "0.3", "--seed", "2",
                 "--out", str(out), "--json"])
    assert code == 0
    expected = list(demonstrations(synthetic_world.dataset(), "val_seen", rho=0.3, seed=2))
    assert read_demos(out) == expected
    assert json.loads(capsys.readouterr().out)["records"] == len(expected)
    assert main(["demos", "--data", str(synthetic_world.root), "--rho", "2", "--out", str(tmp_path / "other.jsonl")]) == 2
    assert "rho=2.0" in capsys.readouterr().err
    written = out.read_bytes()
    assert main(["demos", "--data", str(synthetic_world.root), "--split", "val_seen", "--out", str(out)]) == 2
    assert "it exists; pass --overwrite" in capsys.readouterr().err and out.read_bytes() == written
    assert main(["demos", "--data", str(synthetic_world.root), "--split", "val_seen", "--out", str(out), "--overwrite"]) == 0
    assert read_demos(out) == list(demonstrations(synthetic_world.dataset(), "val_seen"))


def test_cli_demos_says_when_limit_is_past_the_split(tmp_path, synthetic_world, capsys):
    """``demos --limit 50`` on a split of 3 instructions wrote the 3 without a word (eval and the
    studio said so); a limit the split reaches says nothing."""
    out, data = tmp_path / "demos.jsonl", str(synthetic_world.root)
    assert main(["demos", "--data", data, "--split", "train", "--limit", "50", "--out", str(out), "--json"]) == 0
    assert "demos: note: --limit 50 is past train's 3 instructions: all of them\n" in capsys.readouterr().err
    assert main(["demos", "--data", data, "--split", "train", "--limit", "3", "--out", str(out), "--overwrite", "--json"]) == 0
    assert "note:" not in capsys.readouterr().err


def test_cli_demos_takes_only_the_scans_named(tmp_path, r2r_dataset, capsys):
    """Asked by a researcher: training on 6 of R2R's 61 houses took --exclude-scans naming the
    other 55. ``--scans A,B`` takes only A and B's instructions — the records --exclude-scans of
    every other scan gives —, refuses a scan the dataset lacks naming the flag and what it has, and
    is refused together with --exclude-scans (it names every scan used: one or the other)."""
    from app.data import scan_list

    data, split = str(r2r_dataset.root), "train"
    scans = list(dict.fromkeys(e.scan for e, _ in r2r_dataset.instructions(split)[:40]))[:2]
    others = sorted(set(r2r_dataset.scans()) - set(scans))

    def demos(*flags: str) -> list:
        out = tmp_path / "demos.jsonl"
        assert main(["demos", "--data", data, "--split", split, "--limit", "3", "--out", str(out), "--overwrite",
                     *flags]) == 0, capsys.readouterr().err
        return read_demos(out)

    only = demos("--scans", ",".join(scans))
    assert only and {r.scan for r in only} <= set(scans) and len({r.instr_id for r in only}) == 3
    assert only == demos("--exclude-scans", ",".join(others))
    out = str(tmp_path / "refused.jsonl")
    assert main(["demos", "--data", data, "--scans", f"{scans[0]},elsewhere", "--out", out]) == 2
    assert (f"error: --scans='elsewhere': scans of {r2r_dataset.root}, which has no such scan "
            f"({scan_list(r2r_dataset.scans())})") in capsys.readouterr().err
    assert main(["demos", "--data", data, "--scans", scans[0], "--exclude-scans", others[0], "--out", out]) == 2
    assert (f"error: --exclude-scans='{others[0]}': no scans to leave out with --scans {scans[0]}: it names every scan "
            "used") in capsys.readouterr().err
    assert main(["demos", "--data", data, "--scans", " , ", "--out", out]) == 2
    assert "--scans=' , ': scan names separated by commas" in capsys.readouterr().err and not Path(out).exists()


def test_captions_no_reading_can_match_are_noted_with_file_and_key(tmp_path, synthetic_world, capsys):
    """A captioner writing capitals (or "stop") gives captions the greedy reading can never choose,
    and demonstrations teaching them: `demos` says so, naming the first (it was silent)."""
    path = synthetic_world.root / synthetic_world.captions_file
    captions = json.loads(path.read_text(encoding="utf-8"))
    captions["a"]["12"]["global_cap"] = "A Dining Table"
    captions["c"]["0"]["global_cap"] = "stop"
    path.write_text(json.dumps(captions), encoding="utf-8")
    assert main(["demos", "--data", str(synthetic_world.root), "--split", "val_seen", "--out", str(tmp_path / "d.jsonl")]) == 0
    err = capsys.readouterr().err
    assert (f"note: 2 caption(s) in 1 caption file(s) of these houses can never be chosen by the greedy reading, e.g. "
            f"{path}: a.12.global_cap: 'A Dining Table' has capital letters") in err


def _replay(dataset, episode, index, moves):
    """The simulator and prompt history after executing ``moves`` (candidate indices) from the start."""
    simulator = Simulator(dataset)
    state = simulator.reset(episode, index)
    history = PromptHistory(episode.instructions[index])
    for move in moves:
        panorama = build_panorama(state.view, simulator.candidates())
        history.commit(panorama, answer_text(panorama, move))
        state = simulator.step(move)
    return simulator, state, history


def _walk(dataset, episode, index, records):
    """Follow the moves a run of records executed (read from each next record's prompt) and
    yield, per record, (panorama, teacher choice, executed choice or None at the run's end)."""
    moves: list[int] = []
    for record, following in zip(records, records[1:] + [None]):
        simulator, state, history = _replay(dataset, episode, index, moves)
        candidates = simulator.candidates()
        panorama = build_panorama(state.view, candidates)
        teacher = teacher_choice(dataset.graph(episode.scan), state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
        assert record.prompt == history.prompt(panorama)  # the prompt of where the agent really is
        if following is None:
            yield panorama, teacher, None
            return
        executed = _executed(dataset, episode, index, moves, panorama, following.prompt)
        yield panorama, teacher, executed
        moves.append(executed)


def _executed(dataset, episode, index, moves, panorama, following_prompt):
    """The move after ``moves`` whose next prompt is ``following_prompt`` (its answer text is in
    that prompt; identical captions on different views are told apart by where they lead)."""
    for move, candidate in enumerate(panorama.candidates):
        if candidate.answer + "\n\n" not in following_prompt:
            continue
        simulator, state, history = _replay(dataset, episode, index, moves + [move])
        if history.prompt(build_panorama(state.view, simulator.candidates())) == following_prompt:
            return move
    raise AssertionError(f"no move leads to the next record's prompt after {moves}")


def test_each_answer_is_the_teachers_from_where_the_agent_is_and_random_moves_are_uniform(synthetic_world):
    """§8 as a sampling process: the answer is the teacher's at the agent's real viewpoint; a
    step explores with probability ρ, uniformly over all candidates (the last one included)."""
    dataset = synthetic_world.dataset()
    episodes = {episode.instr_id(index): (episode, index) for episode, index in dataset.instructions("val_seen")}
    rho, steps, expected, variance, off_teacher, last_picked = 0.5, 0, 0.0, 0.0, 0, 0
    for seed in range(25):
        runs: dict[str, list[DemoRecord]] = {}
        for record in demonstrations(dataset, "val_seen", rho=rho, seed=seed, max_steps=5):
            runs.setdefault(record.instr_id, []).append(record)
        for instr_id, run in runs.items():
            for record, (panorama, teacher, executed) in zip(run, _walk(dataset, *episodes[instr_id], run)):
                assert record.answer == answer_text(panorama, teacher)
                if executed is None or teacher is None:  # at the goal only an explored step has a next record
                    continue
                k = len(panorama.candidates)
                chance = rho * (1 - 1 / k)  # a random pick may be the teacher's
                steps, expected, variance = steps + 1, expected + chance, variance + chance * (1 - chance)
                off_teacher += executed != teacher
                last_picked += executed == k - 1 and teacher != k - 1
    assert steps > 300
    assert abs(off_teacher - expected) < 4 * variance ** 0.5, (off_teacher, expected, steps)
    assert last_picked > 0  # the last candidate is drawn too
