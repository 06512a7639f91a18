"""The rule grammar: strict parsing with clear errors, whole-word application, rewritten sources."""

from __future__ import annotations

import pytest

from core.counterfactual.rules import (
    DropDetails, ReplacementRule, RewrittenCaptions, RuleError, Truncate, parse_rule, parse_rules, read_rules,
)
from core.world import DetectedObject, ViewCaption


def test_replacement_rules_parse_and_apply_to_whole_words():
    rule = parse_rule("  hallway ->  staircase ")
    assert rule == ReplacementRule("hallway", "staircase") and rule.text == "hallway -> staircase"
    assert rule.rewrite("a Hallway and a hallways hallway.") == "a staircase and a hallways staircase."
    assert parse_rule("living room -> bedroom").rewrite("a living room with a tv") == "a bedroom with a tv"
    assert parse_rule("drop-details") == DropDetails() and parse_rule("truncate") == Truncate()


@pytest.mark.parametrize("new", [r"c:\stairs", r"room \1", r"[\g<0>]", "a $1 sign"])
def test_the_replacement_is_taken_literally(new):
    assert parse_rule(f"kitchen -> {new}").rewrite("a kitchen with a sink") == f"a {new} with a sink"


@pytest.mark.parametrize(("text", "problem"), [
    ("hallway ->", "nothing after '->'"),
    ("-> staircase", "nothing before '->'"),
    ("hallway", "no '->' and not a named rule"),
    ("a -> b -> c", "more than one '->'"),
    ("hallway\n-> stairs", "a rule is one line"),
    ("!! -> stairs", "no word characters"),
    ("Hall -> hall", "by itself"),
    ("kitchen -> Stop", "reads as the Stop answer"),
    ("hallway -> Staircase", "has capital letters: the model's answer is lower-cased"),
    ("hallway -> Hallway", "has capital letters"),  # the reason it could never be read, not "by itself"
    ("hallway -> stairs</s>", "contains '</s>'"),
])
def test_malformed_rules_name_the_rule_and_the_problem(text, problem):
    with pytest.raises(RuleError) as error:
        parse_rule(text)
    message = str(error.value)
    assert problem in message and repr(text) in message and "hallway -> staircase" in message


def test_rule_lists_and_files_locate_the_bad_line(tmp_path):
    assert [r.text for r in parse_rules(["# comment", "", "a -> b", "truncate"])] == ["a -> b", "truncate"]
    with pytest.raises(RuleError, match=r"rule 2 'hallway ->'"):
        parse_rules(["a -> b", "hallway ->"])
    path = tmp_path / "rules.txt"
    path.write_text("# sweep\nsofa -> couch\n\nkitchen ->\n", encoding="utf-8")
    with pytest.raises(RuleError, match=r"rules\.txt:4: 'kitchen ->'"):
        read_rules(path)


def test_rewritten_captions_apply_every_rule_in_order():
    objects = (DetectedObject("sofa", "0 0 100 100", "0.9", "a sofa"),)

    class Base:
        def caption(self, scan, viewpoint, view):
            return ViewCaption("a living room with a sofa", objects)

    source = RewrittenCaptions(Base(), [parse_rule("sofa -> couch"), parse_rule("drop-details"), parse_rule("truncate")])
    caption = source.caption("s", "v", 3)
    assert caption == ViewCaption("a living room", ())
    assert RewrittenCaptions(Base(), [parse_rule("sofa -> couch")]).caption("s", "v", 3).global_cap == "a living room with a couch"


def test_a_rule_longer_than_a_caption_may_be_is_refused_with_its_start_shown():
    assert parse_rule("a -> " + "b" * 495) == ReplacementRule("a", "b" * 495)  # 500 characters: allowed
    with pytest.raises(RuleError, match=r"rule 'a -> b+…': 501 characters is over the limit of 500"):
        parse_rule("a -> " + "b" * 496)
