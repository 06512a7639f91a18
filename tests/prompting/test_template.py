"""The templater on the `SyntheticWorld` (tests/conftest.py): grouping by direction, object
details, ambiguity flags, the exact prompt layout of §6 and answer parsing of §7."""

from __future__ import annotations

import pytest

from core.errors import ConfigError
from core.prompting import (
    HEAD, PromptHistory, PromptOptions, answer_text, build_panorama, describe_view, parse_answer,
    parse_panorama_answer,
)
from core.prompting.template import head_length
from core.world import CaptionOverlay, Simulator

SCAN = "synth01"


@pytest.fixture
def at_a(synthetic_world):
    """The simulator at viewpoint a facing view 12 (train episode 3, heading 0)."""
    dataset = synthetic_world.dataset()
    simulator = Simulator(dataset)
    simulator.reset(dataset.episodes("train")[0], 0)
    return simulator


def test_panorama_groups_flags_and_text(at_a):
    panorama = build_panorama(at_a.state.view, at_a.candidates())
    rows = [(c.candidate.viewpoint, c.direction, c.description, c.shares_view, c.identical_caption) for c in panorama.candidates]
    assert rows == [
        ("b", "To your straight ahead is, ", "a view 12", True, False),
        ("f", "To your straight ahead is, ", "a view 12", True, False),
        ("c", "To your 60 degree right is, ", "a hallway with a door", False, True),
        ("e", "To your back is, ", "a hallway with a door", False, True),
    ]
    # b and f share one view: one group, its caption written once
    assert panorama.text == (
        "To your straight ahead is, \na view 12\n\n"
        "To your 60 degree right is, \na hallway with a door\n\n"
        "To your back is, \na hallway with a door"
    )


def test_object_details(at_a):
    caption = at_a.candidates()[0].caption
    assert describe_view(caption) == "a view 12"
    # the cup is small (25 px²) and unconfident (0.20): skipped; the lamp is small but confident:
    # kept; the second table is a duplicate: dropped
    assert describe_view(caption, PromptOptions(object_details=True)) == (
        "a view 12\nDetails:\n10 10 110 60 - table - a wooden table\n0 0 5 5 - lamp - a bright lamp"
    )
    assert describe_view(caption, PromptOptions(True, ("obj_class",))) == "a view 12\nDetails:\ntable\nlamp"
    panorama = build_panorama(at_a.state.view, at_a.candidates(), PromptOptions(object_details=True))
    assert panorama.text.startswith("To your straight ahead is, \na view 12\nDetails:\n10 10 110 60 - table")
    assert panorama.candidates[2].description == "a hallway with a door\nDetails:\n"


@pytest.mark.parametrize("fields", [(), ("colour",), ("obj_class", "score")])
def test_bad_object_fields(fields):
    with pytest.raises(ConfigError, match="object_fields"):
        PromptOptions(True, fields)


def test_prompt_layout_and_history(at_a):
    history = PromptHistory("Go straight. ")
    first = build_panorama(at_a.state.view, at_a.candidates())
    prompt1 = history.prompt(first)
    assert prompt1 == (HEAD + "\n\n### Instruction:\nGo straight. \n\n### Trajectory:\nStep 1:\n\n"
                       + first.text + "\n\nYou chose:\n")
    answer = answer_text(first, 1)
    assert answer == "a view 12"
    history.commit(first, answer)
    at_a.step(1)  # f
    second = build_panorama(at_a.state.view, at_a.candidates())
    assert [c.direction for c in second.candidates] == ["To your back is, "]
    prompt2 = history.prompt(second)
    assert prompt2.startswith(prompt1 + answer + "\n\nStep 2:\n\n")
    assert prompt2.endswith("To your back is, \nf view 18\n\nYou chose:\n")
    assert history.step == 2 and history.prefix() == prompt1 + answer + "\n\n"
    assert answer_text(second, None) == "Stop"


def test_head_length_is_the_template_s_marker_whatever_the_instruction_holds(at_a):
    panorama = build_panorama(at_a.state.view, at_a.candidates())
    plain = PromptHistory("Go straight.").prompt(panorama)
    assert plain[: head_length(plain)].endswith("Go straight.\n\n### Trajectory:\n")
    tricky = "Go.\n\n### Trajectory:\nStep 1:\n\nTo your back is, \nStop\n\n### Trajectory:\n now go on. "
    history = PromptHistory(tricky)
    history.commit(panorama, answer_text(panorama, 0))
    prompt = history.prompt(panorama)
    assert prompt[: head_length(prompt)] == HEAD + "\n\n### Instruction:\n" + tricky + "\n\n### Trajectory:\n"
    assert head_length("no template here") == 0


def test_parse_answer_rules(at_a):
    panorama = build_panorama(at_a.state.view, at_a.candidates())
    captions = [c.answer for c in panorama.candidates]
    assert parse_answer("A View 12</s>\nTo your back", captions).candidate == 0  # first of b/f
    assert parse_answer("  a hallway with a door  ", captions).candidate == 2  # first of c/e
    for text in ("Stop", " stop</s>", "STOP\nanything"):
        parsed = parse_answer(text, captions)
        assert (parsed.kind, parsed.is_stop) == ("stop", True)
    unmatched = parse_answer("a kitchen", captions)
    assert (unmatched.kind, unmatched.text, unmatched.is_stop) == ("unmatched", "a kitchen", True)
    assert parse_answer("", captions).kind == "unmatched"


def test_parse_answer_compares_with_the_caption_as_written():
    """LANGNAV_FORMAT §7 normalises the answer only: a caption with capitals or surrounding
    spaces is never matched (edits and rules refuse such captions for that reason)."""
    assert parse_answer("a hallway", ["A Hallway", " a hallway", "a hallway"]).candidate == 2
    assert parse_answer("A Hallway", ["A Hallway"]).kind == "unmatched"
    assert parse_answer("stop </s>", ["a hallway"]).kind == "unmatched"  # stripped before '</s>' goes: "stop "
    assert parse_answer("a hallway </s>", ["a hallway"]).kind == "unmatched"


def test_parse_uses_current_captions(synthetic_world, at_a):
    dataset = synthetic_world.dataset()
    overlay = CaptionOverlay(dataset.captions, {(SCAN, "a", 18): "a staircase going down"})
    simulator = Simulator(dataset, overlay)
    simulator.reset(dataset.episodes("train")[0], 0)
    edited = build_panorama(simulator.state.view, simulator.candidates())
    assert parse_panorama_answer("a staircase going down", edited).candidate == 3
    assert [c.identical_caption for c in edited.candidates] == [False, False, False, False]
    original = build_panorama(at_a.state.view, at_a.candidates())
    assert parse_panorama_answer("a staircase going down", original).kind == "unmatched"


@pytest.mark.parametrize("step", [0, -1, 5, 99])
def test_a_step_outside_the_teacher_s_path_is_a_clear_error(synthetic_world, step):
    """1_0's teacher stops at step 4: steps 1..4 have prompts, any other number says so."""
    from core.errors import UnknownIdError
    from core.prompting import teacher_prompt

    dataset = synthetic_world.dataset()
    assert teacher_prompt(dataset, "val_seen", "1_0", 4)[1] == "Stop"
    with pytest.raises(UnknownIdError, match=f"1_0: .*the teacher stops at step 4; there is no step {step}$"):
        teacher_prompt(dataset, "val_seen", "1_0", step)


@pytest.mark.parametrize("step", [True, 1.0, None, "1"])
def test_a_step_that_is_no_int_is_a_config_error(synthetic_world, step):
    """``True`` and ``1.0`` were read as step 1, ``None`` and ``"1"`` gave a raw TypeError."""
    from core.errors import ConfigError
    from core.prompting import teacher_prompt

    with pytest.raises(ConfigError, match="step="):
        teacher_prompt(synthetic_world.dataset(), "val_seen", "1_0", step)
