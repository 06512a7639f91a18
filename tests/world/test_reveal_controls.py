"""`core.textfiles.reveal_controls` (fast path for text without controls) writes what the
character-by-character definition writes, on random text with and without controls."""

from __future__ import annotations

from hypothesis import given, settings, strategies as st

from core.textfiles import BIDI_CONTROLS, reveal_controls


def reveal_by_character(text: str) -> str:
    """The definition (what `reveal_controls` computed before its fast path): each control as its mark."""
    return "".join(f"⟨U+{ord(c):04X}⟩" if c in BIDI_CONTROLS else c for c in text)


#: controls, their neighbours in the code table (not controls), right-to-left letters, marks, ASCII, anything
NEAR = "\u200e\u200f\u2029\u202f\u2065\u206a\u061c\u05d0\u0627⟨⟩U+"
CHARACTERS = st.one_of(st.sampled_from(sorted(BIDI_CONTROLS)), st.sampled_from(NEAR), st.characters())


@settings(max_examples=500, deadline=None)
@given(st.text(CHARACTERS, max_size=60))
def test_reveal_controls_equals_the_character_by_character_definition(text: str) -> None:
    assert reveal_controls(text) == reveal_by_character(text)


def test_every_control_alone_and_in_a_row() -> None:
    table = ["", "turn left", "\u202e", "a\u202eb\u2066c\u2069", "".join(sorted(BIDI_CONTROLS)) * 2, "\u200f\u061c no control"]
    table += [f"go {c} on" for c in sorted(BIDI_CONTROLS)]  # each control alone in its text
    for text in table:
        assert reveal_controls(text) == reveal_by_character(text)
    assert reveal_controls("a\u202eb") == "a⟨U+202E⟩b"
