"""Direction phrases (LANGNAV_FORMAT §5): the exact text, checked as properties over all view
pairs — the phrase names the turn that reaches the candidate's view, swapping the two views
mirrors it, and it only depends on the views' relative offset (wrap-around at bin 11 -> 0)."""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.prompting import direction_phrase, view_offset

views = st.integers(min_value=0, max_value=35)
PHRASE = re.compile(
    r"^To your (?:(?P<back>back)|(?P<ahead>straight ahead)|(?P<turn>\d+) degree (?P<side>left|right))"
    r"(?: and (?P<tilt>\d+) degree (?P<updown>up|down))? is, $"
)


def parse(phrase: str) -> tuple[int | None, int]:
    """(heading bins to the right, or None for 'back'; rows up) as the phrase states them."""
    match = PHRASE.match(phrase)
    assert match, f"not a §5 phrase: {phrase!r}"
    if match["back"]:
        bins = None
    elif match["ahead"]:
        bins = 0
    else:
        degrees = int(match["turn"])
        assert degrees % 30 == 0 and 30 <= degrees <= 150, phrase
        bins = degrees // 30 if match["side"] == "right" else -(degrees // 30)
    rows = 0
    if match["tilt"]:
        degrees = int(match["tilt"])
        assert degrees in (30, 60), phrase
        rows = degrees // 30 if match["updown"] == "up" else -(degrees // 30)
    return bins, rows


@given(views, views)
def test_phrase_names_the_turn_to_the_candidate(current, candidate):
    bins, rows = parse(direction_phrase(current, candidate))
    turn = 6 if bins is None else bins
    assert (current % 12 + turn) % 12 == candidate % 12
    assert current // 12 + rows == candidate // 12


@given(views, views)
def test_swapping_views_mirrors_the_phrase(current, candidate):
    bins, rows = parse(direction_phrase(current, candidate))
    back_bins, back_rows = parse(direction_phrase(candidate, current))
    assert back_rows == -rows
    assert back_bins == (None if bins is None else -bins)


@given(views, views, st.integers(min_value=-30, max_value=30))
def test_phrase_depends_only_on_the_relative_offset(current, candidate, shift):
    def rotated(view: int) -> int:
        return (view % 12 + shift) % 12 + 12 * (view // 12)

    assert direction_phrase(rotated(current), rotated(candidate)) == direction_phrase(current, candidate)


@given(views, views)
def test_offset_is_wrapped(current, candidate):
    dh, de = view_offset(current, candidate)
    assert -6 <= dh <= 6 and -2 <= de <= 2


@pytest.mark.parametrize("current, candidate, phrase", [
    (12, 12, "To your straight ahead is, "),
    (12, 19, "To your 150 degree left is, "),   # bin 7 from bin 0: 5 bins to the left
    (12, 18, "To your back is, "),
    (18, 12, "To your back is, "),
    (12, 25, "To your 30 degree right and 30 degree up is, "),
    (23, 12, "To your 30 degree right is, "),   # wrap-around: bin 11 -> bin 0
    (12, 23, "To your 30 degree left is, "),
    (0, 35, "To your 30 degree left and 60 degree up is, "),
    (30, 0, "To your back and 60 degree down is, "),
    (24, 15, "To your 90 degree right and 30 degree down is, "),
])
def test_exact_examples(current, candidate, phrase):
    assert direction_phrase(current, candidate) == phrase
