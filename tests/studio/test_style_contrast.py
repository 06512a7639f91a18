"""The studio's own colours (app.studio.views.STYLE) against WCAG 2's contrast minimum for text
(4.5:1, success criterion 1.4.3), computed from the stylesheet: every tag and badge, white text on
its background, and every coloured text on white (the cards, the page) and on the background its
own rule sets. The
browser test (test_browser_a11y.py) checks the tags a page shows with axe-core; this one also
covers the tags only some worlds show (shared view, identical caption, ledger: correct). The
theme's primary buttons (and their hover and dark fills) and its subdued text are checked too."""

from __future__ import annotations

import re

import pytest

from app.studio.views import STYLE

MINIMUM = 4.5


def luminance(colour: str) -> float:
    """WCAG 2's relative luminance of ``#rrggbb`` (or ``#rgb``)."""
    hex_digits = colour.lstrip("#")
    if len(hex_digits) == 3:
        hex_digits = "".join(2 * c for c in hex_digits)
    channels = [int(hex_digits[i:i + 2], 16) / 255 for i in (0, 2, 4)]
    linear = [c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4 for c in channels]
    return 0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]


def contrast(a: str, b: str) -> float:
    light, dark = sorted((luminance(a), luminance(b)), reverse=True)
    return (light + 0.05) / (dark + 0.05)


def rules() -> dict[str, dict[str, str]]:
    """STYLE's rules: selector -> {property: value}."""
    parsed = {}
    for selector, body in re.findall(r"([^{}]+)\{([^}]*)\}", STYLE):
        parsed[selector.strip()] = dict(d.split(":", 1) for d in body.split(";") if ":" in d)
    return parsed


def test_the_known_ratios():
    assert contrast("#ffffff", "#000000") == pytest.approx(21)
    assert contrast("#767676", "#ffffff") == pytest.approx(4.54, abs=0.01)


WHITE_ON = [s for s in rules() if s.startswith(".ln-t-") or s in (".ln-flipped", ".ln-unchanged")]


def test_every_tag_and_badge_has_a_background_in_the_stylesheet():
    assert {".ln-t-model", ".ln-t-teacher", ".ln-t-amb", ".ln-t-edit", ".ln-t-occ", ".ln-t-wrong", ".ln-t-ok",
            ".ln-flipped", ".ln-unchanged"} <= set(WHITE_ON)
    assert rules()[".ln-tag"]["color"] == rules()[".ln-badge"]["color"] == "#fff"


@pytest.mark.parametrize("selector", WHITE_ON)
def test_white_text_on_each_tag_and_badge_meets_the_minimum(selector):
    background = rules()[selector]["background"]
    assert contrast("#ffffff", background) >= MINIMUM, f"{selector}: white on {background}"


TEXT = [(s, d["color"]) for s, d in rules().items()
        if "color" in d and d["color"] != "#fff" and not s.startswith(".dark")]


@pytest.mark.parametrize("selector, colour", TEXT)
def test_each_coloured_text_meets_the_minimum_on_white_and_on_its_own_background(selector, colour):
    own = rules()[selector].get("background")
    for background in ["#ffffff"] + ([own] if own else []):
        assert contrast(colour, background) >= MINIMUM, f"{selector}: {colour} on {background}"


def theme_colour(theme, name: str) -> str:
    """A theme variable's colour, ``*name`` references followed (``white`` as ``#ffffff``)."""
    value = getattr(theme, name)
    while value.startswith("*"):
        value = getattr(theme, value[1:])
    return {"white": "#ffffff"}.get(value, value)


@pytest.mark.parametrize("mode", ["", "_dark"])
def test_the_primary_buttons_text_meets_the_minimum_on_their_fill_and_their_hover_fill(mode):
    from app.studio.launch import studio_theme

    theme = studio_theme()
    for state in ("", "_hover"):
        text = theme_colour(theme, f"button_primary_text_color{state}{mode}")
        fill = theme_colour(theme, f"button_primary_background_fill{state}{mode}")
        assert contrast(text, fill) >= MINIMUM, f"primary button{state}{mode}: {text} on {fill}"


def test_subdued_text_meets_the_minimum_on_the_page_and_block_backgrounds():
    from app.studio.launch import studio_theme

    theme = studio_theme()
    text = theme_colour(theme, "body_text_color_subdued")
    for background in ("body_background_fill", "background_fill_primary", "block_background_fill"):
        assert contrast(text, theme_colour(theme, background)) >= MINIMUM, f"subdued {text} on {background}"


def dark_colour(theme, value: str) -> str:
    """A colour of a ``.dark`` rule in Gradio's dark theme: ``var(--name)`` and ``*name``
    references followed to the theme's ``name_dark`` (else ``name``, a palette colour)."""
    if value.startswith("var(--"):
        value = "*" + value[len("var(--"):-1].replace("-", "_")
    while value.startswith("*"):
        name = value[1:]
        value = getattr(theme, f"{name}_dark", None) or getattr(theme, name)
    return {"white": "#ffffff"}.get(value, value)


DARK = [s for s in rules() if s.startswith(".dark")]
#: where the studio's markup sits in the dark theme: the page, a block, the cards' own fill
DARK_GROUNDS = ["background_fill_primary", "block_background_fill", "background_fill_secondary"]


def test_the_cards_instruction_and_grey_texts_have_dark_rules():
    assert {".dark .ln-card", ".dark .ln-instruction", ".dark .ln-textcard", ".dark .ln-dir", ".dark .ln-old",
            ".dark .ln-details summary", ".dark .ln-true"} <= set(DARK)
    assert all("," not in selector for selector in DARK)  # Gradio's prefixer breaks a list (see views.STYLE)


@pytest.mark.parametrize("selector", [s for s in DARK if "color" in rules()[s]])
def test_each_dark_text_meets_the_minimum_on_the_dark_themes_backgrounds(selector):
    from app.studio.launch import studio_theme

    theme = studio_theme()
    colour = dark_colour(theme, rules()[selector]["color"])
    own = rules()[selector].get("background")
    grounds = [dark_colour(theme, "*" + name) for name in DARK_GROUNDS] + ([dark_colour(theme, own)] if own else [])
    for background in grounds:
        assert contrast(colour, background) >= MINIMUM, f"{selector}: {colour} on {background}"


#: the colours Gradio's HighlightedText paints a score on (its frontend: rgba(239, 68, 60, s) for
#: s > 0, rgba(128, 90, 213, -s) below 0); the browser test checks the page axe-core sees
SCORE_COLOURS = {"red (supports the choice)": (239, 68, 60), "purple (speaks against it)": (128, 90, 213)}


def over(colour: tuple[int, int, int], opacity: float, background: str) -> str:
    """``colour`` at ``opacity`` painted over ``background`` (``#rrggbb``), as ``#rrggbb``."""
    under = [int(background.lstrip("#")[i:i + 2], 16) for i in (0, 2, 4)]
    return "#" + "".join(f"{round(c * opacity + b * (1 - opacity)):02x}" for c, b in zip(colour, under))


@pytest.mark.parametrize("mode", ["", "_dark"])
@pytest.mark.parametrize("hue", SCORE_COLOURS)
def test_the_text_of_the_most_coloured_attribution_token_meets_the_minimum(mode, hue):
    """At the strongest shade the studio shows (`views.ATTRIBUTION_SHADE`, the score ±1), on the
    block's background, under the theme's body text; every weaker shade is lighter (light theme)
    or darker (dark theme) behind the text, so it meets the minimum by more."""
    from app.studio.launch import studio_theme
    from app.studio.views import ATTRIBUTION_SHADE

    theme = studio_theme()
    colour = theme_colour if not mode else (lambda t, name: dark_colour(t, "*" + name))
    text, block = colour(theme, "body_text_color"), colour(theme, "block_background_fill")
    background = over(SCORE_COLOURS[hue], ATTRIBUTION_SHADE, block)
    assert contrast(text, background) >= MINIMUM, f"{hue}{mode}: {text} on {background}"


def test_attribution_shades_keep_each_score_s_sign_and_proportion_up_to_the_strongest_shade():
    from app.studio.views import ATTRIBUTION_SHADE, attribution_shades

    pieces = [("Instruction: ", None), ("walk", 1.0), (" up", -0.5), ("\n…\n", None), ("stairs", -1.0), (" on", 0.0)]
    shown = attribution_shades(pieces)
    assert [text for text, _ in shown] == [text for text, _ in pieces]
    assert [score for _, score in shown] == [None, ATTRIBUTION_SHADE, -0.5 * ATTRIBUTION_SHADE, None,
                                            -ATTRIBUTION_SHADE, 0.0]
