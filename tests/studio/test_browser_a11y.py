"""Accessibility of the studio's own markup, checked with axe-core in Debian's Chromium.

Each test runs one axe rule on a page state where the studio's HTML is on screen. Most leave
Gradio's own components out (their violations are Gradio's, not ours); contrast is checked over
the whole page, since the studio's theme (app.studio.launch.studio_theme) sets Gradio's colours.
Skipped, with the reason, where Chromium or axe-core (``npm install axe-core@4``) is missing.
"""

from __future__ import annotations

import pytest

from tests.studio.browser import (axe_missing, axe_violations, choose, chromium, chromium_missing, explain_step,
                                  export_accepted_set, new_page, open_episode_by_row)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(autouse=True)
def _needs_chromium_and_axe():
    reason = chromium_missing() or axe_missing()
    if reason:
        pytest.skip(reason)


def test_the_page_has_a_level_one_heading_and_its_headings_go_down_one_level_at_a_time(launched_studio):
    url, _ = launched_studio
    with chromium() as browser:
        page = new_page(browser, url)
        assert axe_violations(page, ["page-has-heading-one"]) == []
        assert page.get_by_role("heading", level=1).inner_text() == "LangNav Studio"
        open_episode_by_row(page, 0)  # the Replay tab's "Edit a caption and re-run" heading is on screen
        assert axe_violations(page, ["heading-order"]) == []


OUR_REPLAY_HTML = ["#instruction", "#cards", "#pending", "#badge"]


def test_our_cards_tags_and_edits_on_the_replay_tab_meet_the_contrast_minimum(launched_studio):
    """An episode open with an edit pending, re-run and explained: the cards (model / teacher /
    edited / p= / Δlog p tags, the struck-out old caption), the pending list and the badge."""
    url, _ = launched_studio
    with chromium() as browser:
        page = new_page(browser, url)
        open_episode_by_row(page, 0)
        choose(page, "edit-candidate", "#0")
        page.locator("#new-caption textarea").fill("a staircase going up to the landing")
        page.locator("#rerun-decision").click()
        page.get_by_test_id("flip-badge").wait_for()
        page.locator("#explain").click()
        page.wait_for_function("() => document.querySelector('#cards').innerText.includes('Δlog p')")
        assert page.locator("#cards .ln-t-teacher, #cards .ln-old, #pending .ln-old").count() >= 3
        assert axe_violations(page, ["color-contrast"], within=OUR_REPLAY_HTML) == []


def test_the_re_rollout_metrics_table_has_no_empty_header(launched_studio):
    url, _ = launched_studio
    with chromium() as browser:
        page = new_page(browser, url)
        open_episode_by_row(page, 0)
        page.locator("#rerun-from-here").click()
        page.locator("#rerollout-metrics table").wait_for()
        assert axe_violations(page, ["empty-table-header", "th-has-data-cells", "scope-attr-valid"],
                              within=["#rerollout-metrics"]) == []
        assert page.locator("#rerollout-metrics th[scope=col]").first.inner_text() == "trajectory"


TABS_AFTER_REPLAY = ["Corrections", "Sweeps", "Compare"]
SCHEMES = ["light", "dark"]  # the colour scheme the browser prefers: Gradio's light or dark theme


def contrast_failures(found: dict[str, list[dict]]) -> dict[str, list[str]]:
    """The page states whose axe check found something, with the elements it named and what it
    said of each (for contrast: the ratio, the text's colour and its background's)."""
    return {state: [f"{node['target']}: {' '.join(str(node['summary']).split())}" for v in found[state] for node in v["nodes"]]
            for state in found if found[state]}


def edit_and_rerun(page) -> None:
    """On the Replay tab: a pending edit of candidate #0, its decision re-run (the badge shown)."""
    choose(page, "edit-candidate", "#0")
    page.locator("#new-caption textarea").fill("a staircase going up to the landing")
    page.locator("#rerun-decision").click()
    page.get_by_test_id("flip-badge").wait_for()


@pytest.mark.parametrize("scheme", SCHEMES)
def test_no_text_on_any_tab_falls_below_the_contrast_minimum_gradios_included(launched_studio, scheme):
    """The whole page, Gradio's components and footer included, on Browse, on Replay with an
    episode open, explained (the choice's token attributions, every token's text decided by axe:
    none left "incomplete"), with its primary button hovered, after an edit and a re-run (the pending
    list's struck-out caption, the badge), on each later tab, and on Corrections again with that edit's set
    exported (the bundle's file and its manifest in a Code component, JSON in syntax colours); in
    Gradio's light and dark themes."""
    url, _ = launched_studio
    with chromium() as browser:
        page = new_page(browser, url, color_scheme=scheme)
        assert page.evaluate("() => document.body.classList.contains('dark')") == (scheme == "dark")
        found = {"Browse": axe_violations(page, ["color-contrast"])}
        open_episode_by_row(page, 0)
        found["Replay"] = axe_violations(page, ["color-contrast"])
        explain_step(page)  # each token of the attributions on Gradio's red or purple, as opaque as its score
        found["Replay, token attributions"] = axe_violations(page, ["color-contrast"])
        found["Replay, token attributions axe could not decide"] = axe_violations(
            page, ["color-contrast"], within=["#attributions"], outcome="incomplete")
        page.locator("#rerun-decision").hover()
        # past the button's colour transition (a fixed 400 ms was not, on a loaded machine)
        page.wait_for_function("() => document.querySelector('#rerun-decision').getAnimations({subtree: true}).length === 0")
        found["Replay, re-run hovered"] = axe_violations(page, ["color-contrast"], within=["#rerun-decision"])
        edit_and_rerun(page)
        found["Replay, after a re-run"] = axe_violations(page, ["color-contrast"])
        for tab in TABS_AFTER_REPLAY:
            page.get_by_role("tab", name=tab).click()
            page.wait_for_timeout(500)
            found[tab] = axe_violations(page, ["color-contrast"])
        page.get_by_role("tab", name="Corrections").click()
        export_accepted_set(page, "contrast-check")  # the re-run's edit, as a set built, accepted and exported
        page.wait_for_function("() => document.querySelector('#export-manifest').innerText.includes('contrast-check')")
        # its JSON in syntax colours: the highlighter's spans come after the text (axe ran before them once)
        page.locator("#export-manifest .cm-line span").first.wait_for()
        found["Corrections, a set exported"] = axe_violations(page, ["color-contrast"])
        assert contrast_failures(found) == {}


@pytest.mark.parametrize("scheme", SCHEMES)
def test_the_ledgers_tags_and_true_captions_meet_the_contrast_minimum(tmp_path, tiny_lm, scheme):
    """A generated world's episode with the ledger shown ('ledger: KIND' / 'ledger: correct'
    tags, the 'true: ...' captions), then with a true caption restored as a pending edit."""
    from app.studio import StudioConfig
    from app.studio.callbacks import Studio
    from core.procgen.world import WorldConfig, build_world
    from core.world import Dataset
    from storage.database import open_database
    from tests.studio.conftest import OraclePolicy, record_lm_run, serve

    root = build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1,
                                                       val_unseen_paths=3, caption_error_rate=0.5))
    dataset = Dataset(root)
    db = open_database(f"sqlite:///{tmp_path / 'world.db'}")
    try:
        run_id = record_lm_run(db, dataset, OraclePolicy(dataset), split="val_unseen")
        config = StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports")
        instr_id = Studio(config).browse(run_id, "all", "", "", False, "instr_id", False)[0][0][0]
        with serve(config) as url, chromium() as browser:
            page = new_page(browser, f"{url}?run={run_id}&episode={instr_id}&step=1", ready="#cards .ln-card",
                            color_scheme=scheme)
            page.locator("#show-ledger input").check()
            page.get_by_test_id("ledger-wrong").first.wait_for()
            assert page.get_by_test_id("true-caption").count() >= 1
            found = {"ledger shown": axe_violations(page, ["color-contrast"])}
            page.locator("#restore-true").click()
            page.locator("#cards .ln-t-edit").first.wait_for()
            page.wait_for_timeout(500)  # the restore's later updates (cards, pending list) land
            found["a true caption restored"] = axe_violations(page, ["color-contrast"])
    finally:
        db.close()
    assert contrast_failures(found) == {}


def pixels_changed_by_key(page, key: str, selector: str) -> int:
    """How many pixels of the element ``selector`` (its screenshot) change when ``key`` is
    pressed: the focus moving onto it (or into it) from outside, 0 says that focus cannot be seen."""
    import io

    import numpy as np
    from PIL import Image

    def shot():
        image = Image.open(io.BytesIO(page.locator(selector).first.screenshot(animations="disabled")))
        return np.asarray(image.convert("RGB")).astype(int)

    before = shot()
    page.keyboard.press(key)
    page.wait_for_timeout(300)
    return int((np.abs(shot() - before).sum(axis=2) > 30).sum())


def test_the_keyboard_focus_can_be_seen_on_the_step_bar(launched_studio):
    """The step scrubber's bar, reached with the keyboard (Shift+Tab from "next"), which the
    arrow keys move (app.studio.launch.STEP_KEYS): Gradio draws no focus ring on a slider's bar,
    the studio's stylesheet does."""
    url, _ = launched_studio
    with chromium() as browser:
        page = new_page(browser, url)
        open_episode_by_row(page, 0)
        page.locator("#next-step").focus()
        assert pixels_changed_by_key(page, "Shift+Tab", "#step-slider") >= 100
        assert page.evaluate("() => document.activeElement.matches('#step-slider input[type=range]')")
