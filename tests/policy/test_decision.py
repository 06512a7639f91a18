"""`Decision`'s runner-up and margin when candidates share a caption (torch-free)."""

from __future__ import annotations

import math

import pytest

from core.policy.decision import Decision, option_scores
from core.prompting.answers import ParsedAnswer
from core.prompting.template import STOP_ANSWER


def _decision(answers: list[tuple[int | None, str]], logps: list[float]) -> Decision:
    scores = option_scores(answers, [(logp, 3) for logp in logps])
    return Decision("score", scores, "", ParsedAnswer("stop", "stop"), 10)


def test_candidates_sharing_a_caption_are_one_answer_for_the_runner_up_and_the_margin():
    """Two moves through one view read one caption: the model cannot tell them apart, so the
    second is not the first's runner-up, and a model sure of that caption has a margin near 1
    (it was 0: each duplicate held half of the text's mass)."""
    decision = _decision([(0, "a hallway"), (1, "a hallway"), (2, "a kitchen"), (None, STOP_ANSWER)], [0.0, 0.0, -6.0, -7.0])
    assert decision.scored_choice == 0 and decision.scores[0].probability == pytest.approx(decision.scores[1].probability)
    assert decision.runner_up.index == 2
    total = 1 + math.exp(-6) + math.exp(-7)  # the shared caption counted once
    assert decision.text_probability("a hallway") == pytest.approx(1 / total)
    assert decision.margin == pytest.approx((1 - math.exp(-6)) / total)
    assert decision.text_probability("a garden") == 0.0
    assert decision.as_dict()["runner_up"] == 2 and decision.as_dict()["margin"] == pytest.approx(decision.margin)


def test_a_shared_caption_does_not_weigh_double_against_a_distinct_one():
    """"a kitchen" twice at log 0.3 against "a hallway" at 0.4: the hallway is the choice and its
    margin is positive (the kitchen's mass, doubled, made it negative)."""
    decision = _decision([(0, "a kitchen"), (1, "a kitchen"), (2, "a hallway"), (None, STOP_ANSWER)], [0.3, 0.3, 0.4, 0.01])
    assert decision.scored_choice == 2 and decision.runner_up.index == 0
    weights = [math.exp(0.4), math.exp(0.3), math.exp(0.01)]
    assert decision.margin == pytest.approx((weights[0] - weights[1]) / sum(weights)) and decision.margin > 0


def test_distinct_captions_keep_the_plain_margin_and_only_stop_has_none():
    decision = _decision([(0, "a hallway"), (1, "a kitchen"), (None, STOP_ANSWER)], [-1.0, -2.0, -3.0])
    p = [s.probability for s in decision.scores]
    assert decision.runner_up.index == 1 and decision.margin == pytest.approx(p[0] - p[1])
    alone = _decision([(None, STOP_ANSWER)], [-1.0])
    assert alone.runner_up is None and alone.margin == pytest.approx(1.0)


def test_a_greedy_choice_is_measured_against_the_best_other_option_even_when_that_outscores_it():
    """In greedy mode the choice is the greedy parse: its runner-up is the best option with
    another caption (here the scored favourite) and the margin is negative, so Browse's
    least-certain sort puts a choice the scores disagree with first (it was measured from the
    scored choice, and the runner-up could be the option the agent took)."""
    scores = option_scores([(0, "a hallway"), (1, "a kitchen"), (None, STOP_ANSWER)], [(-1.0, 3), (-0.5, 3), (-3.0, 3)])
    greedy = Decision("greedy", scores, "a hallway", ParsedAnswer("move", "a hallway", 0), 10)
    assert greedy.choice == 0 and greedy.scored_choice == 1 and greedy.chosen_answer == "a hallway"
    assert greedy.runner_up.index == 1
    assert greedy.margin == pytest.approx(greedy.text_probability("a hallway") - greedy.text_probability("a kitchen"))
    assert greedy.margin < 0
    stopped = Decision("greedy", scores, "a garden", ParsedAnswer("unmatched", "a garden", None), 10)  # executed as a stop
    assert stopped.chosen_answer == STOP_ANSWER and stopped.runner_up.index == 1


def test_the_results_form_tells_a_stop_runner_up_from_none():
    """``runner_up`` is a candidate index, None for ``Stop``: with only one caption besides Stop
    and no runner-up at all, both read None; ``runner_up_answer`` names which it is."""
    second = _decision([(0, "a hallway"), (None, STOP_ANSWER)], [-1.0, -2.0]).as_dict()
    assert second["runner_up"] is None and second["runner_up_answer"] == STOP_ANSWER
    alone = _decision([(None, STOP_ANSWER)], [-1.0]).as_dict()
    assert alone["runner_up"] is None and alone["runner_up_answer"] is None
    third = _decision([(0, "a hallway"), (1, "a kitchen"), (None, STOP_ANSWER)], [-1.0, -2.0, -3.0]).as_dict()
    assert third["runner_up"] == 1 and third["runner_up_answer"] == "a kitchen"
