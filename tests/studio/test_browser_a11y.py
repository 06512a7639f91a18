"""Accessibility of the studio's own markup, checked with axe-core in Debian's Chromium.

Each test runs one axe rule on a page state where the studio's HTML is on screen. Gradio's own
components are left out (their violations are Gradio's, not ours). Skipped, with the reason,
where Chromium or axe-core (``npm install axe-core@4``) is missing.
"""

from __future__ import annotations

import pytest

from tests.studio.browser import axe_missing, axe_violations, chromium, chromium_missing, new_page, open_episode_by_row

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
