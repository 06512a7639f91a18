"""Driving the studio in Debian's Chromium with Playwright (shared by the browser tests and the
benchmark). ``playwright install`` cannot download browsers here; the system Chromium is used.
"""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
TIMEOUT_MS = 60_000


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    if not CHROMIUM.exists() and shutil.which("chromium") is None:
        return "Debian's Chromium is not installed (apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed (pip install playwright)"
    return None


@contextmanager
def chromium() -> Iterator[object]:
    """A headless Chromium browser (closed afterwards)."""
    from playwright.sync_api import sync_playwright

    executable = str(CHROMIUM) if CHROMIUM.exists() else shutil.which("chromium")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def new_page(browser, url: str, dialogs: list[str] | None = None, width: int = 1400, height: int = 1000,
             ready: str | None = "[data-testid='cell-0-0']"):
    """A fresh context and page at ``url``, waiting for ``ready`` (default: the episodes table's
    first cell). Any JavaScript dialog (an XSS symptom) is recorded in ``dialogs`` and dismissed."""
    context = browser.new_context(viewport={"width": width, "height": height}, accept_downloads=True)
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    if dialogs is not None:
        page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
    page.goto(url)
    if ready:
        page.locator(ready).first.wait_for()
    return page


def table_column(page, elem_id: str, column: int) -> list[str]:
    """Texts of one column of a Dataframe (by its elem_id), top to bottom."""
    cells = page.locator(f"#{elem_id} [data-testid^='cell-'][data-testid$='-{column}']")
    return [cells.nth(i).inner_text().strip() for i in range(cells.count())]


def choose(page, elem_id: str, option_text: str) -> None:
    """Pick the first option of a Dropdown (by elem_id) whose label contains ``option_text``."""
    page.locator(f"#{elem_id} input").click()
    page.get_by_role("option").filter(has_text=option_text).first.click()


def open_episode_by_row(page, row: int = 0) -> None:
    """Click a row of the episodes table and wait for the replay view's cards."""
    page.get_by_test_id(f"cell-{row}-0").first.click()
    page.locator("#cards .ln-card").first.wait_for()


def plot_series(page, elem_id: str) -> list[list[float]]:
    """The x values of every trace of a Plotly plot (by the gr.Plot elem_id)."""
    page.locator(f"#{elem_id} .js-plotly-plot .main-svg").first.wait_for()
    return page.evaluate(
        f"() => Array.from(document.querySelector('#{elem_id} .js-plotly-plot').data, t => Array.from(t.x || []))")


def export_accepted_set(page, name: str) -> None:
    """On the Corrections tab: build a set ``name`` from the edit log, submit it, accept all its
    items and export it, waiting for each step's status and for the export's file link."""
    page.locator("#set-name textarea").fill(name)
    page.locator("#build-set").click()
    for button, status in (("submit-set", "draft"), ("accept-all", "submitted"), ("export-set", "accepted")):
        page.wait_for_function("(s) => document.querySelector('#set-items').innerText.includes(s)", arg=status)
        page.locator(f"#{button}").click()
    page.locator("#export-file a").first.wait_for()


def skip_without_chromium() -> None:
    """Skip the calling test when the browser tests cannot run here (`chromium_missing` says why)."""
    import pytest

    reason = chromium_missing()
    if reason:
        pytest.skip(reason)
